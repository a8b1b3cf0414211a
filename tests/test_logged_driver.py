"""synth-bev's logged driver is a human-like driver apart from the rule-based reference planner.

The log (the scene's ``expert``) comes from the same present and past as the reference, reads
nothing after its own present, is never filtered, and labels the scene; the rule-based planner is
the ``reference`` (EP's normaliser) and what the re-draw filter checks. ``log="rule-based"``
writes the scenes of earlier versions.
"""

import copy
import dataclasses
import hashlib
import json

import numpy as np
import pytest

from laviplan.actions import classify_on_route, format_action
from laviplan.data.scenes import Scene, read_scenes, write_scenes
from laviplan.data.synth.bev import generate_scene, generate_scenes
from laviplan.data.synth.bev import scene as bev_scene
from laviplan.data.synth.bev.expert import _expert_path, _human_path
from laviplan.data.synth.bev.paths import N_PAST
from laviplan.eval.navsim import baseline_trajectory, evaluate_navsim
from laviplan.metrics.pdm import score_scenes
from test_inputs_without_future import model_inputs


@pytest.fixture(scope="module")
def both():
    human, _ = generate_scenes(30, seed=12)
    rule, _ = generate_scenes(30, seed=12, log="rule-based")
    return human, rule


def _firsts(seed: int, n: int):
    out = []
    for i in range(n):
        first = generate_scene(np.random.default_rng([seed, i]), f"t{i}", intent_rng=np.random.default_rng([seed, i, 1]),
                               check=False, driver_rng=np.random.default_rng([seed, i, 2]))
        out.append(first)
    return out


def _future_replaced(world, k: int, rng) -> object:
    """The world with every agent's track after step ``k`` (t > 0.1 k s) replaced pose by pose."""
    w = copy.copy(world)
    agents = []
    for a in world.agents:
        track = a.track.copy()
        start = N_PAST + k + 1
        n = len(track) - start
        track[start:] = np.column_stack([rng.uniform(-5, 40, n), rng.uniform(-6, 6, n), rng.uniform(-0.6, 0.6, n)])
        agents.append(dataclasses.replace(a, track=track))
    w.agents = agents
    return w


def _log_arc(world, intent, token):
    out = bev_scene._frame(world, intent, _expert_path(world, intent, token), token, False,
                           _human_path(world, intent, token))
    return out[1]["plan"].s


def test_the_logged_driver_reads_the_present_and_past_only():
    """Replace every agent's future after step k pose by pose: the log up to step k (its arc at
    t <= 0.1 k s) is unchanged, for k = 0 (only the present) and k = 15 and 30. The reference
    planner obeys the same rule. A driver planted to read the others 1 s ahead fails the check."""
    rng = np.random.default_rng(0)
    moved = 0
    for scene, facts in _firsts(21, 14):
        world, intent, token = facts["world"], facts["intent"], scene["token"]
        base = _log_arc(world, intent, token)
        for k in (0, 15, 30):
            other = _log_arc(_future_replaced(world, k, rng), intent, token)
            np.testing.assert_array_equal(other[:k + 1], base[:k + 1])
            moved += not np.array_equal(other, base)
    assert moved >= 5  # the futures did matter later in the log


def test_a_driver_reading_the_future_fails_the_check(monkeypatch):
    real = bev_scene._obstacles

    def ahead(path, agents):  # each step sees the others 1 s later
        s, act = real(path, agents)
        idx = np.minimum(np.arange(s.shape[1]) + 10, s.shape[1] - 1)
        return s[:, idx], act[:, idx]

    monkeypatch.setattr(bev_scene, "_obstacles", ahead)  # the obstacles _frame reads
    rng = np.random.default_rng(0)
    broken = 0
    for scene, facts in _firsts(21, 14):
        world, intent, token = facts["world"], facts["intent"], scene["token"]
        base = _log_arc(world, intent, token)
        other = _log_arc(_future_replaced(world, 15, rng), intent, token)
        broken += not np.array_equal(other[:16], base[:16])
    assert broken >= 3


def test_the_log_is_not_the_reference_and_labels_the_scene(both):
    human, rule = both
    scenes = [Scene.model_validate(d) for d in human]
    assert all(s.reference is not None for s in scenes)
    assert sum(not np.allclose(s.expert_array, s.reference_array) for s in scenes) >= 25
    for s in scenes:  # the label is the log's primitive, never the reference's
        assert s.primitive == format_action(classify_on_route(s.expert_array, s.route_array, dt=0.5, v0=s.ego.speed))
    ref = score_scenes(scenes, [s.reference_array[None] for s in scenes])
    assert all(r["pdms"][0] == 1.0 for r in ref)  # the filter reads the reference
    log = score_scenes(scenes, [s.expert_array[None] for s in scenes])
    assert np.mean([r["ep"][0] for r in log]) < 0.97  # the human makes less progress than the reference
    # Same worlds, same inputs: the log changes no model input (the picture, the prompt, the DiT's).
    assert [d["token"] for d in human] == [d["token"] for d in rule]


def test_model_inputs_do_not_depend_on_which_driver_logs(both, tmp_path):
    human, rule = both
    for h, r in zip(human[:10], rule[:10]):
        assert model_inputs(h, tmp_path) == model_inputs(r, tmp_path)
        assert r["reference"] is None and r["expert"] == h["reference"]


def test_rule_based_log_is_the_earlier_generator_byte_for_byte():
    """The sha256 of 6 drives (seed 2, one follow-up frame) with the rule-based log is the one the
    generator wrote before the logged driver existed (computed with that version)."""
    scenes, _ = generate_scenes(6, seed=2, follow_up=1, log="rule-based")
    digest = hashlib.sha256(json.dumps(scenes, sort_keys=True).encode()).hexdigest()
    assert digest == "7e2ba348a3a49d955ac95367b9c3992b63b608a437f7bd657d6eb2fd0e271363"


def test_old_scene_files_load_and_score_unchanged(both, tmp_path):
    """An old file (reference null): the log and the reference are the same trajectory, PDMS 1;
    `--planner expert` stays an alias of `log`."""
    _, rule = both
    path = tmp_path / "scenes.jsonl"
    write_scenes(path, [Scene.model_validate(d) for d in rule[:8]])
    old = read_scenes(path)
    assert all(s.reference is None for s in old)
    np.testing.assert_array_equal(baseline_trajectory(old[0], "reference"), baseline_trajectory(old[0], "log"))
    scores = {p: evaluate_navsim(path, planner=p)["pdms"] for p in ("log", "expert", "reference")}
    assert scores == {"log": 1.0, "expert": 1.0, "reference": 1.0}
    from typer.testing import CliRunner

    from laviplan.cli import app

    res = CliRunner().invoke(app, ["eval", "navsim", "--scenes", str(path), "--planner", "reference"])
    assert res.exit_code == 0 and "| reference" in res.output and "100.0" in res.output, res.output


def test_unknown_log_is_an_error():
    with pytest.raises(ValueError, match="log must be one of"):
        generate_scene(np.random.default_rng(0), "t", log="robot")
