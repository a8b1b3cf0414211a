"""The joint planner evaluation, the diffusion CLI end to end, and the demo's planner stage."""

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from laviplan.cli import app
from laviplan.config import ConfigError, load_config
from laviplan.data.scenes import Scene, write_scenes
from laviplan.data.synth.bev import generate_scenes
from laviplan.eval.planner import load_advice, plan_scenes, score_planner, score_planners


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def scenes_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bev")
    dicts, _ = generate_scenes(40, seed=3)
    write_scenes(folder / "scenes.jsonl", [Scene.model_validate(d) for d in dicts])
    return folder


def _scenes(folder, split=None):
    from laviplan.models.diffusion_inputs import load_scenes

    return load_scenes(folder, split=split)


def test_score_planners_batched_equals_one_call_per_planner(scenes_dir):
    """Each scene is scored once for every planner; the rows equal one call per planner."""
    from laviplan.eval.navsim import baseline_trajectory

    scenes = _scenes(scenes_dir)[:12]
    rng = np.random.default_rng(0)
    trajs = {name: np.stack([baseline_trajectory(sc, name) for sc in scenes]) for name in ("expert", "stop")}
    trajs["noisy"] = trajs["expert"] + rng.normal(0, 1.0, trajs["expert"].shape)
    advice, _ = load_advice("expert", scenes)
    batched = score_planners(scenes, trajs, advice)
    for name, traj in trajs.items():  # equal up to float rounding (the batch's shape orders some sums)
        one = score_planner(scenes, traj, advice)
        assert batched[name]["metrics"] == pytest.approx(one["metrics"], rel=1e-12, abs=1e-12)
        assert [r["token"] for r in batched[name]["scenes"]] == [r["token"] for r in one["scenes"]]
        for a, b in zip(batched[name]["scenes"], one["scenes"]):
            assert {k: v for k, v in a.items() if k != "token"} == pytest.approx(
                {k: v for k, v in b.items() if k != "token"}, rel=1e-12, abs=1e-12)
    with pytest.raises(ConfigError, match="'stop': 3 trajectories for 12 scenes"):
        score_planners(scenes, {"stop": trajs["stop"][:3]})


def test_load_advice_expert_and_file(scenes_dir, tmp_path):
    scenes = _scenes(scenes_dir)[:3]
    actions, counts = load_advice("expert", scenes)
    assert [str(a) for a in actions] == [s.primitive for s in scenes] and counts["unparseable"] == 0
    f = tmp_path / "advice.jsonl"
    f.write_text("\n".join(json.dumps(r) for r in [
        {"token": scenes[0].token, "advice": "<Left, Acc>"},
        {"id": scenes[1].token, "completion": "<think>x</think><answer><Straight, Stop></answer>"},
        {"token": scenes[2].token, "prediction": "no idea"},
    ]) + "\n")
    actions, counts = load_advice(f, scenes)
    assert [str(a) if a else None for a in actions] == ["<Left, Acc>", "<Straight, Stop>", None]
    assert counts == {"parsed": 2, "unparseable": 1}
    f.write_text(json.dumps({"token": scenes[0].token, "advice": "<Left, Acc>"}) + "\n")
    with pytest.raises(ConfigError, match=f"no advice for scene token '{scenes[1].token}'"):
        load_advice(f, scenes)
    f.write_text("{oops\n")
    with pytest.raises(ConfigError, match=r"advice.jsonl line 1: invalid JSON"):
        load_advice(f, scenes)
    with pytest.raises(ConfigError, match="advisor folder not found"):
        load_advice(f"advisor:{tmp_path / 'nope'}", scenes, scenes_path=scenes_dir / "scenes.jsonl")
    with pytest.raises(ConfigError, match="advice file not found"):
        load_advice(tmp_path / "nope.jsonl", scenes)
    actions, counts = load_advice("none", scenes)
    assert actions == [None] * 3 and counts == {"parsed": 0, "unparseable": 0}


def test_live_advisor_answers_each_scene_first(tmp_path):
    """advisor:DIR runs a saved advisor on the scenes (its prompt and image), then plans with its answers."""
    from laviplan.data.synth.bev import synth_bev
    from laviplan.models.diffusion_inputs import load_scenes
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm

    synth_bev(tmp_path / "bev", n=4, seed=0, image_size=64)
    build_tiny_vlm(TinyVLMConfig(hidden_size=32, num_layers=1, intermediate_size=64), tmp_path / "advisor")
    scenes = load_scenes(tmp_path / "bev")
    actions, counts = load_advice(f"advisor:{tmp_path / 'advisor'}", scenes, scenes_path=tmp_path / "bev" / "scenes.jsonl")
    assert len(actions) == 4 and counts["parsed"] + counts["unparseable"] == 4


def test_cli_pretrain_rft_and_joint_eval(scenes_dir, tmp_path):
    runner = CliRunner()
    tiny = ["model.d_model=32", "model.n_layers=1", "model.raster_size=32", "model.encoder_channels=[8,16]",
            "model.num_train_timesteps=100"]
    pre = tmp_path / "pre"
    res = runner.invoke(app, ["diffusion", "pretrain", "--config", "configs/advice/tiny_dpretrain.yaml",
                              f"data.scenes={scenes_dir}", f"output_dir={pre}", "train.steps=6",
                              "train.batch_size=8", "train.save_every=3", *tiny])
    assert res.exit_code == 0, res.output
    assert (pre / "model" / "model.safetensors").is_file() and (pre / "checkpoints" / "checkpoint-6").is_dir()
    rft = tmp_path / "rft"
    res = runner.invoke(app, ["diffusion", "rft", "--config", "configs/advice/tiny_t5_drft.yaml",
                              f"data.scenes={scenes_dir}", f"output_dir={rft}", f"init_from={pre}",
                              "train.steps=2", "train.scenes_per_step=2", "train.group_size=4",
                              "train.eval_scenes=2", "train.bc_batch_size=4"])
    assert res.exit_code == 0, res.output
    rows = [json.loads(x) for x in (rft / "metrics.jsonl").read_text().splitlines()]
    assert any("train/align" in r and "train/safe" in r and "train/smooth" in r for r in rows)
    out = tmp_path / "eval"
    res = runner.invoke(app, ["eval", "navsim", "--scenes", str(scenes_dir / "scenes.jsonl"), "--split", "test",
                              "--planner", "constant_velocity", "--planner", f"reference={pre}",
                              "--planner", f"rft={rft / 'model'}", "--planner", "expert", "--output", str(out)])
    assert res.exit_code == 0, res.output
    assert "| reference" in res.output and "| rft" in res.output and "Coll.%" in res.output
    table = json.loads((out / "metrics.json").read_text())
    assert list(table) == ["constant_velocity", "reference", "rft", "expert"]
    # the written predictions follow the contract: eval navsim --predictions scores them the same
    from laviplan.eval.navsim import evaluate_navsim

    write_scenes(tmp_path / "test.jsonl", _scenes(scenes_dir, "test"))
    # The expert row is the log (a human-like driver, not the metric's optimum): it scores what
    # `--planner log` does; the rule-based reference, which the generator's filter reads, scores 1.
    assert table["expert"]["alignment"] == 1.0
    assert table["expert"]["pdms"] == pytest.approx(evaluate_navsim(tmp_path / "test.jsonl", planner="log")["pdms"])
    assert evaluate_navsim(tmp_path / "test.jsonl", planner="reference")["pdms"] == pytest.approx(1.0)
    again = evaluate_navsim(tmp_path / "test.jsonl", predictions=out / "rft" / "predictions.jsonl")
    assert again["pdms"] == pytest.approx(table["rft"]["pdms"], abs=1e-3)
    res = runner.invoke(app, ["eval", "navsim", "--scenes", str(scenes_dir / "scenes.jsonl"),
                              "--planner", "teleport_dir"])
    assert res.exit_code == 2 and "teleport_dir" in res.output
    res = runner.invoke(app, ["eval", "navsim", "--scenes", str(scenes_dir / "scenes.jsonl"),
                              "--planner", str(rft), "--advice", "advisor", "--split", "test"])
    assert res.exit_code == 2 and "advisor" in res.output
    test = _scenes(scenes_dir, "test")
    advice, _ = load_advice("expert", test)
    a = plan_scenes(rft, test, advice, seed=0)
    b = plan_scenes(rft / "model", test, advice, seed=0)
    assert a.shape == (len(test), 8, 3) and np.array_equal(a, b)  # a run folder or its model/ folder
    m = score_planner(test, a, advice)["metrics"]
    assert set(m) >= {"nc", "dac", "ttc", "ep", "c", "pdms", "collision_rate", "alignment"} and 0 <= m["pdms"] <= 1
    expert = score_planner(test, np.stack([s.expert_array for s in test]), advice)["metrics"]
    assert expert["pdms"] == pytest.approx(table["expert"]["pdms"]) and expert["alignment"] == 1.0
    reference = score_planner(test, np.stack([s.reference_array for s in test]), advice)["metrics"]
    assert reference["pdms"] == pytest.approx(1.0) and reference["collision_rate"] == 0.0


def test_cli_config_errors_exit_2(tmp_path):
    res = CliRunner().invoke(app, ["diffusion", "rft", "--config", "configs/advice/tiny_drft.yaml", "train.grup_size=4"])
    assert res.exit_code == 2 and "unknown key 'train.grup_size' (did you mean 'train.group_size'?)" in res.output
    res = CliRunner().invoke(app, ["diffusion", "rft", "--config", "configs/advice/tiny_drft.yaml", "sampler.eta=0"])
    assert res.exit_code == 2 and "sampler.eta must be > 0" in res.output
    res = CliRunner().invoke(app, ["diffusion", "pretrain", "--config", "configs/advice/tiny_dpretrain.yaml",
                                   f"data.scenes={tmp_path}", f"output_dir={tmp_path / 'run'}"])
    assert res.exit_code == 2 and "scenes file not found" in res.output


def test_dwa_recipes_make_the_last_step_a_policy_step_and_pdms_recipes_do_not(tmp_path):
    """The measured sampler choice, one per recipe: every DwA-reward GRPO recipe (configs and the
    demo / reproduce arms) samples its last denoising step; the PDMS recipes keep it deterministic.
    Every recipe of more than one reward term normalises each term within its group."""
    from pathlib import Path

    from laviplan.pipeline import planner
    from laviplan.train.diffusion_config import DiffusionRFTConfig

    recipes = sorted(Path("configs/advice").glob("*_drft.yaml"))
    assert len(recipes) >= 10
    for path in recipes:
        cfg = load_config(DiffusionRFTConfig, path)
        assert cfg.sampler.stochastic_last_step is ("pdms" not in path.name), path
        terms = sum(w > 0 for w in (cfg.reward.align, cfg.reward.safe, cfg.reward.smooth, cfg.reward.pdms))
        assert terms == 1 or cfg.train.advantages == "per_component", path  # each term normalised in its group
    from laviplan.pipeline.stage_config import PlannerStage, read_stage

    stage = read_stage(PlannerStage, "planner", {"pretrain": {"train.steps": 10}, "arms": {"train.steps": 4}})
    _, arms = planner._configs(tmp_path, tmp_path / "scenes.jsonl", 0, stage)
    assert arms["rft"].sampler.stochastic_last_step and not arms["rft_pdms"].sampler.stochastic_last_step
    assert arms["rft"].train.advantages == "per_component"
    assert DiffusionRFTConfig.model_validate({"data": {"scenes": "x"}, "init_from": "x"}).sampler.stochastic_last_step


def test_demo_planner_stage_and_honest_reuse(tmp_path, capsys):
    from laviplan.demo import run_stage

    summary: dict = {}
    out = run_stage("planner", tmp_path, 0, summary)
    from test_scenes import assert_cached_scenes_unchanged

    assert_cached_scenes_unchanged()  # pretraining, three arms and the evaluations shared one parse
    joint = summary["joint"]
    assert set(joint) == {"none", "expert"}  # no advisor of this scene set: its row is left out, not faked
    for advice in joint:
        assert set(joint[advice]) == {"reference", "reference_same_steps", "rft", "rft_pdms"}
        for cell in joint[advice].values():
            assert set(cell) == {"nc", "dac", "ttc", "ep", "c", "pdms", "collision_rate", "alignment"}
    assert joint["none"]["rft"]["alignment"] is None and joint["expert"]["rft"]["alignment"] is not None
    # The expert row is the log, a human-like driver: below the reference's 1 (the filter's), well
    # above the baselines that ignore the scene.
    assert 0.7 < out["baselines"]["expert"]["pdms"] <= 1.0
    assert (tmp_path / "planner_report.md").is_file() and (tmp_path / "planner" / "test_scenes.png").is_file()
    # the equal-budget control moved away from the reference, by BC alone
    from laviplan.models.diffusion import DiffusionPlanner

    a = DiffusionPlanner.from_pretrained(tmp_path / "planner" / "pretrain" / "model").state_dict()
    b = DiffusionPlanner.from_pretrained(tmp_path / "planner" / "reference_same_steps" / "model").state_dict()
    assert any(not torch.equal(a[k], b[k]) for k in a)
    capsys.readouterr()
    # a re-run with the same seed, sizes and code reuses, and says so; another seed recomputes
    run_stage("planner", tmp_path, 0, {})
    said = capsys.readouterr().out
    assert "reusing diffusion rft" in said and "reusing the synth-bev scenes" in said
    run_stage("planner", tmp_path, 1, {})
    said = capsys.readouterr().out
    assert "reusing" not in said
