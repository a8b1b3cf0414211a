"""Every model input is free of the answer: the expert's future changes nothing a model reads."""

import copy

import numpy as np
import torch

from laviplan.data.advice import dag_prompt_text
from laviplan.data.scenes import Scene, render_bev
from laviplan.data.synth.bev import generate_scenes
from laviplan.eval.navsim import baseline_trajectory
from laviplan.models.diffusion_inputs import SceneTensors

SCENES, _ = generate_scenes(40, seed=4)


def _distance_to_polyline(line: np.ndarray, p: np.ndarray) -> float:
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
    return float(np.linalg.norm(a + t[:, None] * ab - p, axis=1).min())


def test_changing_the_expert_future_changes_no_model_input():
    for d in SCENES[:12]:
        other = copy.deepcopy(d)
        other["expert"] = (np.asarray(d["expert"]) + [[4.0, -2.5, 0.4]]).tolist()
        other["primitive"] = "<Left, Stop>"
        a, b = Scene.model_validate(d), Scene.model_validate(other)
        assert dag_prompt_text(a) == dag_prompt_text(b)  # advisor prompt text
        assert render_bev(a, size=112).tobytes() == render_bev(b, size=112).tobytes()  # advisor image
        ta = SceneTensors.from_scenes([a], 64, advice=[None]).condition([0])
        tb = SceneTensors.from_scenes([b], 64, advice=[None]).condition([0])
        for key in ("raster", "ego", "command", "advice"):  # the DiT's condition tensors
            assert torch.equal(ta[key], tb[key]), key
        for planner in ("constant_velocity", "stop"):  # baselines plan from inputs only
            assert np.array_equal(baseline_trajectory(a, planner), baseline_trajectory(b, planner))


def test_route_is_lane_level_and_never_the_lane_change():
    changes = [d for d in SCENES if d.get("lane_change")]
    assert changes, "the test set must contain lane changes"
    for d in changes:
        end = np.asarray(d["expert"])[-1, :2]
        assert _distance_to_polyline(np.asarray(d["route"]), end) >= 2.0, d["token"]
        assert d["lane_change"] in ("visible_reason", "no_visible_reason")
    # the command reads the road, not the expert: on straight layouts with a lane change it is straight
    for d in changes:
        heading_change = np.degrees(abs(np.arctan2(*np.diff(np.asarray(d["route"])[[0, -1]], axis=0)[0][::-1])))
        if heading_change < 5:
            assert d["command"] == "straight", d["token"]
