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
from laviplan.metrics.inference import binomial_lower_bound, holm_adjust
from laviplan.reproduce.config import ReproduceConfig
from laviplan.reproduce.gate import arm_verdict, class_stats, gate_verdict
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
    g = summarise_gap([1.0, 1.0, 1.0, 2.0], [1.5, 1.5, 1.5, 2.6], n_boot=400)
    assert g["gap"] == pytest.approx(0.525) and g["gap_ci95"][0] >= 0.5 and g["clearly_above_zero"]
    g = summarise_gap([1.0, 1.0, 1.0, 1.0], [1.5, 1.5, 1.5, 1.5], n_boot=100)
    assert g["gap_ci95"] == [0.5, 0.5] and not g["clearly_above_zero"]  # zero width: no spread, no evidence
    g = summarise_gap([1.0, 1.0], [1.2, 0.8], n_boot=500)
    assert g["gap"] == pytest.approx(0.0) and not g["clearly_above_zero"]


# --------------------------------------------------------------------------- the gate


def _image(gap: float, lo: float, hi: float) -> dict:
    return {"completion": {"gap": gap, "gap_ci95": [lo, hi]}, "answer": {"gap": gap, "gap_ci95": [lo, hi]}}


def test_class_stats_and_gate_hand_computed():
    truth = ["keep"] * 60 + ["left"] * 30 + ["right"] * 10  # 100 dev scenes; 'right' has 10 % support
    always_keep = ["keep"] * 100
    c = class_stats(always_keep, truth, support=0.05)
    assert c["n_classes"] == 3 and c["recall"] == {"keep": 1.0, "left": 0.0, "right": 0.0}
    assert c["accuracy"] == 0.6 and c["majority_share"] == 0.6
    seeing = _image(0.3, 0.2, 0.4)
    v = gate_verdict(seeing, c, min_gap=0.01)
    assert not v["passed"] and len(v["failed"]) == 2  # left / right never recalled; accuracy = majority
    assert "left (0.000), right (0.000)" in v["failed"][0]
    # 60 + 25 + 1 right of 100: 'right' recalled on 1 of 10 scenes (10 %), accuracy 0.86, lower bound above 0.6
    good = class_stats(["keep"] * 60 + ["left"] * 25 + ["keep"] * 5 + ["right"] + ["keep"] * 9, truth, support=0.05)
    assert good["recall"]["right"] == 0.1 and good["accuracy"] == 0.86
    assert good["accuracy_lower95"] == pytest.approx(binomial_lower_bound(86, 100), abs=1e-4)
    assert gate_verdict(seeing, good, min_gap=0.01)["passed"]
    # the blind model: 298 'keep' of 300 and one left, one right right
    blind_truth = ["keep"] * 147 + ["left"] * 80 + ["right"] * 73
    answers = ["keep"] * 147 + ["left"] + ["keep"] * 79 + ["right"] + ["keep"] * 72
    v = arm_verdict(class_stats(answers, blind_truth, 0.05))
    assert not v["passed"] and len(v["failed"]) == 2
    # criterion 1 needs the lower bound above the minimum effect, not merely above 0
    noise = _image(0.0004, 0.0001, 0.0007)
    v = gate_verdict(noise, good, min_gap=0.01)
    assert not v["passed"] and "minimum effect 0.01" in v["failed"][0]
    assert gate_verdict(_image(0.05, 0.02, 0.08), good, min_gap=0.01)["passed"]
    # 160 of 300 right (0.533) against a majority of 0.49: the one-sided lower bound is 0.484
    lucky = class_stats(["a"] * 147 + ["b"] * 13 + ["a"] * 140, ["a"] * 147 + ["b"] * 80 + ["c"] * 73, 0.05)
    assert (lucky["accuracy"], lucky["majority_share"], lucky["accuracy_lower95"]) == (0.5333, 0.49, 0.4842)
    # support threshold: with 20 % required, 'right' (10 %) is not a class
    assert class_stats(always_keep, truth, support=0.2)["n_classes"] == 2


# --------------------------------------------------------------------------- claims


def _gate(passed=True, arms=None):
    arms = arms or {}
    cls = {"accuracy": 0.7, "accuracy_lower95": 0.62, "majority_share": 0.5, "recall": {"keep": 0.8}, "n_distinct": 3,
           "n": 100}
    return {"passed": passed, "failed": [] if passed else ["blind"], "min_gap": 0.01,
            "image_use": _image(0.1, 0.05, 0.15), "classes": cls,
            "arms": {arm: {"passed": ok, "failed": [] if ok else ["recall below 10% for supported class(es) left (0.000)"],
                           "classes": cls} for arm, ok in arms.items()}}


def _rows(values, subset="easy", shift=0.0):
    """LaViPlan rows: ``None`` = unparsed (the penalised value is then the straight path's 20.0)."""
    return [{"id": f"s{i}", "subset": subset, "parsed": v is not None,
             "ade_pct": None if v is None else v + shift, "fde_pct": None if v is None else 2 * (v + shift),
             "ade_pct_penalised": 20.0 if v is None else v + shift, "fde_pct_penalised": 40.0 if v is None else 2 * (v + shift)}
            for i, v in enumerate(values)]


def _lav_seed(base, rft, passed=True, rft_gate=True):
    return {"scenes": {"sft": base, "sft_same_samples": base, "rft": rft},
            "gate": _gate(passed, {"sft": True, "sft_same_samples": True, "rft": rft_gate})}


def test_claims_on_common_ground_penalised_and_the_gate():
    rng = np.random.default_rng(0)
    base = list(5 + rng.normal(size=40))
    better = [v - 1 + 0.1 * rng.normal() for v in base]
    parsed_less = [None if i < 3 else v for i, v in enumerate(better)]  # 3 unparsed: straight path costs 20
    results = {"laviplan": {
        0: _lav_seed(_rows(base), _rows(better)),
        1: _lav_seed(_rows(base), _rows(parsed_less)),
        2: _lav_seed(_rows(base), _rows(better, shift=0.05)),
        3: _lav_seed(_rows(base), _rows([10.0] * 40), passed=False),    # gate failed: left out
        4: {"scenes": {"sft": _rows(base), "sft_same_samples": _rows(base), "rft": _rows(better)}},  # no gate record
    }}
    claims, skipped = build_claims(results, n_boot=200)
    easy = claims["laviplan.ade_easy"]
    # common ground: the 37 scenes every used seed parsed, in seeds 0, 1, 2
    assert easy["seeds"] == [0, 1, 2] and easy["n_scenes"] == 37 and easy["n"] == 111
    assert easy["pairs_per_seed"] == {"0": 40, "1": 37, "2": 40}
    assert easy["gate_failed_seeds"] == {"3": "blind", "4": "no gate record"}
    assert easy["ci95"][1] < 0 and easy["per_seed"]["1"]["diff"] < 0
    # penalised: every scene; seed 1's three unparsed answers cost 20 - base each
    pen = easy["penalised"]
    assert pen["n"] == 120 and pen["per_seed"]["1"]["diff"] == pytest.approx(
        np.mean([20.0 - b if i < 3 else v - b for i, (v, b) in enumerate(zip(better, base))]), abs=1e-4)
    assert pen["per_seed"]["1"]["diff"] > 0 and not pen["holds"] and not easy["holds"]
    assert "penalised (unparsed = straight path)" in easy["holds_reason"]
    assert "gate failed in seed(s) 3, 4 (left out)" in easy["holds_reason"]
    assert easy["all_seeds"]["seeds"] == [0, 1, 2, 3, 4]
    assert "laviplan.ade_hard" in claims and claims["laviplan.ade_hard"]["n"] == 0  # no hard scene
    assert claims["laviplan.ade_hard"]["primary"] and not easy["primary"]
    assert skipped == {} and "advisor.bar_vs_sip" not in claims  # no advisor results: no advisor claim
    # every seed parses: the claim holds; then the method arm failing the dev gate blocks it
    ok = {s: _lav_seed(_rows(base), _rows(better, shift=0.01 * s)) for s in range(3)}
    claims, _ = build_claims({"laviplan": ok}, n_boot=200)
    assert claims["laviplan.ade_easy"]["holds"], claims["laviplan.ade_easy"]["holds_reason"]
    ok[1] = _lav_seed(_rows(base), _rows(better, shift=0.01), rft_gate=False)
    claims, _ = build_claims({"laviplan": ok}, n_boot=200)
    c = claims["laviplan.ade_easy"]
    assert not c["holds"] and "seed 1: the method arm rft fails the dev gate" in c["holds_reason"]
    assert c["arm_gate"]["rft"]["1"]["passed"] is False and c["arm_gate"]["sft_same_samples"]["1"]["passed"]
    # LaViPlan's primary (ADE Hard) is alone in its Holm family; the secondaries are adjusted over every claim
    ps = {k: v["p"] for k, v in claims.items()}
    secondary = holm_adjust(ps)
    assert claims["laviplan.ade_hard"]["role"] == "primary" and claims["laviplan.ade_hard"]["p_holm"] is None
    assert all(v["p_holm"] == secondary[k] and v["role"] == "secondary" for k, v in claims.items() if not v["primary"])
    assert claims["laviplan.fde_easy"]["holm_family"] == "all 4 claims"


def test_holm_decides_holds():
    """Three primaries with raw p 0.02, 0.03, 0.04 (every other guard passed): Holm gives 3 * 0.02 =
    0.06, max(0.06, 2 * 0.03) = 0.06 and max(0.06, 0.04) = 0.06, so none holds. The secondary claim
    (raw p 0.001) is adjusted over all 4 claims: 4 * 0.001 = 0.004 < 0.05, so it holds; the one with
    no p never holds."""
    from laviplan.reproduce.report import _holm_decides

    def claim(p, primary):
        return {"p": p, "primary": primary, "holds": True, "holds_reason": "interval over 5 seeds x 300 scenes"}

    claims = {"a": claim(0.02, True), "b": claim(0.03, True), "c": claim(0.04, True), "d": claim(0.001, False)}
    _holm_decides(claims)
    assert [claims[k]["p_holm"] for k in "abcd"] == [0.06, 0.06, 0.06, 0.004]
    assert [claims[k]["holds"] for k in "abcd"] == [False, False, False, True]
    assert claims["a"]["holds_reason"] == "Holm-adjusted p = 0.06 not below 0.05 (over the 3 primary claims)"
    assert claims["d"]["holm_family"] == "all 4 claims" and claims["d"]["role"] == "secondary"
    both = {"x": {"p": None, "primary": False, "holds": False, "holds_reason": "zero-width interval"}}
    _holm_decides(both)
    assert both["x"]["holds_reason"] == ("zero-width interval; Holm-adjusted p undefined not below 0.05 "
                                         "(over all 1 claims)")


def _match(xs):
    return [{"id": f"t{i}", "match": float(x)} for i, x in enumerate(xs)]


def test_advisor_and_planner_claims_report_and_png(tmp_path):
    rng = np.random.default_rng(3)
    n = 60

    def adv_seed(s):
        sip = (rng.random(n) < 0.3).astype(float)
        bar = np.maximum(sip, (rng.random(n) < 0.4)).astype(float)
        return {"scenes": {"sip": _match(sip), "sip_same_steps": _match(sip), "dag_regex": _match(sip),
                           "dag_bar": _match(bar)},
                "gate": _gate(s != 1, {"sip": True, "sip_same_steps": True, "dag_regex": True, "dag_bar": True})}

    adv = {s: adv_seed(s) for s in range(3)}
    plan = {s: {"scenes": {arm: [{"id": f"t{i}", "pdms": 0.5 + 0.01 * i + (0.002 if arm == "rft" else 0.0)}
                                 for i in range(n)] for arm in ("reference", "reference_same_steps", "rft")},
                "gate": None} for s in range(3)}
    claims, skipped = build_claims({"advisor": adv, "planner": plan}, n_boot=300)
    bar = claims["advisor.bar_vs_sip_same_steps"]
    assert bar["primary"] and bar["seeds"] == [0, 2] and bar["gate_failed_seeds"] == {"1": "blind"}
    assert bar["discordant"]["worse"] == 0 and bar["discordant"]["better"] == sum(
        bar["discordant"]["per_seed"][s]["better"] for s in ("0", "2"))
    assert claims["advisor.bar_vs_sip"]["diff"] == bar["diff"]  # the same arms' values here
    rft = claims["planner.rft_vs_same_steps"]
    assert rft["diff"] == pytest.approx(0.002) and rft["advisor_gate"] == {"0": "passed", "1": "blind", "2": "passed"}
    assert rft["ci95"] == [0.002, 0.002] and not rft["holds"] and "zero-width" in rft["holds_reason"]
    assert skipped == {"planner.rft_pdms_vs_same_steps": "no planner result has the arm(s) rft_pdms"}
    from laviplan.reproduce.report import build_context

    context = build_context({"advisor": adv}, n_boot=300)
    assert context["advisor.same_steps_vs_sip"]["diff"] == 0.0
    report = {"seeds": [0, 1, 2], "n_boot": 300, "claims": claims, "skipped": skipped, "context": context,
              "gate": {"advisor": {str(s): adv[s]["gate"] for s in adv}}, "diagnostics": {}}
    text = format_markdown(report)
    row = next(line for line in text.splitlines() if line.startswith("| Advisor: DAG-BAR vs SIP + the same"))
    cells = [c.strip() for c in row.split("|")[1:-1]]
    assert cells[0].endswith(" *") and cells[1] == "higher"
    assert cells[8] == "-" and float(cells[7]) == pytest.approx(100 * bar["per_seed"]["0"]["diff"], abs=0.01)
    assert "| n | p | p Holm | holds |" in text and "n: scene x seed pairs" in text
    assert "- planner.rft_vs_same_steps: zero-width interval" in text
    assert "- planner.rft_pdms_vs_same_steps: not computed (no planner result has the arm(s) rft_pdms)" in text
    assert "advisor gate: 0 passed, 1 failed, 2 passed" in text
    assert "| advisor | 0 | 100 | 0.1 | [0.05, 0.15] | 0.01 |" in text
    assert "Advisor baseline with the image" not in text
    report["baselines"] = {"advisor.text_only_lookup": {"all_match": 0.4, "n": 300, "keys": 20, "majority_share": 0.25},
                           "advisor.image_probe": {"all_match": 0.78}, "advisor.image_probe_shuffled_images": {"all_match": 0.41}}
    text = format_markdown(report)
    assert "scores 40.0% all-match on the 300 test scenes (20 keys; majority class 25.0%)" in text
    assert "scores 78.0% all-match on the test scenes; with the images shuffled within each split 41.0%" in text
    png = draw_system(report, "advisor", tmp_path / "advisor.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert draw_system(report, "planner", tmp_path / "planner.png").is_file()
    assert draw_system(report, "laviplan", tmp_path / "laviplan.png") is None


def test_planner_trend_verdict_counts_the_seeds_whose_training_reward_rises():
    def trend(lo, lo_eta0, eps):
        return {"track/reward": {"slope": lo + 1e-4, "ci95": [lo, lo + 2e-4], "first": 1.0, "last": 1.01, "rises": lo > 0},
                "track_eta0/reward": {"slope": lo_eta0 + 1e-4, "ci95": [lo_eta0, lo_eta0 + 2e-4], "first": 1.3,
                                      "last": 1.32, "rises": lo_eta0 > 0},
                "eps_ratio": {"t99": eps}, "eps_within_2x": eps <= 2.0}

    diag = {"0": {"pretrain": {"best_step": 900, "stopped_step": 1300},
                  "trends": {"rft": trend(1e-5, 2e-5, 1.01), "reference_same_steps": trend(-1e-4, 1e-5, 0.9)}},
            "1": {"pretrain": {"best_step": 700, "stopped_step": 1100},
                  "trends": {"rft": trend(-3e-5, 4e-5, 2.5), "reference_same_steps": trend(2e-5, 1e-5, 0.95)}}}
    from laviplan.reproduce.report import planner_trends

    v = planner_trends(diag)
    assert v["rft"] == {"seeds": ["0", "1"], "rises": ["0"], "rises_eta0": ["0", "1"], "eps_within_2x": ["0"],
                        "every_seed": False}
    assert v["reference_same_steps"]["rises"] == ["1"] and not v["reference_same_steps"]["every_seed"]
    report = {"seeds": [0, 1], "n_boot": 300, "claims": {}, "skipped": {}, "gate": {}, "diagnostics": {"planner": diag}}
    text = format_markdown(report)
    assert ("- rft: the fixed-scene reward rises (interval above 0) in 1 of 2 seeds under its training sampler (0), "
            "2 of 2 at eta 0 (0, 1); epsilon error within 2x the reference's in 1 of 2") in text
    assert "| 1 | 700 / 1100 | rft | 0.00007 [-0.00003, 0.00017] | 1.000 -> 1.010 |" in text


def test_markdown_bounds_never_round_to_zero():
    from laviplan.reproduce.report import _num

    assert _num(0.000123) == "0.000123" and _num(-4.56789e-05) == "-4.568e-05" and _num(0.0) == "0"
    assert _num(0.00104, pct=True) == "0.104" and _num(None) == "-"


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
    # a misspelt key of a stage's setup (its own or a recipe's) would otherwise be dropped without a word
    with pytest.raises(ConfigError, match=r"advisor\.setup.*curriculum_step\b"):
        load_config(ReproduceConfig, None, ["advisor.setup={stage: {curriculum_step: 400}}"])
    with pytest.raises(ConfigError, match=r"laviplan\.setup.*train\.epoch\b"):
        load_config(ReproduceConfig, None, ["laviplan.setup={sft: {train.epoch: 2}}"])
    with pytest.raises(ConfigError, match=r"planner\.setup.*pretrian"):
        load_config(ReproduceConfig, None, ["planner.setup={pretrian: {train.steps: 2}}"])
    got = load_config(ReproduceConfig, None, ["laviplan.setup={stage: {data_dir: d}, sft: {train.epochs: 2}}"])
    assert got.laviplan.setup["sft"] == {"train.epochs": 2} and got.laviplan.setup["rft"]["train.max_steps"] == 40
    shipped = load_config(ReproduceConfig, Path(__file__).resolve().parents[1] / "configs" / "reproduce.yaml")
    assert shipped.seeds == [5, 6, 7, 8, 9] and shipped.laviplan.test_scenes >= 300 and shipped.bev_scenes // 10 >= 300
    assert shipped.confirmatory() and shipped.dev_seeds == [0, 1, 2, 3, 4] and shipped.dev_data_seed == 0
    assert not load_config(ReproduceConfig, None, ["seeds=[4,5]"]).confirmatory()  # seed 4 chose recipes
    assert not load_config(ReproduceConfig, None, ["data_seed=0"]).confirmatory()
    assert shipped == ReproduceConfig()  # a key not given takes the shipped protocol's value
    # ... key by key, a setup's too: one planner size changes, the schedule stays the shipped one
    one = load_config(ReproduceConfig, None, ["seeds=[3]", "planner.setup={pretrain: {train.steps: 20}}"])
    assert one.planner.setup["pretrain"] == {"train.steps": 20, "train.lr_schedule": "plateau"} and one.jobs == 2
    with pytest.raises(ConfigError, match="primary"):
        load_config(ReproduceConfig, None, ["primary.advisor=laviplan.ade_easy"])


def test_config_hash_covers_the_recipe_files(tmp_path, monkeypatch):
    """The run's config_hash is the resolved protocol plus the bytes of every recipe file it reads:
    one value changed in a recipe (not in reproduce.yaml) changes it; another system's file does not."""
    import shutil

    import laviplan.pipeline.stage_config as sc
    import laviplan.reproduce.config as rc
    from laviplan.reproduce.runner import _config_hash

    cfg = ReproduceConfig()
    h0, names = _config_hash(cfg)
    assert {"demo/advisor.yaml", "advice/tiny_sip.yaml", "advice/tiny_dag.yaml", "advice/tiny_regex_dag.yaml",
            "laviplan/tiny_sft.yaml", "laviplan/tiny_rft.yaml", "advice/tiny_dpretrain.yaml"} <= set(names)
    copy = tmp_path / "configs"
    shutil.copytree(sc.configs_dir(), copy)
    for mod in (sc, rc):
        monkeypatch.setattr(mod, "configs_dir", lambda: copy)
    assert _config_hash(cfg) == (h0, names)  # the same bytes elsewhere: the same hash
    dag = copy / "advice" / "tiny_dag.yaml"
    dag.write_text(dag.read_text() + "\n# one more line\n")
    h1, _ = _config_hash(cfg)
    assert h1 != h0
    only = cfg.model_copy(update={"systems": ["laviplan"]})
    assert "advice/tiny_dag.yaml" not in _config_hash(only)[1]


def test_a_dev_sweep_refuses_the_confirmatory_seeds_and_data(tmp_path):
    """Recipe choices read only exploratory runs: a confirmatory seed, or a reproduce folder made with
    another data_seed than dev_data_seed, is refused with the seed or the file named."""
    from laviplan.config import dump_config
    from laviplan.reproduce.config import check_dev_runs

    check_dev_runs(tmp_path, [0, 1, 2, 3, 4])  # no config.yaml (data generated by the sweep): seeds decide
    with pytest.raises(ConfigError, match=r"--seeds \[5\]"):
        check_dev_runs(tmp_path, [4, 5])
    (tmp_path / "config.yaml").write_text(dump_config(ReproduceConfig(seeds=[0, 1], data_seed=0)))
    check_dev_runs(tmp_path, [0, 1])
    (tmp_path / "config.yaml").write_text(dump_config(ReproduceConfig()))  # the shipped, confirmatory protocol
    with pytest.raises(ConfigError, match=r"config\.yaml: data_seed 1, not dev_data_seed 0"):
        check_dev_runs(tmp_path, [0])


def test_cli_bad_seeds_and_empty_report_exit_2(tmp_path):
    from laviplan.cli import app

    res = CliRunner().invoke(app, ["reproduce", "--seeds", "0,x", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "--seeds" in res.output
    res = CliRunner().invoke(app, ["reproduce", "--out", str(tmp_path / "big"), "laviplan.dev_scenes=900"])
    assert res.exit_code == 2 and "laviplan.scenes >= 2400" in res.output
    assert not (tmp_path / "big" / "config.yaml").exists()  # refused before any job
    res = CliRunner().invoke(app, ["reproduce", "--report-only", "--out", str(tmp_path / "none")])
    assert res.exit_code == 2 and "no job result" in res.output


def test_the_planner_job_passes_its_pretraining_schedule_to_the_stage(tmp_path, monkeypatch):
    """``planner.setup.pretrain``'s schedule and steps reach the reference's config (the stage's
    ``_configs``), over the demo's ``configs/demo/planner.yaml``."""
    from laviplan.pipeline import planner as stage
    from laviplan.reproduce.systems import run_planner

    seen = {}

    def fake_run(cfg, out, seed, scenes, advice=None):
        seen["cfg"] = cfg
        return {"joint": {}}  # no advisor row: run_planner refuses it after the call

    monkeypatch.setattr(stage, "run", fake_run)
    for schedule, steps in (("plateau", 6000), ("cosine", 3000)):
        cfg = load_config(ReproduceConfig, None, [
            f"planner.setup={{pretrain: {{train.lr_schedule: {schedule}, train.steps: {steps}}}}}"])
        with pytest.raises(RuntimeError, match="advisor"):
            run_planner(cfg, 0, tmp_path, tmp_path / "scenes.jsonl", tmp_path / "advisor")
        pre, arms = stage._configs(tmp_path, tmp_path / "scenes.jsonl", 0, seen["cfg"])
        assert pre.train.lr_schedule == schedule and pre.train.patience == 4 and pre.train.steps == steps
        assert pre.train.lr == 2e-3 and arms["rft"].train.steps == 100  # the demo's lr; the shipped GRPO steps
    with pytest.raises(ConfigError, match="lr_schedule"):
        load_config(ReproduceConfig, None, ["planner.setup={pretrain: {train.lr_schedule: linear}}"])


def test_schedule_datasets_first_and_dependencies():
    """The datasets are the first jobs, side by side; LaViPlan needs synth-road only, the advisor
    synth-bev, the planner synth-bev and its seed's advisor."""
    from laviplan.reproduce.runner import _needs, _schedule

    cfg = ReproduceConfig(seeds=[0, 1], data_seed=0)
    order = _schedule(cfg)
    assert order[:2] == [("synth_road", 0), ("synth_bev", 0)] and order[-2:] == [("planner", 0), ("planner", 1)]
    assert _needs(("laviplan", 1), 0) == [("synth_road", 0)]
    assert _needs(("advisor", 0), 0) == [("synth_bev", 0)]
    assert _needs(("planner", 1), 0) == [("synth_bev", 0), ("advisor", 1)]
    only = _schedule(ReproduceConfig(seeds=[3], systems=["laviplan"], data_seed=0))
    assert only == [("synth_road", 0), ("laviplan", 3)]


# --------------------------------------------------------------------------- one real job


QUICK = [
    "systems=[laviplan]", "seeds=[0]", "jobs=1", "n_boot=200",
    "laviplan.scenes=90", "laviplan.test_scenes=8", "laviplan.dev_scenes=10", "laviplan.sample_prompts=0",
    "laviplan.setup={sft: {train.epochs: 1}, rft: {train.max_steps: 2, grpo.num_generations: 2, "
    "train.per_device_batch_size: 4, grpo.max_completion_length: 48}}",
    "gate.probe_rows=10", "gate.roll=3",
]


def test_reproduce_laviplan_job_end_to_end_and_resume(tmp_path, monkeypatch):
    """One LaViPlan seed at seconds-size: the job trains, scores every test scene per arm (also
    penalised), measures the gate on the dev scenes, and a second call reuses the stamped result
    instead of training again."""
    from laviplan.reproduce.runner import run_reproduce

    cfg = load_config(ReproduceConfig, None, QUICK)
    report = run_reproduce(cfg, tmp_path)
    result = json.loads((tmp_path / "laviplan" / "seed0" / "result.json").read_text())
    assert set(result["scenes"]) == {"sft", "sft_same_samples", "rft"}
    assert all(len(rows) == 8 for rows in result["scenes"].values())
    assert all(r["ade_pct_penalised"] is not None for rows in result["scenes"].values() for r in rows)
    assert result["arms"]["equal"] and result["diagnostics"]["steps"] == 2
    # the control trained on the prompts RFT visited, in its order (the first samples_seen of them)
    from laviplan.train.rows import read_visits

    visited = read_visits(tmp_path / "laviplan" / "seed0" / "laviplan" / "rft")
    assert result["arms"]["rft"]["prompts_visited"] == len(visited) >= result["arms"]["sft_same_samples"]["samples_seen"]
    control = json.loads(next((tmp_path / "laviplan" / "seed0" / "laviplan" / "sft_same_samples").rglob(
        "train_ids.json")).read_text())
    assert control["this_stage"]["n"] == len(set(visited))  # its rows are the visited prompts, no other
    g = result["gate"]["image_use"]["completion"]
    assert g["n"] == 10 and np.isfinite(g["nll_true"]) and np.isfinite(g["nll_shuffled"])
    assert result["gate"]["dev_scenes"] == 10 and set(result["gate"]["arms"]) == {"sft", "sft_same_samples", "rft"}
    assert 0 <= result["gate"]["image_use"]["answer_change_rate"] <= 1
    assert result["gate"]["image_use"]["placebo"]["n"] == 10
    assert result["setup"]["stage"]["rft_set_seed"] == cfg.data_seed == 1  # the data seed draws the RFT set
    cpu = result["cpu_seconds"]  # every stage of the job, the gate's probes included, and the rest
    assert {"data", "sft", "rft", "sft_same_samples", "eval", "gate", "other"} <= set(cpu)  # no sampling here
    assert cpu["sft"] > 0 and cpu["gate"] > 0 and all(v >= 0 for v in cpu.values())
    assert set(report["claims"]) == {"laviplan.ade_easy", "laviplan.ade_hard", "laviplan.fde_easy", "laviplan.fde_hard"}
    saved = json.loads((tmp_path / "reproduce.json").read_text())
    assert saved["claims"].keys() == report["claims"].keys() and saved["test_scenes"]["laviplan"]["0"] == 8
    assert saved["cpu_seconds"]["laviplan"]["sft"] == cpu["sft"] and saved["config_hash"] and saved["run"]["date"]
    assert "| laviplan | sft |" in (tmp_path / "reproduce.md").read_text()
    assert (tmp_path / "reproduce.md").is_file() and (tmp_path / "reproduce_laviplan.png").is_file()
    mtime = (tmp_path / "laviplan" / "seed0" / "result.json").stat().st_mtime
    run_reproduce(cfg, tmp_path)
    assert "reusing laviplan seed 0" in (tmp_path / "laviplan" / "seed0.log").read_text()
    assert (tmp_path / "laviplan" / "seed0" / "result.json").stat().st_mtime == mtime
    # a report-only rebuild keeps the claims and the seconds of the run that computed the jobs
    before = json.loads((tmp_path / "reproduce.json").read_text())  # written by the resumed run
    import laviplan.reproduce.runner as runner

    # ... and its config hash: a recipe file edited since then does not change what the run was
    monkeypatch.setattr(runner, "_config_hash", lambda cfg: ("edited-since", []))
    rebuilt = run_reproduce(cfg, tmp_path, report_only=True)
    assert rebuilt["report_only"] and not before["report_only"] and rebuilt["seconds"] == before["seconds"]
    assert rebuilt["claims"]["laviplan.ade_easy"] == saved["claims"]["laviplan.ade_easy"]
    assert (rebuilt["config_hash"], rebuilt["config_files"]) == (before["config_hash"], before["config_files"])
    assert "laviplan/tiny_sft.yaml" in before["config_files"] and "advice/tiny_sip.yaml" not in before["config_files"]


@pytest.mark.slow
def test_reproduce_all_systems_two_seeds(tmp_path):
    """Every system, two seeds, seconds-size: every claim is reported, planners wait for advisors."""
    from laviplan.reproduce.runner import run_reproduce

    cfg = load_config(ReproduceConfig, None, [
        "seeds=[0,1]", "jobs=2", "n_boot=200", "bev_scenes=140", "bev_image_size=56",
        "laviplan.scenes=90", "laviplan.test_scenes=8", "laviplan.dev_scenes=10", "laviplan.sample_prompts=2",
        "laviplan.setup={sft: {train.epochs: 1}, rft: {train.max_steps: 2, grpo.num_generations: 2, "
        "train.per_device_batch_size: 4, grpo.max_completion_length: 48}}",
        "advisor.sample_prompts=4",  # the demo's quick advisor (not the shipped 64-token curriculum), with the control
        "advisor.setup={stage: {model: {}, curriculum_stop_loss: 1000.0, sip_same_steps: true}, "
        "curriculum: {train.max_steps: 6}, sip: {train.epochs: 1, train.max_steps: -1}, "
        "dag: {train.max_steps: 2, grpo.num_generations: 4, train.per_device_batch_size: 8}}",
        "planner.setup={pretrain: {train.steps: 20}, arms: {train.steps: 3}}", "gate.probe_rows=10", "gate.roll=3",
    ])
    report = run_reproduce(cfg, tmp_path)
    assert not report["failed"]
    assert set(report["baselines"]) == {"advisor.text_only_lookup", "advisor.image_probe",
                                        "advisor.image_probe_shuffled_images"}
    assert report["baselines"]["advisor.image_probe"]["n"] == 14  # the 14 test scenes of 140
    from laviplan.reproduce.report import CLAIMS

    assert set(report["claims"]) == set(CLAIMS) and not report["skipped"]  # the planner trains both GRPO arms
    assert set(report["gate"]) == {"laviplan", "advisor"} and set(report["gate"]["advisor"]) == {"0", "1"}
    assert set(report["gate"]["advisor"]["0"]["arms"]) == {"sip", "sip_same_steps", "dag_regex", "dag_bar"}
    assert report["arms"]["advisor"]["0"]["equal"] and report["arms"]["advisor"]["0"]["sip_same_steps"]["steps"] == 2
    assert report["seconds"]["jobs"].keys() >= {"data/synth_road", "data/synth_bev"}
    assert report["claims"]["planner.rft_vs_same_steps"]["n"] == 2 * report["test_scenes"]["planner"]["0"]
    for system in ("laviplan", "advisor", "planner"):
        assert (tmp_path / f"reproduce_{system}.png").is_file()


def test_pct_cap_bounds_one_wild_answer_and_keeps_the_uncapped_means():
    """3 seeds x 40 easy scenes, SFT + same samples at 5 % ADE everywhere, RFT at 4 %; in seed 0 one
    RFT answer is 2,705 %. Capped at 100: seed 0's difference is (39 x (4 - 5) + (100 - 5)) / 40 = 1.4
    (uncapped (-39 + 2,700) / 40 = 66.525), seeds 1 and 2 -1.0; the claim's mean (1.4 - 2) / 3 = -0.2,
    uncapped (66.525 - 2) / 3 = 21.5083."""
    rft0 = [2705.0] + [4.0] * 39
    results = {"laviplan": {s: _lav_seed(_rows([5.0] * 40), _rows(rft0 if s == 0 else [4.0] * 40)) for s in range(3)}}
    claims, _ = build_claims(results, n_boot=200, pct_cap=100.0)
    c = claims["laviplan.ade_easy"]
    assert c["per_seed"]["0"]["diff"] == pytest.approx(1.4) and c["per_seed"]["1"]["diff"] == -1.0
    assert c["diff"] == pytest.approx(-0.2, abs=1e-4) and c["cap"] == 100.0
    assert c["uncapped"]["diff"] == pytest.approx(21.5083, abs=1e-4) and c["penalised"]["uncapped"]["b"] > 20
    assert claims["laviplan.fde_easy"]["per_seed"]["0"]["diff"] == pytest.approx((39 * -2 + 90) / 40)
    uncapped, _ = build_claims(results, n_boot=200)
    assert uncapped["laviplan.ade_easy"]["diff"] == pytest.approx(21.5083, abs=1e-4)
    assert "uncapped" not in uncapped["laviplan.ade_easy"]
    report = {"seeds": [0, 1, 2], "n_boot": 200, "claims": claims, "skipped": {}, "context": {}, "gate": {},
              "diagnostics": {}}
    table = [line for line in format_markdown(report).splitlines() if line.startswith("| ")]
    assert len({line.count("|") for line in table[:6]}) == 1, table[:6]
    assert any(line.startswith("| (same, uncapped: the claim caps each scene at 100)") for line in table)


def test_unequal_budgets_block_an_equal_budget_claim():
    """Seed 1's control saw 38 samples where RFT saw 40: the claim against the control does not
    hold and names the seed and both budgets; RFT vs SFT (context, no control) is not blocked."""
    rng = np.random.default_rng(0)
    base = list(5 + rng.normal(size=40))
    better = [v - 1 + 0.1 * rng.normal() for v in base]
    ok = {s: _lav_seed(_rows(base), _rows(better, shift=0.01 * s)) for s in range(3)}
    for s in ok:
        ok[s]["arms"] = {"sft_same_samples": {"steps": 20, "samples_seen": 40}, "rft": {"steps": 20, "samples_seen": 40},
                         "equal": True}
    ok[1]["arms"] = {"sft_same_samples": {"steps": 19, "samples_seen": 38}, "rft": {"steps": 20, "samples_seen": 40},
                     "equal": False}
    claims, _ = build_claims({"laviplan": ok}, n_boot=200)
    c = claims["laviplan.ade_easy"]
    assert not c["holds"]
    assert ("seed 1: the compared arms' budgets differ (sft_same_samples: steps 19, samples_seen 38; rft: steps 20, "
            "samples_seen 40)") in c["holds_reason"]
    from laviplan.reproduce.report import build_context

    assert build_context({"laviplan": ok}, n_boot=200)["laviplan.rft_vs_sft.ade_easy"]["holds"]


def test_cpu_table_sums_the_seeds_and_states_the_rl_share():
    """Two planner seeds: pretrain 100 + 80, rft 10 + 10, eval 30 + 30, other 0 + 20: totals 180, 20,
    60, 20 (of 280); the RL stages (rft) hold 20 / 280 = 7.1 %. A job without a clock adds nothing."""
    from laviplan.reproduce.report import cpu_lines, cpu_table

    results = {"planner": {0: {"cpu_seconds": {"pretrain": 100, "rft": 10, "eval": 30, "other": 0}},
                           1: {"cpu_seconds": {"pretrain": 80, "rft": 10, "eval": 30, "other": 20}}},
               "advisor": {0: {}}}
    table = cpu_table(results)
    assert table == {"planner": {"pretrain": 180.0, "eval": 60.0, "rft": 20.0, "other": 20.0}}
    lines = cpu_lines({"cpu_seconds": table})
    assert "| planner | pretrain | 180 | 64.3% |" in lines and "| planner | **all** (RL stages 7.1%) | 280 | 100% |" in lines
    assert cpu_lines({}) == []
