"""laviplan reproduce: the paired bootstrap, the gate, the claims report, the config and one job."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from laviplan.config import ConfigError, load_config
from laviplan.eval.image_use import summarise_gap
from laviplan.metrics.bootstrap import paired_bootstrap
from laviplan.reproduce.config import ReproduceConfig
from laviplan.reproduce.gate import class_stats, gate_verdict
from laviplan.reproduce.report import build_claims, draw_system, format_markdown

# --------------------------------------------------------------------------- paired bootstrap


def test_bootstrap_hand_computed_means_and_holds():
    # seed 0: diffs -1, -1 (a = 3, 4; b = 2, 3); seed 1: diffs -2, 0, -1 (a = 5, 5, 5; b = 3, 5, 4)
    c = paired_bootstrap({0: ([3, 4], [2, 3]), 1: ([5, 5, 5], [3, 5, 4])}, better="lower", n_boot=2000)
    assert c["n"] == 5
    assert c["a"] == pytest.approx((3 + 4 + 5 + 5 + 5) / 5)
    assert c["b"] == pytest.approx((2 + 3 + 3 + 5 + 4) / 5)
    assert c["diff"] == pytest.approx(-1.0)
    lo, hi = c["ci95"]
    # every resample of seed 0 sums to -2; seed 1's sum lies in [-6, 0]: pooled mean in [-8/5, -2/5]
    assert -1.6 <= lo <= -1.0 <= hi <= -0.4
    assert c["holds"] is True and c["per_seed"]["1"]["diff"] == pytest.approx(-1.0)
    # the same numbers with "higher is better" do not hold
    assert paired_bootstrap({0: ([3, 4], [2, 3])}, better="higher", n_boot=200)["holds"] is False


def test_bootstrap_interval_straddling_zero_does_not_hold():
    rng = np.random.default_rng(0)
    a = rng.normal(size=200)
    b = a + rng.normal(scale=1.0, size=200) * 0  # identical arms
    b[::2] += 0.5
    b[1::2] -= 0.5  # mean difference exactly 0, spread both sides
    c = paired_bootstrap({0: (a, b)}, better="lower", n_boot=2000)
    assert c["diff"] == pytest.approx(0.0, abs=1e-12)
    assert c["ci95"][0] < 0 < c["ci95"][1] and c["holds"] is False


def test_bootstrap_rejects_bad_input_and_empty():
    with pytest.raises(ValueError, match="seed 3"):
        paired_bootstrap({3: ([1.0, 2.0], [1.0])}, better="lower")
    with pytest.raises(ValueError, match="non-finite"):
        paired_bootstrap({0: ([1.0, float("nan")], [1.0, 2.0])}, better="lower")
    with pytest.raises(ValueError, match="better"):
        paired_bootstrap({0: ([1.0], [1.0])}, better="smaller")
    empty = paired_bootstrap({0: ([], [])}, better="higher")
    assert empty["n"] == 0 and empty["diff"] is None and empty["holds"] is False


def test_summarise_gap_hand_computed():
    g = summarise_gap([1.0, 1.0, 1.0, 1.0], [1.5, 1.5, 1.5, 1.5], n_boot=100)
    assert g["gap"] == 0.5 and g["gap_ci95"] == [0.5, 0.5] and g["clearly_above_zero"]
    g = summarise_gap([1.0, 1.0], [1.2, 0.8], n_boot=500)
    assert g["gap"] == pytest.approx(0.0) and not g["clearly_above_zero"]


# --------------------------------------------------------------------------- the gate


def test_class_stats_and_gate_hand_computed():
    truth = ["keep"] * 6 + ["left"] * 3 + ["right"] * 1  # 10 scenes; 'right' has exactly 10 % support
    always_keep = ["keep"] * 10
    c = class_stats(always_keep, truth, support=0.05)
    assert c["n_classes"] == 3 and c["n_distinct"] == 1 and c["accuracy"] == 0.6 and c["majority_share"] == 0.6
    seeing = {"gap": 0.3, "gap_ci95": [0.2, 0.4], "clearly_above_zero": True}
    v = gate_verdict(seeing, c)
    assert not v["passed"] and len(v["failed"]) == 2  # too few classes, accuracy not above the majority
    good = class_stats(["keep"] * 6 + ["left"] * 2 + ["right"] * 2, truth, support=0.05)
    assert good["accuracy"] == 0.9 and gate_verdict(seeing, good)["passed"]
    blind = {"gap": 0.001, "gap_ci95": [-0.01, 0.012], "clearly_above_zero": False}
    v = gate_verdict(blind, good)
    assert not v["passed"] and "not clearly above 0" in v["failed"][0]
    # support threshold: with 20 % required, 'right' (10 %) is not a class
    assert class_stats(always_keep, truth, support=0.2)["n_classes"] == 2


# --------------------------------------------------------------------------- claims


def _lav(seed_rows, passed=True):
    gate = {"passed": passed, "failed": [] if passed else ["blind"],
            "image_use": {"gap": 0.1, "gap_ci95": [0.05, 0.15]},
            "classes": {"n_distinct": 3, "n_classes": 3, "accuracy": 0.7, "majority_share": 0.5}}
    return {"scenes": seed_rows, "gate": gate}


def _rows(values, subset="easy"):
    return [{"id": f"s{i}", "subset": subset, "ade_pct": v, "fde_pct": None if v is None else 2 * v}
            for i, v in enumerate(values)]


def test_claims_pair_only_common_ground_and_respect_the_gate():
    same = _rows([4.0, 4.0, None, 6.0]) + [{"id": "h0", "subset": "hard", "ade_pct": 9.0, "fde_pct": 18.0}]
    rft = _rows([3.0, None, 1.0, 5.0]) + [{"id": "h0", "subset": "hard", "ade_pct": 8.0, "fde_pct": 16.0}]
    seed0 = _lav({"sft": same, "sft_same_samples": same, "rft": rft})
    seed1 = _lav({"sft": same, "sft_same_samples": same, "rft": _rows([10.0, 10.0, 10.0, 10.0])}, passed=False)
    claims = build_claims({"laviplan": {0: seed0, 1: seed1}}, n_boot=200)
    easy = claims["laviplan.ade_easy"]
    # seed 0, easy, both parsed: s0 (4 -> 3) and s3 (6 -> 5); seed 1 failed its gate
    assert easy["n"] == 2 and easy["a"] == 5.0 and easy["b"] == 4.0 and easy["diff"] == -1.0
    assert easy["seeds"] == [0] and easy["gate_failed_seeds"] == [1] and easy["holds"]
    every = easy["all_seeds"]  # seed 1 adds s0, s1, s3 (4 -> 10, 4 -> 10, 6 -> 10)
    assert every["n"] == 5 and every["diff"] == pytest.approx((-1 - 1 + 6 + 6 + 4) / 5) and not every["holds"]
    assert claims["laviplan.fde_hard"]["diff"] == -2.0 and claims["laviplan.fde_hard"]["n"] == 1
    assert "advisor.bar_vs_sip" not in claims  # no advisor results: no advisor claim


def test_report_markdown_and_png(tmp_path):
    match = lambda xs: [{"id": f"t{i}", "match": float(x)} for i, x in enumerate(xs)]  # noqa: E731
    gate = {"passed": True, "failed": [], "image_use": {"gap": 0.2, "gap_ci95": [0.1, 0.3]},
            "classes": {"n_distinct": 4, "n_classes": 4, "accuracy": 0.6, "majority_share": 0.3}}
    adv = {s: {"scenes": {"sip": match([0, 0, 1, 0]), "dag_regex": match([0, 1, 1, 0]), "dag_bar": match([1, 1, 1, 0])},
               "gate": gate} for s in (0, 1)}
    claims = build_claims({"advisor": adv}, n_boot=500)
    assert claims["advisor.bar_vs_sip"]["diff"] == 0.5 and claims["advisor.bar_vs_sip"]["n"] == 8
    from laviplan.reproduce.report import build_context

    context = build_context({"advisor": adv}, n_boot=500)
    assert context["advisor.regex_vs_sip"]["diff"] == 0.25 and context["advisor.regex_vs_sip"]["n"] == 8
    diag = {"dag": {"dag_bar": {"reward_group_std_mean": 0.4, "frac_reward_zero_std_mean": 0.1, "kl_mean": 0.05}},
            "distinct_answers": {"sip": 4, "dag_regex": 3, "dag_bar": 2},
            "sip_sampling": {"greedy_accuracy": 0.25, "pass_at_g": 0.75, "greedy_wrong_but_sampled_right": 0.5}}
    report = {"seeds": [0, 1], "n_boot": 500, "claims": claims, "context": context,
              "gate": {"advisor": {"0": gate, "1": gate}}, "diagnostics": {"advisor": {"0": diag}}}
    text = format_markdown(report)
    assert "| Advisor: DAG-BAR vs SIP, all-match | higher | 25.0 | 75.0 | 50.0 |" in text
    assert "| Advisor: DAG-regex vs SIP, all-match | higher | 25.0 | 50.0 | 25.0 |" in text
    assert "| 0 | 0.400 / - | 0.100 / - | 0.0500 / - | 4 / 3 / 2 | 0.250 / 0.750 | 0.500 |" in text
    assert "| advisor | 1 | 0.2000 | [0.1000, 0.3000] | - |" in text
    assert "Advisor baseline with the image" not in text
    report["baselines"] = {"advisor.text_only_lookup": {"all_match": 0.4, "n": 300, "keys": 20, "majority_share": 0.25},
                           "advisor.image_probe": {"all_match": 0.78}, "advisor.image_probe_shuffled_images": {"all_match": 0.41}}
    text = format_markdown(report)
    assert "scores 40.0% all-match on the 300 test scenes (20 keys; majority class 25.0%)" in text
    assert "scores 78.0% all-match on the test scenes; with the images shuffled within each split 41.0%" in text
    png = draw_system(report, "advisor", tmp_path / "advisor.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert draw_system(report, "planner", tmp_path / "planner.png") is None


# --------------------------------------------------------------------------- config and CLI


def test_config_errors_name_the_key(tmp_path):
    bad = tmp_path / "r.yaml"
    bad.write_text("seeds: [0, 1]\nlaviplan: {test_scene: 300}\n")
    with pytest.raises(ConfigError, match="laviplan.test_scene"):
        load_config(ReproduceConfig, bad)
    with pytest.raises(ConfigError, match="advisor"):
        load_config(ReproduceConfig, None, ["systems=[planner]"])
    with pytest.raises(ConfigError, match="distinct"):
        load_config(ReproduceConfig, None, ["seeds=[1,1]"])
    shipped = load_config(ReproduceConfig, Path(__file__).resolve().parents[1] / "configs" / "reproduce.yaml")
    assert shipped.seeds == [0, 1, 2] and shipped.laviplan.test_scenes >= 300 and shipped.bev_scenes // 10 >= 300
    assert shipped == ReproduceConfig()  # the defaults are the shipped protocol


def test_cli_bad_seeds_and_empty_report_exit_2(tmp_path):
    from laviplan.cli import app

    res = CliRunner().invoke(app, ["reproduce", "--seeds", "0,x", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "--seeds" in res.output
    res = CliRunner().invoke(app, ["reproduce", "--report-only", "--out", str(tmp_path / "none")])
    assert res.exit_code == 2 and "no job result" in res.output


# --------------------------------------------------------------------------- one real job


QUICK = [
    "systems=[laviplan]", "seeds=[0]", "jobs=1", "n_boot=200",
    "laviplan.scenes=60", "laviplan.test_scenes=12", "laviplan.sample_prompts=0",
    "laviplan.setup={sft_epochs: 1, rft_steps: 2, num_generations: 2, max_completion_length: 48}",
    "gate.probe_rows=10", "gate.roll=3",
]


def test_reproduce_laviplan_job_end_to_end_and_resume(tmp_path):
    """One LaViPlan seed at seconds-size: the job trains, scores every test scene per arm, measures
    the gate, and a second call reuses the stamped result instead of training again."""
    from laviplan.reproduce.runner import run_reproduce

    cfg = load_config(ReproduceConfig, None, QUICK)
    report = run_reproduce(cfg, tmp_path)
    result = json.loads((tmp_path / "laviplan" / "seed0" / "result.json").read_text())
    assert set(result["scenes"]) == {"sft", "sft_same_samples", "rft"}
    assert all(len(rows) == 12 for rows in result["scenes"].values())
    assert result["arms"]["equal"] and result["diagnostics"]["steps"] == 2
    g = result["gate"]["image_use"]
    assert g["n"] == 10 and np.isfinite(g["nll_true"]) and np.isfinite(g["nll_shuffled"])
    assert set(report["claims"]) == {"laviplan.ade_easy", "laviplan.ade_hard", "laviplan.fde_easy", "laviplan.fde_hard"}
    saved = json.loads((tmp_path / "reproduce.json").read_text())
    assert saved["claims"].keys() == report["claims"].keys() and saved["test_scenes"]["laviplan"]["0"] == 12
    assert (tmp_path / "reproduce.md").is_file() and (tmp_path / "reproduce_laviplan.png").is_file()
    mtime = (tmp_path / "laviplan" / "seed0" / "result.json").stat().st_mtime
    run_reproduce(cfg, tmp_path)
    assert "reusing laviplan seed 0" in (tmp_path / "laviplan" / "seed0.log").read_text()
    assert (tmp_path / "laviplan" / "seed0" / "result.json").stat().st_mtime == mtime
    # a report-only rebuild keeps the claims and the seconds of the run that computed the jobs
    before = json.loads((tmp_path / "reproduce.json").read_text())  # written by the resumed run
    rebuilt = run_reproduce(cfg, tmp_path, report_only=True)
    assert rebuilt["report_only"] and not before["report_only"] and rebuilt["seconds"] == before["seconds"]
    assert rebuilt["claims"]["laviplan.ade_easy"] == saved["claims"]["laviplan.ade_easy"]


@pytest.mark.slow
def test_reproduce_all_systems_two_seeds(tmp_path):
    """Every system, two seeds, seconds-size: every claim is reported, planners wait for advisors."""
    from laviplan.reproduce.runner import run_reproduce

    cfg = load_config(ReproduceConfig, None, [
        "seeds=[0,1]", "jobs=2", "n_boot=200", "bev_scenes=140", "bev_image_size=56",
        "laviplan.scenes=60", "laviplan.test_scenes=12", "laviplan.sample_prompts=2",
        "laviplan.setup={sft_epochs: 1, rft_steps: 2, num_generations: 2, max_completion_length: 48}",
        "advisor.sample_prompts=4", "advisor.setup={sip_epochs: 1, dag_steps: 2, num_generations: 4}",
        "planner.pretrain_steps=20", "planner.rft_steps=3", "gate.probe_rows=10", "gate.roll=3",
    ])
    report = run_reproduce(cfg, tmp_path)
    assert not report["failed"]
    assert set(report["baselines"]) == {"advisor.text_only_lookup", "advisor.image_probe",
                                        "advisor.image_probe_shuffled_images"}
    assert report["baselines"]["advisor.image_probe"]["n"] == 14  # the 14 test scenes of 140
    from laviplan.reproduce.report import CLAIMS

    assert set(report["claims"]) == set(CLAIMS)
    assert set(report["gate"]) == {"laviplan", "advisor"} and set(report["gate"]["advisor"]) == {"0", "1"}
    assert report["claims"]["planner.rft_vs_same_steps"]["n"] == 2 * report["test_scenes"]["planner"]["0"]
    for system in ("laviplan", "advisor", "planner"):
        assert (tmp_path / f"reproduce_{system}.png").is_file()
