"""The stages' settings: shipped recipes + configs/demo/<stage>.yaml overrides (laviplan.pipeline.stage_config)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from laviplan.config import ConfigError
from laviplan.pipeline import stage_config as sc

ROOT = Path(__file__).resolve().parents[1]


def test_overrides_read_back_as_the_same_values():
    # 1e-05 is a string to YAML 1.1 unless written 1.0e-05: the section's values must survive the trip
    section = {"train.lr": 1e-05, "train.epochs": 16, "grpo.beta": 0.04, "model.freeze": ["visual"],
               "sft.lr_multipliers": {}, "data.options.qa_rows": False, "train.lr_scheduler": "constant",
               "data.seed": None, "name": "true"}
    import yaml

    back = {k.partition("=")[0]: yaml.safe_load(k.partition("=")[2]) for k in sc.as_overrides(section)}
    assert back == section and isinstance(back["train.lr"], float)


def test_merge_sections_replaces_keys_whole_section_by_section():
    base = {"stage": {"model": {"a": 1}, "n": 2}, "sft": {"train.lr": 1.0, "train.epochs": 2}, "recipes": {"sft": "x"}}
    over = {"stage": {"model": {"b": 3}}, "sft": {"train.lr": 0.5}, "rft": {"train.max_steps": 4}}
    assert sc.merge_sections(base, over) == {
        "stage": {"model": {"b": 3}, "n": 2},  # a key's value replaced whole, as a command-line override does
        "sft": {"train.lr": 0.5, "train.epochs": 2}, "recipes": {"sft": "x"}, "rft": {"train.max_steps": 4}}


def test_the_demo_values_where_they_differ_from_the_recipes(monkeypatch):
    """The demo's stage files over the shipped tiny recipes: the demo's values where they differ
    (hand-copied from the recipes and configs/demo/), the recipe's elsewhere; quick on top."""
    from laviplan.pipeline.planner import _configs

    monkeypatch.delenv(sc.QUICK_ENV, raising=False)
    cfg = sc.read_stage(sc.PlannerStage, "planner")
    pre, arms = _configs(Path("w"), Path("s.jsonl"), 3, cfg)
    # tiny_dpretrain.yaml: lr 0.001, warmup 50, save_every 250, steps 3000, eval_every 100
    assert (pre.train.lr, pre.train.warmup_steps, pre.train.save_every, pre.train.steps) == (2e-3, 30, 500, 3000)
    assert pre.train.eval_every == 100 and pre.seed == 3 and pre.data.scenes == "s.jsonl"
    # tiny_drft.yaml: eval_scenes 60, steps 100; the arms evaluate at the half and save at the end
    assert arms["rft"].train.eval_scenes == 40 and arms["rft"].train.eval_every == 50 and arms["rft"].train.save_every == 100
    assert arms["rft_pdms"].train.step_discount == 0.6 and not arms["rft_pdms"].sampler.stochastic_last_step
    control = arms["reference_same_steps"]
    assert not control.train.policy_gradient and control.train.lr_replay == str(Path("w") / "rft")
    assert control.reward == arms["rft"].reward and control.train.steps == arms["rft"].train.steps
    monkeypatch.setenv(sc.QUICK_ENV, "1")
    quick = sc.read_stage(sc.PlannerStage, "planner")
    pre, arms = _configs(Path("w"), Path("s.jsonl"), 0, quick)
    assert (pre.train.steps, pre.train.eval_every, pre.train.lr) == (20, 10, 2e-3)  # 20 < 5 x 100: half the run
    assert arms["rft"].train.steps == arms["reference_same_steps"].train.steps == 3 and arms["rft"].train.eval_every == 1


def _configs_copy(tmp_path: Path, monkeypatch) -> Path:
    shutil.copytree(ROOT / "configs", tmp_path / "configs")
    monkeypatch.setattr(sc, "configs_dir", lambda: tmp_path / "configs")
    return tmp_path / "configs" / "demo"


def test_a_typo_names_the_key_and_the_file(tmp_path, monkeypatch):
    demo = _configs_copy(tmp_path, monkeypatch)
    monkeypatch.delenv(sc.QUICK_ENV, raising=False)
    text = (demo / "advisor.yaml").read_text()
    (demo / "advisor.yaml").write_text(text.replace("  train.lr: 3.0e-4", "  train.lrr: 3.0e-4"))
    with pytest.raises(ConfigError, match=r"demo/advisor\.yaml.*dag.*tiny_dag\.yaml.*'dag\.train\.lrr'|"
                                          r"demo/advisor\.yaml.*dag.*unknown key 'train\.lrr'"):
        sc.read_stage(sc.AdvisorStage, "advisor")
    (demo / "advisor.yaml").write_text(text.replace("  eval_split: test", "  eval_splits: test"))
    with pytest.raises(ConfigError, match=r"demo/advisor\.yaml: stage\.eval_splits: unknown key"):
        sc.read_stage(sc.AdvisorStage, "advisor")
    (demo / "advisor.yaml").write_text(text)
    # a typo in the quick file, or in a caller's overrides, names that source instead
    (demo / "quick.yaml").write_text((demo / "quick.yaml").read_text().replace("curriculum_check_every", "check_every"))
    monkeypatch.setenv(sc.QUICK_ENV, "1")
    with pytest.raises(ConfigError, match=r"quick\.yaml \(advisor\): stage\.check_every: unknown key"):
        sc.read_stage(sc.AdvisorStage, "advisor")
    monkeypatch.delenv(sc.QUICK_ENV)
    with pytest.raises(ConfigError, match=r"^mine: laviplan: rft: .*tiny_rft\.yaml: unknown key 'grpo\.betta'"):
        sc.read_stage(sc.LaViPlanStage, "laviplan", {"rft": {"grpo.betta": 0.1}}, "mine")
    with pytest.raises(ConfigError, match=r"recipes must name exactly"):
        sc.read_stage(sc.PlannerStage, "planner", {"recipes": {"dwa": "advice/tiny_drft.yaml"}}, "mine")


def test_the_advisor_control_takes_dags_lr_unless_its_own_is_set(monkeypatch):
    """tiny_dag.yaml trains at lr 3e-4 (the demo keeps it): the control's lr is that unless
    stage.control_lr names its own, and its budget record says both."""
    from laviplan.pipeline import advisor

    monkeypatch.delenv(sc.QUICK_ENV, raising=False)
    cfg = sc.read_stage(sc.AdvisorStage, "advisor")
    dag = advisor._dag_config(cfg, "dag_bar", Path("sip"), Path("s.jsonl"), Path("w") / "dag_bar", 0)
    assert cfg.stage.control_lr is None and advisor._control_lr(cfg, dag) == dag.train.lr == 3e-4
    own = cfg.model_copy(update={"stage": cfg.stage.model_copy(update={"control_lr": 3e-5})})
    assert advisor._control_lr(own, dag) == 3e-5
    with pytest.raises(ValueError, match="control_lr"):
        sc.AdvisorSizes(**{**cfg.stage.model_dump(), "control_lr": 0})
