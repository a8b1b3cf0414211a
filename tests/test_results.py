"""RESULTS.md, the README's result tables and the config field reference are generated from the
committed json and the field descriptions, never typed: the committed files must equal what
``laviplan results`` builds now, and the builder renders hand-checked numbers."""

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from laviplan.cli import app
from laviplan.reproduce.results import (
    field_reference,
    load_results,
    readme_blocks,
    render_results_md,
    replace_blocks,
    stale_files,
)

ROOT = Path(__file__).resolve().parents[1]
DATE = re.compile(r"\b20\d\d-\d\d-\d\d\b")


def test_committed_results_readme_tables_and_reference_are_fresh():
    """Regenerate from docs/results/*.json and the configs: every generated file equals the
    committed one (run `laviplan results` after changing the json, the generator or a description)."""
    assert stale_files(ROOT) == []


def test_committed_summary_records_its_code_and_date():
    summary = load_results(ROOT)["summary"]
    run = summary["run"]
    assert re.fullmatch(r"[0-9a-f]{12}", run["code"]) and DATE.fullmatch(run["date"])
    assert {"laviplan", "rewards", "advice", "planner"} <= set(summary)


def _summary() -> dict:
    """A hand-made demo summary: every number the tables show is chosen here."""
    sub = lambda ade, fde, rate: {"ade_pct": ade, "fde_pct": fde, "parse_rate": rate, "n": 2}  # noqa: E731
    lav = {arm: {"easy": sub(1.0 + i, 2.0 + i, 1.0), "hard": sub(10.0 + i, 20.0 + i, 0.5), "all": sub(0, 0, 0.75),
                 "consistency": 0.9}
           for i, arm in enumerate(("sft", "sft_same_samples", "rft"))}
    lav.update(common_ground={"n": 4, "n_common": 3, "common": {"all": 3, "easy": 2, "hard": 1}},
               arms={"sft_same_samples": {"steps": 5, "samples_seen": 10}, "rft": {"steps": 5, "samples_seen": 10},
                     "equal": True},
               setup={"test_samples": 4})
    adv = {k: {"n": 40, "all_match": a, "direction_acc": 0.5, "speed_acc": 0.25, "parse_rate": 1.0}
           for k, a in (("sip", 0.25), ("dag_regex", 0.125), ("dag_bar", 0.175))}
    joint = {advice: {h: {"pdms": p + d, "nc": 1.0, "collision_rate": 0.1, "alignment": 0.5}
                      for h, d in (("reference", 0.0), ("reference_same_steps", 0.01), ("rft", 0.02), ("rft_pdms", 0.03))}
             for advice, p in (("advisor", 0.668), ("none", 0.358), ("expert", 0.642))}
    trend = {"slope": 0.00067, "ci95": [0.00046, 0.00088], "first": 0.89, "last": 0.98, "rises": True}
    planner = {"joint": joint, "baselines": {"constant_velocity": {"pdms": 0.447}, "expert": {"pdms": 1.0}},
               "diagnostics": {"test_scenes": 40, "updates_per_arm": 200, "claims_advice": "advisor",
                               "pretrain": {"best_step": 900, "stopped_step": 1300},
                               "claims": {"rft vs reference_same_steps": {"a": 0.678, "b": 0.688, "diff": 0.01,
                                                                          "ci95": [-0.021, 0.043], "n": 40,
                                                                          "holds": False}},
                               "trends": {"rft": {"track/reward": trend, "track_eta0/reward": trend,
                                                  "eps_ratio": {"t99": 0.9, "t899": 1.05}}}}}
    rewards = {"cases": [{"case": "exact", "format": 1.0, "planning": 0.0, "total": 1.0, "ade_px": 0.0}]}
    return {"seed": 0, "run": {"code": "abcdef012345", "commit": "1234567", "dirty": False, "date": "2026-12-24"},
            "laviplan": lav, "rewards": rewards, "advice": adv, "planner": planner,
            "seconds": {"laviplan": 321.4, "advice": 134.5, "wall": 571.6}}


def test_demo_tables_without_a_reproduce_json():
    """No reproduce.json: RESULTS.md says so plainly, the README shows the demo labelled as one seed
    and no claim, the README blocks carry no date and RESULTS.md keeps it."""
    s = _summary()
    text = render_results_md(s, None)
    assert "**No confirmatory 5-seed run is committed yet**" in text
    assert "code abcdef012345, commit 1234567, date 2026-12-24; wall 572 s (laviplan 321 s, advice 134 s)" in text
    # LaViPlan: arm i has ADE Easy 1 + i, Hard 10 + i, FDE Easy 2 + i, Hard 20 + i; parse 75 / 100 / 50 %
    assert "| SFT + RFT (GRPO) | 3.00 | 12.00 | 4.00 | 22.00 | 75.0 / 100.0 / 50.0 | 90.0 |" in text
    assert "on the 3 scenes all three arms parsed (2 Easy, 1 Hard)" in text
    # held-out PDMS 67.8 -> 68.8: +1.0 [-2.1, +4.3], not above 0
    assert "| rft vs reference_same_steps | 67.8 | 68.8 | +1.0 [-2.1, +4.3] | 40 | no |" in text
    # slope 0.67e-3 per step [0.46, 0.88]; worst epsilon ratio 1.05
    assert "| RFT, DwA reward (GRPO) | +0.67 [+0.46, +0.88] | +0.67 [+0.46, +0.88] | 0.890 -> 0.980 | 1.05 |" in text
    blocks = readme_blocks(s, None)
    assert all("not a claim" in b and "not yet measured" in b and not DATE.search(b) for b in blocks.values())
    assert "| SIP + DAG, BAR | 17.5 | 50.0 | 25.0 | 100.0 |" in blocks["advice"]
    # PDMS per head under each advice source: advisor 66.8 + 2, none 35.8 + 2, oracle 64.2 + 2
    assert "| RFT, DwA reward (GRPO) | 68.8 | 37.8 | 66.2 |" in blocks["advice"]
    assert "constant velocity 44.7, log (human-like driver) 100.0" in blocks["advice"]


def _reproduce_report() -> dict:
    """A small reproduce.json built by the report code: 3 seeds, advisor and planner."""
    from laviplan.reproduce.report import build_claims, build_context

    n = 40
    sip = np.zeros(n)
    bar = (np.arange(n) < 12).astype(float)  # BAR right on 12 more scenes than SIP in every seed: +30 points
    gate = {"passed": True, "failed": [], "min_gap": 0.01, "classes": {"accuracy": 0.7, "accuracy_lower95": 0.6,
                                                                        "majority_share": 0.5, "recall": {"a": 0.8},
                                                                        "n_distinct": 3, "n": 100},
            "arms": {arm: {"passed": True, "failed": [], "classes": {"accuracy": 0.7, "accuracy_lower95": 0.6,
                                                                     "majority_share": 0.5, "recall": {"a": 0.8},
                                                                     "n_distinct": 3}}
                     for arm in ("sip", "sip_same_steps", "dag_regex", "dag_bar")}}
    match = lambda xs: [{"id": f"t{i}", "match": float(x)} for i, x in enumerate(xs)]  # noqa: E731
    adv = {s: {"scenes": {"sip": match(sip), "sip_same_steps": match(sip), "dag_regex": match(sip),
                          "dag_bar": match(bar)}, "gate": gate} for s in range(3)}
    # the GRPO head scores every scene 0.002 above the control: +0.20 PDMS points, a zero-width interval
    plan = {s: {"scenes": {arm: [{"id": f"t{i}", "pdms": 0.5 + 0.01 * i + (0.002 if arm == "rft" else 0.0)}
                                 for i in range(n)] for arm in ("reference", "reference_same_steps", "rft")}}
            for s in range(3)}
    results = {"advisor": adv, "planner": plan}
    claims, skipped = build_claims(results, n_boot=200)
    return {"seeds": [0, 1, 2], "n_boot": 200, "claims": claims, "skipped": skipped,
            "context": build_context(results, n_boot=200), "gate": {"advisor": {str(s): gate for s in adv}},
            "diagnostics": {}, "seconds": {"total": 1234.0}, "report_only": False,
            "code": {"advisor/seed0": "aaaaaaaaaaaa", "advisor/seed1": "aaaaaaaaaaaa", "planner/seed0": "bbbbbbbbbbbb"},
            "run": {"code": "cccccccccccc", "commit": "7654321", "date": "2026-12-30"}}


def test_a_reproduce_json_becomes_the_headline():
    """With a reproduce.json the README's blocks show each primary claim and whether it holds, from
    the report itself, and RESULTS.md carries the full report with its code hashes and date."""
    report = _reproduce_report()
    s = _summary()
    text = render_results_md(s, report)
    assert "No confirmatory" not in text
    assert "job code hashes: aaaaaaaaaaaa (2 jobs); bbbbbbbbbbbb (1 jobs)" in text and "date 2026-12-30" in text
    assert "| Claim | better | a | b | diff |" in text  # the report's own table (format_markdown)
    blocks = readme_blocks(s, report)
    planner = report["claims"]["planner.rft_vs_same_steps"]
    assert not planner["holds"] and "zero-width" in planner["holds_reason"]
    assert "`planner.rft_vs_same_steps` +0.20 [+0.20, +0.20]: **does not hold**" in blocks["advice"]
    bar = report["claims"]["advisor.bar_vs_sip_same_steps"]
    assert bar["diff"] == pytest.approx(0.30)
    verdict = "holds" if bar["holds"] else "does not hold"
    assert "`advisor.bar_vs_sip_same_steps` +30.00 [" in blocks["advice"] and f"**{verdict}**" in blocks["advice"]
    assert "`laviplan.ade_hard` not computed" in blocks["laviplan"]
    # the report says which kind of run it is: one on seeds the recipes were chosen on is exploratory
    assert "**An exploratory run**" in text and "(an exploratory run)" in blocks["advice"]
    report.update(confirmatory=True, seeds=[5, 6, 7], data_seed=1, config_hash="0123456789abcdef")
    text = render_results_md(s, report)
    assert "**The confirmatory run**: data_seed 1, seeds [5, 6, 7], config hash `0123456789abcdef`" in text
    assert "Every earlier run is exploratory: [2026-12-21_reproduce_laviplan_300_dev_scenes.md]" in text
    assert "Headline claim over seeds [5, 6, 7] (the confirmatory run)" in readme_blocks(s, report)["advice"]
    assert not any(DATE.search(b) for b in blocks.values()) and "not a claim" not in blocks["advice"]


def test_replace_blocks_names_a_missing_marker():
    text = "a\n<!-- results:x -->\nold\n<!-- /results:x -->\nb\n"
    assert replace_blocks(text, {"x": "new"}) == "a\n<!-- results:x -->\nnew\n<!-- /results:x -->\nb\n"
    with pytest.raises(ValueError, match="results:y"):
        replace_blocks(text, {"y": "new"})


def test_field_reference_lists_every_field_with_its_description():
    from laviplan.train.diffusion_config import RFTTrainConfig

    text = field_reference()
    rft = text.split("## `laviplan diffusion rft`")[1].split("\n## ")[0]
    for name, field in RFTTrainConfig.model_fields.items():
        row = next(line for line in rft.splitlines() if line.startswith(f"| `train.{name}` |"))
        assert " ".join((field.description or "").split()).replace("|", "\\|") in row
    assert "| `train.lr` | float | `0.0001` |" in rft


def test_cli_results_check_writes_and_errors(tmp_path):
    """`laviplan results --check` exits 1 on a stale file, `laviplan results` rebuilds it, and a
    missing summary is exit 2 naming the file."""
    runner = CliRunner()
    (tmp_path / "docs" / "results").mkdir(parents=True)
    (tmp_path / "docs" / "results" / "summary.json").write_text(json.dumps(_summary()))
    readme = "# x\n<!-- results:laviplan -->\n<!-- /results:laviplan -->\n<!-- results:advice -->\n<!-- /results:advice -->\n"
    (tmp_path / "README.md").write_text(readme)
    out = runner.invoke(app, ["results", "--check", "--root", str(tmp_path)])
    assert out.exit_code == 1 and "stale:" in out.output
    out = runner.invoke(app, ["results", "--root", str(tmp_path)])
    assert out.exit_code == 0 and (tmp_path / "RESULTS.md").is_file()
    assert "| SFT | 1.00 | 10.00 |" in (tmp_path / "README.md").read_text()
    assert runner.invoke(app, ["results", "--check", "--root", str(tmp_path)]).exit_code == 0
    shutil.rmtree(tmp_path / "docs" / "results")
    out = runner.invoke(app, ["results", "--root", str(tmp_path)])
    assert out.exit_code == 2 and "summary.json" in out.output
