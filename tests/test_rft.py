"""laviplan rft on a tiny SFT checkpoint: signal, KL, frozen reference, resume, LoRA, user rewards."""

import json
import sys
from pathlib import Path

import pytest
import yaml

pytest.importorskip("trl")

from laviplan.config import ConfigError, load_config  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from prior_defaults import RFT as PRIOR_RFT  # noqa: E402
from prior_defaults import SFT as PRIOR_SFT  # noqa: E402
from prior_defaults import merged  # noqa: E402

SHORT = ["data.prompt.num_points=4", "data.prompt.instruction=Plan {num_points} points."]


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One torch thread: on a shared 2-core machine, oversubscribed OpenMP threads are ~10x slower."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def sft_model(tmp_path_factory):
    """A tiny model after a short SFT on 4-point answers: formatted often, not always."""
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm
    from laviplan.train.sft import run_sft
    from laviplan.train.sft_config import SFTRunConfig

    tmp = tmp_path_factory.mktemp("rft_sft")
    # HF's small init: after this 60-step SFT the samples of a group still differ (reward std > 0),
    # which the signal tests need; the larger default init makes them nearly deterministic.
    build_tiny_vlm(TinyVLMConfig(hidden_size=64, num_layers=2, intermediate_size=128, initializer_range=0.02),
                   tmp / "tiny")
    cfg = load_config(SFTRunConfig, None, [
        *PRIOR_SFT, f"model.name_or_path={tmp / 'tiny'}", "data.builder=rft_helpers:rows", f"data.annotations={tmp / 'images'}",
        "data.max_samples=8", *SHORT, "train.per_device_batch_size=8", "train.lr=3e-3",
        "train.lr_scheduler=constant", "train.max_steps=60", "train.save_steps=1000", "train.logging_steps=10",
        "train.progress_bar=false", "lora.enabled=false", f"output_dir={tmp / 'sft'}",
    ])
    return run_sft(cfg) / "final"


def rft_cfg(model, tmp_path, *overrides):
    from laviplan.train.rft_config import RFTConfig

    base = [
        *PRIOR_RFT, f"model.name_or_path={model}", "data.builder=rft_helpers:rows", f"data.annotations={tmp_path / 'images'}",
        # the SFT fixture trained on these same 8 rows: allowed here, refused by default (see below)
        "data.split=all", "data.max_samples=8", "data.allow_overlap=true", *SHORT,
        "rewards=[{name: format, params: {num_points: 4}}, {name: planning}]",
        "monitor.well_formed={name: format, params: {num_points: 4}}",
        "train.per_device_batch_size=8", "train.lr=1e-4", "train.max_steps=4", "train.logging_steps=1",
        "train.save_steps=2", "train.progress_bar=false", "grpo.num_generations=4",
        "grpo.max_completion_length=64", "grpo.temperature=1.0", "grpo.repetition_penalty=1.0",
        "grpo.beta=0.04",
        f"output_dir={tmp_path / 'run'}",
    ]
    return load_config(RFTConfig, None, base + list(overrides))


def _weights(folder):
    from safetensors.torch import load_file

    return load_file(str(Path(folder) / "model.safetensors"))


def _train_logs(run_dir):
    rows = [json.loads(x) for x in (Path(run_dir) / "metrics.jsonl").read_text().splitlines()]
    return [r for r in rows if "train/loss" in r]


@pytest.fixture(scope="module")
def rft_run(sft_model, tmp_path_factory):
    from laviplan.train.rft import run_rft

    tmp = tmp_path_factory.mktemp("rft_run")
    return run_rft(rft_cfg(sft_model, tmp))


def test_rft_has_signal_and_logs_everything(rft_run, sft_model):
    logs = _train_logs(rft_run["run_dir"])
    assert [r["step"] for r in logs] == [1, 2, 3, 4]
    # rewards vary within groups, so the advantages and the gradient are not all zero
    assert max(r["train/reward_group_std"] for r in logs) > 0
    # ... and so not every group is without spread (the share the monitor counts for every option alike)
    assert min(r["train/reward_zero_spread_groups"] for r in logs if "train/reward_zero_spread_groups" in r) < 1
    assert max(abs(r["train/loss"]) for r in logs) > 0 and max(r["train/grad_norm"] for r in logs) > 0
    for r in logs:
        for key in ("rewards/format_reward/mean", "rewards/planning_reward/mean", "kl", "completions/mean_length",
                    "completions/well_formed", "time/generation", "time/reward", "time/optimisation"):
            assert f"train/{key}" in r, key
        assert 0.0 <= r["train/completions/well_formed"] <= 1.0
        parts = r["train/time/generation"] + r["train/time/reward"] + r["train/time/optimisation"]
        assert parts == pytest.approx(r["train/time/step"], rel=1e-3, abs=1e-3)
        assert r["train/time/generation"] > 0
    # the first step's reward check, in metrics.jsonl
    assert logs[0]["train/reward_check/planning_reward/none_share"] == 0.0
    assert "train/reward_check/format_reward/nonfinite_share" in logs[0]
    assert not any("reward_check" in k for r in logs[1:] for k in r)
    # policy == reference at step 1, so KL is exactly 0; after updates it is >= 0 and moves
    assert logs[0]["train/kl"] == 0.0
    assert all(r["train/kl"] >= 0 for r in logs) and max(r["train/kl"] for r in logs[1:]) > 0
    before, after = _weights(sft_model), _weights(rft_run["final"])
    assert any(not (before[k] == after[k]).all() for k in before if k in after)
    assert (rft_run["final"] / "README.md").is_file() and (rft_run["run_dir"] / "config.yaml").is_file()
    # data.allow_overlap=true ran, and says how many prompts the SFT model had trained on
    assert rft_run["metrics"]["data/prompt_overlap_with_init"] == 8
    record = json.loads((rft_run["final"] / "train_ids.json").read_text())
    sft_record = json.loads((sft_model / "train_ids.json").read_text())
    assert record["ids"] == sft_record["ids"] == [f"s{i}" for i in range(8)]
    assert record["stage"] == "rft" and record["init"]["sha256"] == sft_record["sha256"]


def test_prompts_the_sft_model_trained_on_are_refused(sft_model, tmp_path, monkeypatch):
    """Exit 2 / ConfigError naming the count, before a run dir exists or a model loads."""
    from typer.testing import CliRunner

    from laviplan.cli import app
    from laviplan.train import rft as rft_module

    monkeypatch.setattr("laviplan.models.vlm.load_vlm", lambda *a, **k: pytest.fail("a model was loaded"))
    with pytest.raises(ConfigError, match=r"data: 8 of the 8 prompt rows are rows the model .* trained on"):
        rft_module.run_rft(rft_cfg(sft_model, tmp_path, "data.allow_overlap=false"))
    with pytest.raises(ConfigError, match=r"data: 3 of the 3 prompt rows .*set data.allow_overlap=true"):
        rft_module.run_rft(rft_cfg(sft_model, tmp_path, "data.allow_overlap=false", "data.max_samples=3"))
    assert not (tmp_path / "run").exists()
    config = tmp_path / "rft.yaml"
    config.write_text("rewards: [{name: format, params: {num_points: 4}}]\n")
    args = [*(o for o in PRIOR_RFT if not o.startswith("rewards=")), f"model.name_or_path={sft_model}",
            "data.builder=rft_helpers:rows",
            f"data.annotations={tmp_path / 'images'}", "data.max_samples=8", *SHORT, f"output_dir={tmp_path / 'run'}"]
    res = CliRunner().invoke(app, ["rft", "--config", str(config), *args])
    assert res.exit_code == 2 and "8 of the 8 prompt rows" in res.output, res.output


def test_reference_is_the_frozen_sft_model(rft_run, sft_model):
    from laviplan.models.vlm import load_vlm

    trainer = rft_run["trainer"]
    assert trainer.ref_model is not None and trainer.ref_model is not trainer.model
    sft = load_vlm(str(sft_model), dtype="float32").state_dict()
    ref = trainer.ref_model.state_dict()
    assert set(ref) == set(sft) and all((ref[k] == sft[k]).all() for k in sft)
    optimised = {id(p) for group in trainer.optimizer.param_groups for p in group["params"]}
    assert optimised and not optimised & {id(p) for p in trainer.ref_model.parameters()}
    policy = trainer.model.state_dict()
    assert any(not (policy[k] == sft[k]).all() for k in sft)


def test_resume_equals_straight_run(rft_run, sft_model, tmp_path):
    from laviplan.train.rft import run_rft

    first = run_rft(rft_cfg(sft_model, tmp_path, "train.max_steps=2"))
    assert (first["run_dir"] / "checkpoint-2").is_dir()
    resumed = run_rft(rft_cfg(sft_model, tmp_path, "train.max_steps=4", "resume=true"))
    assert resumed["trainer"].state.global_step == 4
    steps = [r["step"] for r in _train_logs(resumed["run_dir"])]
    assert steps == [1, 2, 3, 4]
    straight, again = _weights(rft_run["final"]), _weights(resumed["final"])
    for k in straight:
        assert (straight[k] - again[k]).abs().max() < 1e-5, k


def test_lora_on_top_and_custom_reward_gets_columns(sft_model, tmp_path, monkeypatch, caplog):
    from laviplan.train.rft import run_rft

    record = tmp_path / "record.jsonl"
    monkeypatch.setenv("LAVIPLAN_TEST_RECORD", str(record))
    res = run_rft(rft_cfg(
        sft_model, tmp_path, "train.max_steps=1", "lora.enabled=true", "lora.r=4", "lora.alpha=8",
        "rewards=[{name: format, params: {num_points: 4}}, {name: rft_helpers.recording_reward, weight: 0.5},"
        " {name: rft_helpers.misspelt_column_reward, weight: 0.1}]",
    ))
    # the loud first step: the misconfigured reward is named, with the column it lacks
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING" and "misspelt_column_reward" in r.getMessage()]
    assert warned and "None for every row" in warned[0], warned
    assert "'trajectories'" in warned[0] and "did you mean 'trajectory'" in warned[0]
    calls = [json.loads(x) for x in record.read_text().splitlines()]
    assert calls and calls[0]["n"] == 8
    for column in ("trajectory", "width", "height", "id", "images", "prompts", "completion_ids", "trainer_state"):
        assert column in calls[0]["keys"], column
    assert calls[0]["id"].startswith("s") and calls[0]["width"] == 160 and len(calls[0]["trajectory"]) == 4
    trainer = res["trainer"]
    assert trainer.ref_model is None  # LoRA: the reference is the SFT model with the adapter disabled
    assert (res["final"] / "adapter_config.json").is_file()
    logs = _train_logs(res["run_dir"])
    assert logs[0]["train/kl"] == 0.0 and "train/rewards/recording_reward/mean" in logs[0]
    assert logs[0]["train/reward_check/misspelt_column_reward/none_share"] == 1.0
    assert logs[0]["train/reward_check/recording_reward/none_share"] == 0.0


def test_config_errors_before_any_model_loads(sft_model, tmp_path, monkeypatch):
    from laviplan.train import rft as rft_module

    def boom(*a, **k):
        raise AssertionError("a model was loaded")

    monkeypatch.setattr("laviplan.models.vlm.load_vlm", boom)
    with pytest.raises(ConfigError, match="grpo.num_generations"):
        rft_cfg(sft_model, tmp_path, "train.per_device_batch_size=6")
    with pytest.raises(ConfigError, match=r"rewards\[1\].name: unknown reward 'planing'"):
        rft_module.run_rft(rft_cfg(sft_model, tmp_path, "rewards=[{name: format}, {name: planing}]"))
    with pytest.raises(ConfigError, match="does not exist"):
        rft_module.run_rft(rft_cfg(tmp_path / "nope", tmp_path))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="no checkpoint"):
        rft_module.run_rft(rft_cfg(sft_model, tmp_path, "resume=true", f"output_dir={tmp_path / 'empty'}"))
    with pytest.raises(ConfigError, match="unknown key 'grpo.betta'"):
        rft_cfg(sft_model, tmp_path, "grpo.betta=0.1")
    with pytest.raises(ConfigError, match=r"rewards\[0\] \(format\): dataset column 'num_points' has the name of the reward's parameter 'num_points'"):
        rft_module.run_rft(rft_cfg(sft_model, tmp_path, "data.builder=rft_helpers:rows_with_num_points"))
    # 8 rows, but 4 steps per generation x 8 completions / 4 per prompt = 8 prompts: fits; 2 rows do not
    with pytest.raises(ConfigError, match=r"data: 2 prompt rows, but one generation batch takes 8 distinct prompts"):
        rft_module.run_rft(rft_cfg(sft_model, tmp_path, "data.max_samples=2", "grpo.steps_per_generation=4"))


def test_special_token_tags_are_refused(sft_model):
    from laviplan.models.vlm import load_processor
    from laviplan.train.rft import check_tags_survive_decoding

    processor = load_processor(str(sft_model))
    check_tags_survive_decoding(processor, ["<think>", "</answer>"])
    with pytest.raises(ConfigError, match="<\\|im_end\\|>"):
        check_tags_survive_decoding(processor, ["<|im_end|>"])


def test_cli_rft_config_error_exit_2(tmp_path):
    from typer.testing import CliRunner

    from laviplan.cli import app

    cfg = tmp_path / "x_rft.yaml"
    cfg.write_text(yaml.safe_dump(merged(PRIOR_RFT, {"model": {"name_or_path": "nowhere"}, "data": {"annotations": "a.json"},
                                                     "grpo": {"group": 3}})))
    res = CliRunner().invoke(app, ["rft", "--config", str(cfg)])
    assert res.exit_code == 2 and "grpo.group" in res.output


def test_shipped_rft_ratio_recipes():
    from laviplan.train.rft_config import RFTConfig

    root = Path(__file__).resolve().parents[1] / "configs" / "laviplan"
    for name, ratio in (("10_0", (10, 0)), ("6_4", (6, 4)), ("0_10", (0, 10))):
        path = root / f"tiny_rft_ratio_{name}.yaml"
        cfg = load_config(RFTConfig, path)
        assert tuple(cfg.data.rft_easy_hard) == ratio and cfg.data.split == "rft"
    paper = load_config(RFTConfig, root / "qwen2vl_2b_rft.yaml")
    assert paper.grpo.beta > 0 and paper.grpo.loss_type == "grpo"
    assert (paper.grpo.temperature, paper.grpo.top_p, paper.grpo.repetition_penalty) == (1.2, 0.95, 1.2)
    assert paper.grpo.max_completion_length == 1024


@pytest.mark.slow
def test_demo_stage_writes_the_table(tmp_path):
    """The LaViPlan demo stage at a toy size: summary keys, table, PNGs (numbers not asserted)."""
    from laviplan.pipeline import laviplan as stage
    from laviplan.pipeline.stage_config import LaViPlanStage, read_stage

    cfg = read_stage(LaViPlanStage, "laviplan", {"stage": {"scenes": 60, "eval_samples": 8}, "sft": {"train.epochs": 1},
                                                 "rft": {"train.max_steps": 2, "grpo.max_completion_length": 48}})
    res = stage.run(cfg, tmp_path, 0)
    for name in ("sft", "sft_same_samples", "rft"):
        for sub in ("easy", "hard"):
            assert set(res[name][sub]) >= {"ade_pct", "fde_pct", "parse_rate"}
    assert res["rft_diagnostics"]["steps"] == 2
    # common ground: one set of scenes for every row, and the same steps / samples for both arms
    assert res["common_ground"]["n"] == 8 and all(res[n]["all"]["n"] == res["common_ground"]["n_common"] for n in
                                                  ("sft", "sft_same_samples", "rft"))
    assert res["arms"]["equal"] and res["arms"]["rft"]["steps"] == res["arms"]["sft_same_samples"]["steps"] == 2
    assert (tmp_path / "laviplan_reward_curves.png").is_file() and list(tmp_path.glob("laviplan_overlays_rft_*.png"))
    assert "| SFT + RFT" in (tmp_path / "laviplan" / "table.md").read_text()


def test_an_sft_adapter_is_merged_into_the_policy_init(sft_model, tmp_path):
    import torch

    from laviplan.models.vlm import load_vlm
    from laviplan.train.rft import prepare_policy
    from laviplan.train.sft import run_sft
    from laviplan.train.sft_config import SFTRunConfig

    adapter = run_sft(load_config(SFTRunConfig, None, [
        *PRIOR_SFT, f"model.name_or_path={sft_model}", "data.builder=rft_helpers:rows", f"data.annotations={tmp_path / 'images'}",
        "data.max_samples=8", *SHORT, "train.per_device_batch_size=8", "train.lr=1e-2", "train.max_steps=2",
        "train.save_steps=1000", "train.progress_bar=false", "lora.enabled=true", "lora.r=4",
        f"output_dir={tmp_path / 'sft_lora'}",
    ])) / "final"
    assert (adapter / "adapter_config.json").is_file() and not (adapter / "config.json").is_file()
    cfg = rft_cfg(adapter, tmp_path)
    path = prepare_policy(cfg, tmp_path / "run")
    assert path == str(tmp_path / "run" / "policy_init") and prepare_policy(cfg, tmp_path / "run") == path
    # the records travel with the merged weights: an rft from policy_init is checked the same way
    from laviplan.train.provenance import read_train_ids

    assert read_train_ids(path) == read_train_ids(adapter) and read_train_ids(path)["n"] == 8
    assert (Path(path) / "laviplan_data.json").is_file()
    merged, with_adapter = load_vlm(path, dtype="float32"), load_vlm(str(adapter), dtype="float32")
    ids = torch.tensor([[5, 17, 42, 9]])
    with torch.no_grad():
        assert torch.allclose(merged(input_ids=ids).logits, with_adapter(input_ids=ids).logits, atol=1e-4)
        assert not torch.allclose(merged(input_ids=ids).logits, load_vlm(str(sft_model))(input_ids=ids).logits)


def test_the_rft_diagnostics_split_the_reward_readings_not_the_step_rows(tmp_path):
    """trl logs the reward once per generation batch: with a reading on steps 1, 5, 9, 13 of 16
    (0.2, 0.4, 0.6, 0.8), the halves are (0.2 + 0.4) / 2 = 0.3 and (0.6 + 0.8) / 2 = 0.7; the step
    rows (16) would have put every reading in the first half."""
    from laviplan.pipeline.laviplan import _diagnostics

    rows = []
    for step in range(1, 17):
        r = {"step": step, "train/loss": 0.1}
        if step % 4 == 1:
            r.update({"train/reward": 0.2 * (step // 4 + 1), "train/completions/well_formed": 1.0})
        rows.append(r)
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    d = _diagnostics(tmp_path)
    assert d["steps"] == 16
    assert (d["reward_first_half"], d["reward_second_half"]) == (pytest.approx(0.3), pytest.approx(0.7))
    assert (d["well_formed_first_half"], d["well_formed_second_half"]) == (1.0, 1.0)
