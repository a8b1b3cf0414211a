"""Scene schema, reader/writer, query API, BEV raster and the synth-bev generator."""

import json
from collections import Counter

import numpy as np
import pytest
from typer.testing import CliRunner

from laviplan.actions import parse_action
from laviplan.cli import app
from laviplan.data.raster import render_bev
from laviplan.data.scenes import Scene, SceneError, example_scene_dict, read_scenes, write_scenes
from laviplan.data.synth.bev import generate_scenes
from laviplan.metrics.pdms import score_scene


def test_roundtrip_and_extras(tmp_path):
    d = example_scene_dict() | {"my_extra": {"a": 1}, "split": "val"}
    write_scenes(tmp_path / "s.jsonl", [d])
    (s,) = read_scenes(tmp_path / "s.jsonl")
    assert s.split == "val" and s.model_extra["my_extra"] == {"a": 1}
    assert s.agent_poses.shape == (1, 41, 3) and s.reference_array.shape == (8, 3)


def test_read_scenes_parses_a_file_once_per_content(tmp_path, monkeypatch):
    """A second read of the same bytes returns the same validated scenes in a new list; changed
    bytes (here of equal size, written in place) are parsed again; cache=False, or a file over
    the size cap, always parses."""
    p = tmp_path / "s.jsonl"
    d = example_scene_dict()
    p.write_text(json.dumps(d) + "\n")
    first, again = read_scenes(p), read_scenes(p)
    assert first is not again and first[0] is again[0]
    first.clear()  # the caller's list is its own
    assert len(read_scenes(p)) == 1
    assert read_scenes(p, cache=False)[0] is not again[0]
    p.write_text(json.dumps(d).replace('"ego": {"velocity": [5.0', '"ego": {"velocity": [6.0') + "\n")
    (changed,) = read_scenes(p)
    assert changed.ego.velocity[0] == 6.0 and again[0].ego.velocity[0] == 5.0
    monkeypatch.setattr("laviplan.data.scenes.READ_CACHE_MAX_BYTES", p.stat().st_size - 1)
    assert read_scenes(p)[0] is not read_scenes(p)[0]  # a file over the cap is parsed at every read
    p.unlink()
    with pytest.raises(SceneError, match="scenes file not found"):
        read_scenes(p)


def assert_cached_scenes_unchanged():
    """Every scene file this process has cached still equals a fresh parse of it: no stage
    changed the shared Scene objects it was given."""
    from laviplan.data import scenes as mod

    assert mod._READ_CACHE, "nothing was read through the cache"
    for (path, _), cached in mod._READ_CACHE.items():
        fresh = read_scenes(path, cache=False)
        assert [s.model_dump() for s in cached] == [s.model_dump() for s in fresh], path


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d["agents"][0]["poses"].pop(), "expected 41 poses"),
        (lambda d: d["expert"].pop(), "expected 8 poses"),
        (lambda d: d.__setitem__("drivable_area", [[[0, 0], [1, 1], [1, 0], [0, 1]]]), "not a valid polygon"),
        (lambda d: d["agents"][0].__setitem__("type", "car"), "agents.0.type"),
        (lambda d: d.__setitem__("dt", 0.5), "dt must be 0.1"),
        (lambda d: d["agents"].append(dict(d["agents"][0])), "duplicate agent id"),
        (lambda d: d.__setitem__("speed_limit", -3.0), "speed_limit"),
        (lambda d: d.__setitem__("stop_lines", [[[0, 0], [1, 1], [1, 0], [0, 1]]]), "stop line 0 is not a valid polygon"),
    ],
)
def test_reader_errors_name_line_and_token(tmp_path, mutate, message):
    good, bad = example_scene_dict(), example_scene_dict()
    bad["token"] = "broken"
    mutate(bad)
    p = tmp_path / "s.jsonl"
    p.write_text(json.dumps(good) + "\n" + json.dumps(bad) + "\n")
    with pytest.raises(SceneError, match=rf"line 2 \(token 'broken'\).*{message}"):
        read_scenes(p)


def test_queries():
    s = Scene.model_validate(example_scene_dict())
    a = s.agents_at(4.5)[0]  # past the log: constant velocity (5 m/s)
    assert a["x"] == pytest.approx(20 + 5 * 4.5)
    assert [lane.id for lane in s.lanes_at(0.0, 3.0)] == ["l1"]
    assert s.lanes_at(0.0, 10.0) == []


def test_render_bev_channels():
    s = Scene.model_validate(example_scene_dict())
    img = render_bev(s, size=128, meters=64.0)
    assert img.shape == (128, 128, 3) and img.dtype == np.uint8
    # Lead car 20 m ahead -> red channel above the ego (row 96 - 20*2 = 56), ego in blue at row ~93.
    assert img[50:62, 60:68, 0].max() >= 200 and img[:40, :, 0].max() == 0
    assert img[88:96, 62:66, 2].max() >= 200
    assert img[..., 1].max() >= 200  # route


@pytest.fixture(scope="module")
def generated():
    return generate_scenes(60, seed=3)


def test_generator_is_deterministic(generated):
    again, _ = generate_scenes(5, seed=3)
    assert json.dumps(again) == json.dumps(generated[0][:5])
    other, _ = generate_scenes(5, seed=4)
    assert json.dumps(other) != json.dumps(again)


def test_generated_scenes_validate_and_reference_scores_one(generated):
    scenes, stats = generated
    parsed = [Scene.model_validate(d) for d in scenes]
    assert {s.split for s in parsed} <= {"train", "val", "test"}
    for s in parsed:
        assert parse_action(s.primitive) is not None
        fams = Counter(q.family for q in s.qa)
        assert fams["semantic"] >= 1 and fams["driving"] >= 1
    # The re-draw filter reads the rule-based reference: it scores 1. The log (a human-like driver,
    # never filtered) scores below it, as NAVSIM's human log does against PDM-Closed.
    ref = [score_scene(s, s.reference_array[None])["pdms"][0] for s in parsed[:20]]
    assert np.mean(ref) == pytest.approx(1.0)
    log = [score_scene(s, s.expert_array[None])["pdms"][0] for s in parsed[:20]]
    assert 0.85 < np.mean(log) < 1.0
    # Several directions and speeds appear even in 60 scenes.
    prims = Counter(s.primitive for s in parsed)
    assert len({p.split(",")[0] for p in prims}) >= 4 and len({p.split(",")[1] for p in prims}) >= 3


def test_synth_bev_cli(tmp_path):
    res = CliRunner().invoke(app, ["data", "synth-bev", "--out", str(tmp_path), "--n", "6", "--image-size", "64"])
    assert res.exit_code == 0, res.output
    scenes = read_scenes(tmp_path / "scenes.jsonl")
    assert len(scenes) == 6 and all((tmp_path / s.image).is_file() for s in scenes)
    assert json.loads((tmp_path / "summary.json").read_text())["n"] == 6


# --------------------------------------------------------------------------- the past, stop lines, lights


def _with_history(**extra):
    """The example scene with a past: the ego at 5 m/s along x, the lead 20 m ahead at 5 m/s."""
    ego = [[t, 5 * t, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0] for t in (-1.5, -1.0, -0.5, 0.0)]
    lead = [[t, 20 + 5 * t, 0.0, 0.0] for t in (-1.5, -1.0, -0.5, 0.0)]
    return example_scene_dict() | {"history": {"ego": ego, "agents": {"lead": lead}}} | extra


@pytest.mark.parametrize(
    "history, message",
    [
        ({"ego": [[-0.5, 0, 0, 0, 1, 0, 0]]}, r"history.ego: .*\(N, 8\)"),
        ({"ego": [[0.5, 0, 0, 0, 1, 0, 0, 0]]}, "history times must be <= 0"),
        ({"agents": {"lead": [[-0.5, 1, 2, 0], [-1.0, 1, 2, 0]]}}, r"agents\['lead'\]: history times must increase"),
        ({"agents": {"lead": [[-0.5, 1, float("nan"), 0]]}}, "NaN or inf"),
        ({"agents": [[-0.5, 1, 2, 0]]}, "must map agent ids"),
        ({"ego": None}, "ego must be a list of rows"),
    ],
)
def test_history_errors_name_the_field(tmp_path, history, message):
    bad = example_scene_dict() | {"token": "broken", "history": history}
    p = tmp_path / "s.jsonl"
    p.write_text(json.dumps(bad) + "\n")
    with pytest.raises(SceneError, match=rf"line 1 \(token 'broken'\): .*{message}"):
        read_scenes(p)


def test_old_files_load_and_score_the_same_with_history(tmp_path):
    """History, stop lines, speed limit and lights are additive: a file without them loads, and
    adding them changes no score."""
    from laviplan.data.scenes import present_velocities

    old, new = Scene.model_validate(example_scene_dict()), Scene.model_validate(_with_history(
        speed_limit=13.9, stop_lines=[[[30, -1.75], [31, -1.75], [31, 1.75], [30, 1.75]]],
        traffic_lights=[{"lane_id": "l0", "red": [True] * 9}]))
    assert old.history is None and old.stop_lines == [] and old.speed_limit is None
    assert present_velocities(old).tolist() == [[0.0, 0.0]]  # no past: no motion is claimed
    assert present_velocities(new).tolist() == [[5.0, 0.0]]  # (20 - 17.5) / 0.5
    traj = np.stack([5 * np.arange(1, 9) * 0.5, np.zeros(8), np.zeros(8)], 1)[None]
    a, b = score_scene(old, traj), score_scene(new, traj)
    assert all(np.array_equal(a[k], b[k]) for k in ("nc", "dac", "ttc", "ep", "c", "pdms"))
    write_scenes(tmp_path / "s.jsonl", [new])
    (again,) = read_scenes(tmp_path / "s.jsonl")
    assert again.history == new.history and again.traffic_lights[0].lane_id == "l0"


def test_render_draws_the_past_stop_lines_lights_and_intersections():
    """128 px over 64 m: 2 px per metre, the ego rear axle at row 96, column 64."""
    moving = render_bev(Scene.model_validate(_with_history()), size=128)
    # The lead (4.5 m = 9 px long) at x = 20 (centre row 56) trails its past in blue, newer boxes
    # over older ones: x = 17.5 (rows 56.5 - 65.5, value 130), 15 (61.5 - 70.5, 100), 12.5 (66.5 - 75.5, 70).
    assert (moving[57:65, 62:66, 2] == 130).all() and (moving[68:70, 62:66, 2] == 100).all()
    assert (moving[73:75, 62:66, 2] == 70).all() and moving[78:86, 62:66, 2].max() == 0
    # The ego's own box at -0.5 s (x -3.6 .. 1.6) shows behind its present one (x -1.1 .. 4.0): rows 99 - 103.
    assert (moving[100:103, 62:66, 2] == 130).all()
    stopped = _with_history()
    stopped["history"]["agents"]["lead"] = [[t, 20.0, 0.0, 0.0] for t in (-1.5, -1.0, -0.5, 0.0)]
    still = render_bev(Scene.model_validate(stopped), size=128)
    assert (still[53:60, 62:66, 2] == 130).all() and still[63:86, 62:66, 2].max() == 0  # under its box only
    plain = render_bev(Scene.model_validate(example_scene_dict()), size=128)
    assert plain[60:72, 62:66, 2].max() == 0  # no history, no trail
    lit = Scene.model_validate(example_scene_dict() | {
        "stop_lines": [[[30, -1.75], [31, -1.75], [31, 1.75], [30, 1.75]]],
        "intersections": [[[34, -1.75], [44, -1.75], [44, 5.25], [34, 5.25]]],
        "traffic_lights": [{"lane_id": "l1", "red": [True] * 9}]})
    img = render_bev(lit, size=128)
    assert img[35, 66, 1] == 200 and img[38, 66, 1] == 70  # stop line x = 30 .. 31 (rows 34 - 36), y = -1
    assert img[16, 56, 1] == 110  # intersection box (x = 40, y = 4)
    assert img[80, 56, 0] == 60 and img[80, 66, 0] == 0  # the red lane l1 (y 1.75 .. 5.25), not l0
    green = Scene.model_validate(lit.model_dump() | {"traffic_lights": [{"lane_id": "l1", "red": [False] * 9}]})
    assert render_bev(green, size=128)[80, 56, 0] == 0


def test_generated_history_is_the_present_measured_from_the_past(generated):
    """The ego's present velocity and acceleration are its history's t = 0 row, and its past poses
    agree with that past speed; the agents' t = 0 history rows are their present poses."""
    for d in generated[0]:
        ego = np.asarray(d["history"]["ego"])
        assert ego[:, 0].tolist() == [-1.5, -1.0, -0.5, 0.0]
        assert ego[-1, 4:].tolist() == d["ego"]["velocity"] + d["ego"]["acceleration"]
        assert np.allclose(ego[-1, 1:4], 0.0)
        mean_speed = (ego[1:, 4] + ego[:-1, 4]) / 2  # constant acceleration over each 0.5 s, no stop in it
        moved = np.hypot(*np.diff(ego[:, 1:3], axis=0).T) / 0.5
        ok = (ego[:, 4] > 0).all()
        assert not ok or np.allclose(moved, mean_speed, atol=0.02), d["token"]
        for a in d["agents"]:
            rows = np.asarray(d["history"]["agents"][a["id"]])
            assert np.allclose(rows[-1, 1:], a["poses"][0], atol=1e-3), (d["token"], a["id"])


def test_every_lane_change_label_ends_two_metres_from_the_route():
    from laviplan.actions import route_offset

    scenes, stats = generate_scenes(120, seed=11)
    changes = [d for d in scenes if "Change" in d["primitive"]]
    assert len(changes) >= 8
    for d in changes:
        side = route_offset(d["route"], d["expert"][-1][:2])
        assert abs(side) >= 2.0 and (side > 0) == d["primitive"].startswith("<LeftChange"), d["token"]
    assert all(d.get("lane_change") for d in changes)  # and every one is a change the expert meant
    assert sum(stats["pose_only_differs"].values()) >= 1  # the pose-only reading would label some otherwise
