"""Leak tests that replace the future pose by pose, so a leak of a *difference* between future
poses is caught, not only a leak of a pose.

``tests/test_inputs_without_future.py`` perturbs the stored expert by one constant shift: a model
input computed from the expert's acceleration (a second difference of its poses) would pass it.
Here every future pose is replaced independently (expert, agents), every light's future states
are flipped (synth-bev's lights never change; converted NAVSIM lights do), and synth-road's plan
(where the car later drives) is changed with the world it drives through held fixed. Each check
is also run against a leak planted on purpose, to show that it fails where it should.
"""

import copy

import numpy as np
import pytest

import test_inputs_without_future as base
from laviplan.data.scenes import TRAJ_DT
from test_inputs_without_future import LATER, SCENES, model_inputs


def _random_poses(rng: np.random.Generator, n: int) -> list[list[float]]:
    """``n`` poses drawn independently: no two consecutive ones keep a difference."""
    return np.column_stack([rng.uniform(-5, 40, n), rng.uniform(-6, 6, n), rng.uniform(-0.6, 0.6, n)]).tolist()


def expert_replaced(d: dict, rng: np.random.Generator) -> dict:
    other = copy.deepcopy(d)
    other["expert"] = _random_poses(rng, len(d["expert"]))
    other["primitive"] = "<Left, Stop>"
    return other


def expert_shifted(d: dict) -> dict:
    """The old check's perturbation: every pose moved by one constant."""
    other = copy.deepcopy(d)
    other["expert"] = (np.asarray(d["expert"]) + [[4.0, -2.5, 0.4]]).tolist()
    return other


def agents_replaced(d: dict, rng: np.random.Generator) -> dict:
    """Every agent's future poses (t > 0) replaced one by one; the present (t = 0) and the past
    (``history``) kept."""
    other = copy.deepcopy(d)
    for a in other["agents"]:
        poses = np.asarray(a["poses"], float)
        poses[1:, :3] = np.asarray(_random_poses(rng, len(poses) - 1))
        a["poses"] = poses.tolist()
    return other


def lights_changing(d: dict) -> dict:
    """Every light keeps its present state (t = 0) and flips at every later time: a light that
    changes within the horizon (synth-bev's never do)."""
    other = copy.deepcopy(d)
    for light in other["traffic_lights"]:
        light["red"] = [light["red"][0]] + [not r for r in light["red"][1:]]
    return other


FIXTURE = SCENES[:12] + LATER[:8]
WITH_LIGHTS = [d for d in SCENES if d.get("traffic_lights")]


def test_replacing_the_expert_future_pose_by_pose_changes_no_model_input(tmp_path):
    rng = np.random.default_rng(0)
    for d in FIXTURE:
        assert model_inputs(d, tmp_path) == model_inputs(expert_replaced(d, rng), tmp_path), d["token"]


def test_replacing_the_agents_future_pose_by_pose_changes_no_model_input(tmp_path):
    rng = np.random.default_rng(1)
    with_agents = [d for d in FIXTURE if d["agents"]]
    assert len(with_agents) >= 10
    for d in with_agents:
        assert model_inputs(d, tmp_path) == model_inputs(agents_replaced(d, rng), tmp_path), d["token"]


def test_a_light_that_changes_within_the_horizon_changes_no_model_input(tmp_path):
    assert len(WITH_LIGHTS) >= 8
    for d in WITH_LIGHTS:
        other = lights_changing(d)
        assert other["traffic_lights"] != d["traffic_lights"]
        assert model_inputs(d, tmp_path) == model_inputs(other, tmp_path), d["token"]


# --------------------------------------------------------------------------- the checks fail on a leak


def _leak_into_prompt(monkeypatch, extra) -> None:
    """Plant a leak: the advisor's prompt gains ``extra(scene)``."""
    original = base.dag_prompt_text
    monkeypatch.setattr(base, "dag_prompt_text", lambda s: original(s) + f" [{extra(s)}]")


def test_an_acceleration_from_the_expert_future_passes_the_shift_and_fails_the_replacement(tmp_path, monkeypatch):
    """The expert's x acceleration at t = 0.5 s, (x2 - 2 x1 + x0) / dt^2, is the same after a
    constant shift, so the shift check cannot see it; the pose-by-pose replacement does."""

    def accel(s):
        x = s.expert_array[:3, 0]
        return f"{(x[2] - 2 * x[1] + x[0]) / TRAJ_DT**2:.3f}"

    _leak_into_prompt(monkeypatch, accel)
    d = FIXTURE[0]
    assert model_inputs(d, tmp_path) == model_inputs(expert_shifted(d), tmp_path)
    assert model_inputs(d, tmp_path) != model_inputs(expert_replaced(d, np.random.default_rng(0)), tmp_path)


def test_an_agent_velocity_from_the_future_fails_the_replacement(tmp_path, monkeypatch):
    """An agent's velocity between its poses at 0.5 s and 1 s (future) read into the prompt."""

    def velocity(s):
        p = np.asarray(s.agents[0].poses, float)
        return f"{(p[2, 0] - p[1, 0]) / TRAJ_DT:.3f}"

    _leak_into_prompt(monkeypatch, velocity)
    d = next(d for d in FIXTURE if d["agents"])
    assert model_inputs(d, tmp_path) != model_inputs(agents_replaced(d, np.random.default_rng(1)), tmp_path)


def test_a_red_light_read_from_4_s_ahead_fails_the_changing_light(tmp_path, monkeypatch):
    """The raster drawn with the lights of t = 4 s instead of t = 0: synth-bev's constant lights
    hide it; a light that changes within the horizon shows it."""
    import laviplan.data.raster as raster_module

    original = raster_module.red_lanes
    monkeypatch.setattr(raster_module, "red_lanes", lambda scene, t=0.0: original(scene, 4.0))
    d = WITH_LIGHTS[0]
    same = copy.deepcopy(d)
    assert model_inputs(d, tmp_path) == model_inputs(same, tmp_path)  # constant lights: invisible
    assert model_inputs(d, tmp_path) != model_inputs(lights_changing(d), tmp_path)


# --------------------------------------------------------------------------- synth-road


def _road_scenes(n: int):
    from laviplan.data.synth.road import make_scene

    return [make_scene(np.random.default_rng([11, i]), 320, 180, weather_p=0.3) for i in range(n)]


def _other_plans(scene):
    """The same world (road, lanes, closure, objects, ego pose), another plan: the target lane,
    the window of the lane change, how far the path reaches."""
    import dataclasses

    for lane in range(scene.n_lanes):
        if lane != scene.target_lane:
            yield dataclasses.replace(scene, target_lane=lane, shift_start=scene.z_near + 1.0,
                                      shift_end=scene.z_near + 9.0)
    yield dataclasses.replace(scene, path_far=scene.path_far + 8.0)


def road_inputs(scene, tmp_path) -> dict[str, bytes]:
    """What LaViPlan's model reads of a synth-road scene: the rendered image and the prompt row
    (the row without its labels: ``trajectory`` and ``completion``)."""
    import json

    from laviplan.data.prompts import sample_to_row
    from laviplan.data.synth.road import render_scene, scene_record

    record, _ = scene_record(scene, "r0", "images/r0.jpg", 20)
    sample = {"id": "r0", "image_path": str(tmp_path / "r0.jpg"), "width": scene.width, "height": scene.height,
              "trajectory": [[p["x"], p["y"]] for p in record["trajectory"]], "description": record["description"],
              "objects": record["objects"]}
    row = {k: v for k, v in sample_to_row(sample).items() if k not in ("trajectory", "completion")}
    return {"image": render_scene(scene).tobytes(), "row": json.dumps(row, sort_keys=True).encode()}


def test_synth_road_inputs_do_not_depend_on_the_plan(tmp_path):
    """Another plan moves the ground-truth path; the image and the prompt stay byte for byte."""
    from laviplan.data.synth.road import scene_record

    tried = moved = 0
    for scene in _road_scenes(12):
        inputs = road_inputs(scene, tmp_path)
        path = scene_record(scene, "r0", "x.jpg", 20)[0]["trajectory"]
        for other in _other_plans(scene):
            tried += 1
            moved += scene_record(other, "r0", "x.jpg", 20)[0]["trajectory"] != path
            assert road_inputs(other, tmp_path) == inputs
    assert tried >= 20 and moved >= 0.8 * tried, (tried, moved)


def test_a_path_drawn_into_the_synth_road_image_fails_the_check(tmp_path, monkeypatch):
    """A planted leak: the ground-truth path drawn into the picture."""
    import cv2

    import laviplan.data.synth.road as road

    original = road.render_scene

    def leaky(scene):
        img = original(scene).copy()
        pts = np.round(scene.trajectory(20)).astype(np.int32)
        cv2.polylines(img, [pts], False, (0, 255, 255), 2)
        return img

    monkeypatch.setattr(road, "render_scene", leaky)
    scene = _road_scenes(1)[0]
    other = next(iter(_other_plans(scene)))
    with pytest.raises(AssertionError):
        assert road_inputs(other, tmp_path) == road_inputs(scene, tmp_path)
