"""synth-bev's NAVSIM v2 fields: on-route lanes and lane connectors, red lights under TLC, and the
follow-up frames of one drive (their history, their chain of tokens, EC pairs in eval navsim)."""

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from laviplan.cli import app
from laviplan.data.raster import render_bev
from laviplan.data.scenes import Scene, read_scenes
from laviplan.data.synth.bev import follow_up_frames, generate_scene, generate_scenes
from laviplan.data.synth.bev.layout import _intersection_layout, _road_layout
from laviplan.eval.navsim import evaluate_navsim
from laviplan.metrics.pdm import score_scene

DRIVE_FIELDS = ("log_name", "timestamp_us", "prev_token", "scene_type")


@pytest.fixture(scope="module")
def drives():
    return generate_scenes(12, seed=3, follow_up=3)


def _layout(make, want):
    """The first layout of seeds 0, 1, .. whose lane ids and command match ``want``."""
    for seed in range(200):
        lay = make(np.random.default_rng(seed))
        if want(lay):
            return lay
    raise AssertionError("no such layout in 200 seeds")


def _ids(lay):
    return {lane["id"] for lane in lay.lanes}


def _on_route(lay):
    return {lane["id"] for lane in lay.lanes if lane["on_route"]}


@pytest.mark.parametrize("command, exits", [("left", {"north_out_0"}), ("straight", {"out_0", "out_1"}),
                                            ("right", {"south_out_0"})])
def test_on_route_lanes_of_a_two_lane_approach_to_a_one_lane_cross_road(command, exits):
    """Two lanes in the ego direction, one per direction on the cross road: on route are both
    approach lanes, the connector and the exit lanes the command takes; never the oncoming lanes or
    the cross road's other lanes. Only the connector is a lane connector."""
    lay = _layout(lambda rng: _intersection_layout(rng),
                  lambda lay: lay.command == command and {"in_1", "north_in_0"} <= _ids(lay)
                  and not {"in_2", "north_in_1"} & _ids(lay))
    assert _on_route(lay) == {"in_0", "in_1", "connector"} | exits
    assert {lane["id"] for lane in lay.lanes if lane["kind"] == "lane_connector"} == {"connector"}
    assert {lane["kind"] for lane in lay.lanes} == {"lane", "lane_connector"}


def test_on_route_lanes_of_a_road():
    lay = _layout(lambda rng: _road_layout(rng, "straight"), lambda lay: _ids(lay) == {"lane_0", "lane_1", "oncoming_0"})
    assert _on_route(lay) == {"lane_0", "lane_1"}  # both lanes of the ego direction, not the oncoming one
    assert {lane["kind"] for lane in lay.lanes} == {"lane"}


def test_the_expert_drives_on_route_lanes(drives):
    """The expert's box centre stays in on-route lanes or the intersection: DDC 1 without the
    human filter, in every frame."""
    for d in drives[0]:
        s = Scene.model_validate(d)
        assert score_scene(s, [s.expert_array], version="v2", human_filter=False)["ddc"][0] == 1.0, d["token"]


def _red_light_scene(command):
    for i in range(600):
        out = generate_scene(np.random.default_rng([0, i]), f"red{i}", intent_rng=np.random.default_rng([0, i, 1]))
        if out and out[1]["scenario"] == "red_light" and out[1]["command"] == command:
            return Scene.model_validate(out[0])
    raise AssertionError(f"no red-light scene going {command}")


def test_tlc_the_expert_stops_before_the_red_connector_and_running_it_fails():
    s = _red_light_scene("straight")
    assert [light.lane_id for light in s.traffic_lights] == ["connector"] and all(s.traffic_lights[0].red)
    t = np.arange(1, 9) * 0.5
    run_red = np.stack([10.0 * t, np.zeros(8), np.zeros(8)], 1)  # 40 m through the box at 10 m/s
    raw = score_scene(s, [s.expert_array, run_red], version="v2", human_filter=False)
    assert raw["tlc"].tolist() == [1.0, 0.0]
    assert s.expert_array[-1, 0] + 4.049 < min(p[0] for p in s.lanes[-1].polygon)  # stopped short of it
    # The logged human obeyed the light, so the filter forgives the red-runner nothing.
    assert score_scene(s, [run_red], version="v2")["tlc"][0] == 0.0


# --------------------------------------------------------------------------- follow-up frames


def _in_frame(pose, p):
    """Pose p (x, y, heading) of the first frame in the frame of ``pose``: a hand-written rigid move."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = p[0] - pose[0], p[1] - pose[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, math.remainder(p[2] - pose[2], 2 * math.pi)])


def _out_of(pose, p):
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([pose[0] + c * p[0] - s * p[1], pose[1] + s * p[0] + c * p[1], pose[2] + p[2]])


def _moving_drives(n):
    for i in range(40):
        first = generate_scene(np.random.default_rng([9, i]), f"d{i}", intent_rng=np.random.default_rng([9, i, 1]))
        if first is None or first[0]["ego"]["velocity"][0] < 1.0:
            continue
        later, _ = follow_up_frames(first, 3)
        if len(later) == 3:
            yield [first] + later
            n -= 1
            if n == 0:
                return


@pytest.fixture(scope="module")
def moving():
    return list(_moving_drives(4))


def test_a_follow_up_frames_history_is_the_experts_earlier_states_in_its_frame(moving):
    """Frame k is centred on the expert's pose at 0.5 s of frame k - 1's plan; its history row at
    t = -0.5 m is the expert's state at the start of frame k - m (pose moved into frame k; speed,
    acceleration as the plan had them), and before the drive began, the first frame's history."""
    checked = 0
    for frames in moving:
        plans = [f["plan"] for _, f in frames]
        poses = [np.zeros(3)]
        for k in range(1, len(frames)):
            poses.append(_out_of(poses[-1], plans[k - 1].states()[5, :3]))
            world = frames[k][1]["world"]
            assert np.allclose(world.pose, poses[k], atol=1e-9)
            hist = world.ego_past
            assert hist[:, 0].tolist() == [-1.5, -1.0, -0.5, 0.0]
            now = plans[k - 1].states()[5]
            assert np.allclose(hist[-1, 1:4], 0.0) and np.allclose(hist[-1, 4:], now[3:], atol=1e-12)
            for m in (1, 2, 3):
                row = hist[3 - m, 1:]
                if k - m >= 0:  # the start of frame k - m: its origin, and its plan's speed and acceleration
                    earlier, pose_then = plans[k - m].states()[0], poses[k - m]
                    assert np.allclose(earlier[:3], 0.0, atol=3e-3)
                else:  # before the drive: the first frame's own past
                    earlier = frames[0][1]["world"].ego_past[3 - (m - k), 1:]
                    pose_then = earlier[:3]
                assert np.allclose(row[:3], _in_frame(poses[k], pose_then), atol=1e-6), (k, m)
                assert np.allclose(row[3:], earlier[3:], atol=1e-6), (k, m)
                checked += 1
            # The scene carries the same, rounded; its present is the history's t = 0 row.
            d = frames[k][0]
            assert np.allclose(d["history"]["ego"], hist, atol=6e-5)
            assert d["ego"]["velocity"] + d["ego"]["acceleration"] == d["history"]["ego"][-1][4:]
            # Agents advanced 0.5 s per frame: frame k's present is frame 0's pose at 0.5 k, moved.
            for a, a0 in zip(d["agents"], frames[0][0]["agents"]):
                want = _in_frame(poses[k], a0["poses"][5 * k])
                assert np.allclose(a["poses"][0][:2], want[:2], atol=2e-4)
                assert abs(math.remainder(a["poses"][0][2] - want[2], 2 * math.pi)) < 2e-4
    assert checked == 4 * 9


def test_the_experts_own_plans_agree_from_frame_to_frame(moving):
    """The expert replans each frame from where its last plan took it: frame k's plan over its first
    3.5 s retraces frame k - 1's over 0.5 .. 4 s (within 0.2 m), so its own 0.1 s states pass EC.
    (EC on the scorer's simulated plans can still fail: the tracker starts afresh in every frame.)"""
    from laviplan.metrics.pdm.comfort import extended_comfortable

    for frames in moving:
        for (_, before), (_, after) in zip(frames, frames[1:]):
            p0, p1 = before["plan"], after["plan"]
            assert np.abs((p1.s[:36] - p1.s[0]) - (p0.s[5:] - p0.s[5])).max() < 0.2
            raw = [{"a": st[None, :, 5], "ay": st[None, :, 6], "heading": np.unwrap(st[:, 2])[None]}
                   for st in (p0.states(), p1.states())]
            assert extended_comfortable(raw[1], raw[0], 5)[0] == 1.0


def test_drive_fields_chain_the_frames(drives):
    scenes, stats = drives
    by_log = {}
    for d in scenes:
        by_log.setdefault(d["log_name"], []).append(d)
    assert len(by_log) == 12 and stats["frames"] == len(scenes) > 12 * 3
    for log, frames in by_log.items():
        assert frames[0]["token"] == log and "prev_token" not in frames[0]
        assert [d["timestamp_us"] for d in frames] == [500_000 * j for j in range(len(frames))]
        assert [d["token"] for d in frames[1:]] == [f"{log}-f{j}" for j in range(1, len(frames))]
        assert [d["prev_token"] for d in frames[1:]] == [d["token"] for d in frames[:-1]]
        assert {d["scene_type"] for d in frames} == {"original"} and len({d["split"] for d in frames}) == 1
    ended = sum(stats["drives_ended_early"].values())
    assert sum(len(f) < 4 for f in by_log.values()) == ended
    single, _ = generate_scenes(3, seed=3)
    assert not any(key in d for d in single for key in DRIVE_FIELDS)  # K = 0: single frames, as before
    firsts = [{k: v for k, v in d.items() if k not in DRIVE_FIELDS} for d in scenes if d["token"] == d["log_name"]]
    assert single == firsts[:3]  # and the same first frames


def test_follow_up_frames_are_valid_scenes(drives):
    """Every frame passes the first frame's checks: it validates and its reference (the rule-based
    planner the filter reads; the log is never filtered) scores PDMS 1 (no collision, on the road)."""
    later = [Scene.model_validate(d) for d in drives[0] if "prev_token" in d]
    assert len(later) > 24
    for s in later:
        assert score_scene(s, [s.reference_array])["pdms"][0] == 1.0, s.token
        assert s.history is not None and len(s.qa) >= 6 and s.primitive


def test_the_v2_fields_change_no_v1_score_and_no_image(drives):
    """Without the v2 fields (on-route flags, lane kinds, the drive's fields) a frame scores the
    same v1.1 PDMS for every planner and draws the same picture."""
    t = np.arange(1, 9)[:, None] * 0.5
    for d in drives[0][:24]:
        bare = json.loads(json.dumps(d))
        for key in DRIVE_FIELDS:
            bare.pop(key, None)
        for lane in bare["lanes"]:
            del lane["on_route"], lane["kind"]
        full, stripped = Scene.model_validate(d), Scene.model_validate(bare)
        cv = np.hstack([t * full.ego.velocity[0], np.zeros((8, 2))])
        for traj in (full.expert_array, cv, np.zeros((8, 3))):
            a, b = score_scene(full, [traj]), score_scene(stripped, [traj])
            assert all(np.array_equal(a[k], b[k]) for k in a), d["token"]
        assert np.array_equal(render_bev(full, size=96), render_bev(stripped, size=96))


def test_eval_navsim_pairs_the_generated_frames_for_ec(tmp_path):
    res = CliRunner().invoke(app, ["data", "synth-bev", "--out", str(tmp_path), "--n", "6", "--image-size", "32",
                                   "--follow-up-frames", "1"])
    assert res.exit_code == 0, res.output
    scenes = read_scenes(tmp_path / "scenes.jsonl")
    later = [s for s in scenes if s.prev_token]
    assert len(later) >= 4 and all((tmp_path / s.image).is_file() for s in scenes)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["n"] == 6 and summary["frames"] == len(scenes) and summary["follow_up_frames"] == 1
    m = evaluate_navsim(tmp_path / "scenes.jsonl", planner="expert", metric="epdms", output=tmp_path / "eval")
    assert m["count"] == len(scenes) and m["ec_count"] == len(later)
    rows = [json.loads(x) for x in (tmp_path / "eval" / "scenes.jsonl").read_text().splitlines()]
    assert {r["token"] for r in rows if r["ec"] is not None} == {s.token for s in later}
    res = CliRunner().invoke(app, ["data", "synth-bev", "--out", str(tmp_path / "x"), "--n", "1",
                                   "--follow-up-frames", "9"])
    assert res.exit_code == 2 and "--follow-up-frames" in res.output
    with pytest.raises(ValueError, match="0 .. 8"):
        generate_scenes(1, follow_up=9)
