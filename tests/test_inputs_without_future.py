"""Every model input is free of the answer: the expert's future changes nothing a model reads.

Two levels: the stored expert perturbed after generation, and the generator itself run from the
same random stream with another intent of the expert (desired speed, lane change, stopping), so
that nothing it computes from the expert's plan can reach an input. Both hold for the follow-up
frames of a drive too: a frame's inputs come from its present and past (the expert's plans of the
frames before it, as driven), never from its own expert. The expert's primitive, as advice,
enters only where it is a label: training rows and the oracle row.
"""

import copy
import dataclasses
import json

import numpy as np
import pytest

from laviplan.actions import parse_action
from laviplan.data.advice import dag_prompt_rows, dag_prompt_text
from laviplan.data.raster import render_bev
from laviplan.data.scenes import Scene
from laviplan.data.synth.bev import follow_up_frames, generate_scene, generate_scenes
from laviplan.eval.navsim import baseline_trajectory
from laviplan.models.diffusion_inputs import SceneTensors

SCENES, _ = generate_scenes(40, seed=4)
#: Follow-up frames of drives (frames 1 and 2 at 0.5 s and 1 s), perturbed like the first frames.
LATER = [d for d in generate_scenes(8, seed=4, follow_up=2)[0] if d.get("prev_token")]
ADVISOR_ANSWER = parse_action("<Straight, Keep>")  # what an advisor answered from the inputs


def _distance_to_polyline(line: np.ndarray, p: np.ndarray) -> float:
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
    return float(np.linalg.norm(a + t[:, None] * ab - p, axis=1).min())


def model_inputs(d: dict, tmp_path) -> dict[str, bytes]:
    """Everything a model reads of a scene, as bytes: the advisor's prompt, row and image; the DiT's
    condition tensors on the none, advisor and default advice paths; the baselines' plans."""
    s = Scene.model_validate(d | {"image": "images/x.png"})
    row = {k: v for k, v in dag_prompt_rows([s], tmp_path)[0].items() if k != "primitive"}  # the label column
    out = {"prompt": dag_prompt_text(s).encode(), "advisor_row": json.dumps(row, sort_keys=True).encode(),
           "advisor_image": render_bev(s, size=112).tobytes()}
    for path, advice in (("none", [None]), ("advisor", [ADVISOR_ANSWER]), ("default", None)):
        cond = SceneTensors.from_scenes([s], 64, advice=advice).condition([0])
        for key, value in cond.items():  # raster, ego, command, advice
            out[f"dit/{path}/{key}"] = value.numpy().tobytes()
    for planner in ("constant_velocity", "stop"):  # baselines plan from inputs only
        out[f"baseline/{planner}"] = baseline_trajectory(s, planner).tobytes()
    return out


def test_changing_the_expert_future_changes_no_model_input(tmp_path):
    assert len(LATER) >= 8
    for d in SCENES[:12] + LATER[:8]:
        other = copy.deepcopy(d)
        other["expert"] = (np.asarray(d["expert"]) + [[4.0, -2.5, 0.4]]).tolist()
        other["primitive"] = "<Left, Stop>"
        assert model_inputs(d, tmp_path) == model_inputs(other, tmp_path)


def test_changing_the_agents_future_changes_no_model_input(tmp_path):
    """The DiT's motion channel and the present ego state come from the past: an agent's future
    poses (t > 0) change nothing."""
    moved = 0
    for d in SCENES[:12] + LATER[:8]:
        other = copy.deepcopy(d)
        for a in other["agents"]:
            poses = np.asarray(a["poses"])
            poses[1:, :2] += np.linspace(0.5, 20.0, len(poses) - 1)[:, None] * [1.0, 0.3]
            a["poses"] = poses.tolist()
            moved += 1
        assert model_inputs(d, tmp_path) == model_inputs(other, tmp_path)
    assert moved > 20


def _other_intents(intent):
    """The expert's intent changed one part at a time: desired speed, lane change, stopping."""
    yield dataclasses.replace(intent, desired_speed=intent.desired_speed + 4.0)
    yield dataclasses.replace(intent, desired_speed=max(2.0, intent.desired_speed - 4.0))
    yield dataclasses.replace(intent, stop=not intent.stop)
    for change in (-1, 0, 1):
        if change != intent.change:
            yield dataclasses.replace(intent, change=change)
    if intent.driver is not None:  # the logged driver's own preferred speed and reaction
        d = intent.driver
        yield dataclasses.replace(intent, driver=dataclasses.replace(d, speed_factor=d.speed_factor + 0.3))
        yield dataclasses.replace(intent, driver=dataclasses.replace(d, reaction=d.reaction + 0.5, headway=d.headway + 1))


def _drove_otherwise(a: dict, b: dict) -> bool:
    """The log or the reference planner differs."""
    return a["expert"] != b["expert"] or a.get("reference") != b.get("reference")


def test_generator_inputs_do_not_depend_on_the_expert_intent(tmp_path):
    """Same random stream, another intent: the expert's future changes, no model input does."""
    tried = changed = 0
    kinds = set()
    for i in range(16):
        base, facts = generate_scene(np.random.default_rng([7, i]), f"t{i}", intent_rng=np.random.default_rng([7, i, 1]),
                                     check=False)
        inputs = model_inputs(base, tmp_path)
        for intent in _other_intents(facts["intent"]):
            try:
                other, _ = generate_scene(np.random.default_rng([7, i]), f"t{i}", intent=intent, check=False)
            except ValueError as exc:  # a lane change into a lane the road does not have
                assert "no lane on that side" in str(exc)
                continue
            tried += 1
            if _drove_otherwise(other, base):
                changed += 1
                kinds.add(facts["scenario"])
            assert model_inputs(other, tmp_path) == inputs, (i, intent)
    assert tried >= 50 and changed >= 0.6 * tried, (tried, changed)
    assert len(kinds) >= 4  # several scenarios, not one


def test_a_follow_up_frames_inputs_do_not_depend_on_its_own_intent(tmp_path):
    """Frame 2 of a drive with another intent of its own expert (frame 1's plan, which the ego
    drove to get there, unchanged): its expert changes, no input of it does, and frame 1 stays as
    it was."""
    tried = changed = 0
    for i in range(12):
        first = generate_scene(np.random.default_rng([7, i]), f"t{i}", intent_rng=np.random.default_rng([7, i, 1]),
                               check=False)
        base, _ = follow_up_frames(first, 2, check=False)
        if len(base) < 2:
            continue  # the drive reached an intersection's centre
        intent = first[1]["intent"]
        inputs = model_inputs(base[1][0], tmp_path)
        for other in _other_intents(intent):
            try:
                frames, _ = follow_up_frames(first, 2, intents=[intent, other], check=False)
            except ValueError as exc:
                assert "no lane on that side" in str(exc)
                continue
            tried += 1
            assert frames[0][0] == base[0][0]
            changed += _drove_otherwise(frames[1][0], base[1][0])
            assert model_inputs(frames[1][0], tmp_path) == inputs, (i, other)
    assert tried >= 30 and changed >= 0.5 * tried, (tried, changed)


def test_default_advice_is_used_only_where_it_is_labelled(tmp_path, monkeypatch):
    """The expert primitive as advice: in training rows (pretraining / RFT data) and the oracle
    row (``--advice expert``) only; never on the none, advisor, file or default paths."""
    import laviplan.data.scenes as scenes_module
    from laviplan.eval import planner
    from laviplan.models.diffusion import NO_ADVICE
    from laviplan.train.diffusion import loop as train_diffusion

    calls = []
    original = scenes_module.expert_action

    def spy(scene):
        calls.append(scene.token)
        return original(scene)

    monkeypatch.setattr(scenes_module, "expert_action", spy)
    scenes = [Scene.model_validate(d | {"image": f"images/{d['token']}.png"}) for d in SCENES[:4]]

    default = SceneTensors.from_scenes(scenes, 32)
    assert (default.advice == NO_ADVICE).all() and default.actions == [None] * 4
    assert planner.load_advice("none", scenes)[0] == [None] * 4
    advice_file = tmp_path / "advice.jsonl"
    advice_file.write_text("".join(json.dumps({"token": s.token, "advice": "<Left, Acc>"}) + "\n" for s in scenes))
    assert [str(a) for a in planner.load_advice(str(advice_file), scenes)[0]] == ["<Left, Acc>"] * 4
    # The advisor reads its rows without the label column.
    (tmp_path / "advisor").mkdir()
    (tmp_path / "advisor" / "config.json").write_text("{}")
    scenes_file = tmp_path / "scenes.jsonl"
    from laviplan.data.scenes import write_scenes

    write_scenes(scenes_file, scenes)
    for s in scenes:
        (tmp_path / s.image).parent.mkdir(exist_ok=True)
        (tmp_path / s.image).write_bytes(b"")
    seen_rows = []
    monkeypatch.setattr("laviplan.eval.advice.advise_scenes",
                        lambda model, rows, cfg: seen_rows.extend(rows) or ["<Right, Dec>"] * len(rows))
    assert [str(a) for a in planner.load_advice(f"advisor:{tmp_path / 'advisor'}", scenes,
                                                scenes_path=scenes_file)[0]] == ["<Right, Dec>"] * 4
    assert seen_rows and all(set(r) == {"id", "prompt", "images"} for r in seen_rows)  # no "primitive"
    calls.clear()

    oracle, _ = planner.load_advice("expert", scenes)
    assert calls == [s.token for s in scenes] and oracle == [original(s) for s in scenes]
    calls.clear()
    from types import SimpleNamespace

    _, train = train_diffusion._load_split(SimpleNamespace(scenes=str(scenes_file)), "train", "data.train_split", 32)
    assert len(train) == 4 and len(calls) == 4  # every training row carries its label
    assert train.actions == [original(s) for s in scenes]


def test_from_scenes_rejects_unknown_advice_names():
    s = Scene.model_validate(SCENES[0])
    with pytest.raises(ValueError, match="'expert'"):
        SceneTensors.from_scenes([s], 32, advice="oracle")
    with pytest.raises(ValueError, match="need 1 advice entries"):
        SceneTensors.from_scenes([s], 32, advice=[None, None])


def test_route_is_lane_level_and_never_the_lane_change():
    changes = [d for d in SCENES if d.get("lane_change")]
    assert changes, "the test set must contain lane changes"
    for d in changes:
        end = np.asarray(d["expert"])[-1, :2]
        assert _distance_to_polyline(np.asarray(d["route"]), end) >= 2.0, d["token"]
        assert d["lane_change"] in ("left", "right")
    # the command reads the road, not the expert: on straight layouts with a lane change it is straight
    for d in changes:
        heading_change = np.degrees(abs(np.arctan2(*np.diff(np.asarray(d["route"])[[0, -1]], axis=0)[0][::-1])))
        if heading_change < 5:
            assert d["command"] == "straight", d["token"]


#: The one prompt option whose model inputs may depend on the ground truth: it pre-fills the first
#: ground-truth points for evaluation only, and its rows are labelled "given k ground-truth points".
PREFILL_EXEMPTION = {"given_points"}


def test_roadwork_prompt_inputs_ignore_the_path_but_for_the_one_labelled_option():
    """A ROADWork row's model inputs (prompt and images) are the same for two different ground-truth
    paths under every ``PromptConfig`` option set away from its default, except ``given_points``.
    Every option must be listed here, so a new one is checked too; the exemption is that one only."""
    from types import SimpleNamespace

    from laviplan.data.prompts import PromptConfig, sample_to_row

    alternatives = {
        "instruction": ["Plan {num_points} points on the {width} x {height} image."],
        "system": ["You drive."],
        "answer_frame": ["resized", "norm1000"],
        "resized_longest_edge": [224],
        "num_points": [10],
        "think": [False],
        "no_description": [["Road."]],
        "given_points": [1, 5],
    }
    assert set(alternatives) == set(PromptConfig.model_fields), "list every prompt option above"
    t = np.linspace(0, 1, 20)
    path = np.stack([320 + 40 * t**2, 191 - 100 * t], 1)
    sample = SimpleNamespace(id="r", image_path="images/r.jpg", width=640, height=192, trajectory=path,
                             description="Road.", objects=[{"category_id": "Cone"}])
    # the path replaced point by point (not shifted): a leak of a difference between points shows too
    replaced = np.stack([np.random.default_rng(3).uniform(0, 640, 20), np.random.default_rng(4).uniform(0, 192, 20)], 1)
    other = SimpleNamespace(**{**vars(sample), "trajectory": replaced})

    def inputs(s, cfg):
        row = sample_to_row(s, cfg, with_completion=False)
        return json.dumps({"prompt": row["prompt"], "images": row["images"]}, sort_keys=True)

    leaking = set()
    for name, values in alternatives.items():
        for value in values:
            cfg = PromptConfig(**{name: value})
            if inputs(sample, cfg) != inputs(other, cfg):
                leaking.add(name)
    assert inputs(sample, PromptConfig()) == inputs(other, PromptConfig())
    assert leaking == PREFILL_EXEMPTION
