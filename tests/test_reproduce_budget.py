"""scripts/reproduce_budget.py: the wall time of a reproduce run with its RL steps multiplied."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


def _report() -> dict:
    # 2 jobs, 1,000 s wall; RL + controls: laviplan 40 + 10, advisor 100 + 50 (control), planner 200 + 100
    return {"jobs": 2, "seconds": {"total": 1000.0},
            "cpu_seconds": {"laviplan": {"sft": 450.0, "rft": 40.0, "sft_same_samples": 10.0},
                            "advisor": {"sip": 500.0, "dag_bar": 60.0, "dag_regex": 40.0, "control": 50.0, "eval": 50.0},
                            "planner": {"pretrain": 300.0, "rft": 120.0, "rft_pdms": 80.0,
                                        "reference_same_steps": 100.0, "eval": 100.0}}}


def test_the_projection_by_hand(load_script):
    m = load_script("reproduce_budget")
    b = m.budget(_report(), 4.0, 1500.0)
    # scaling CPU 50 + 150 + 300 = 500 of 1,900; 3 x 500 more over 2 jobs: 1,000 + 750 = 1,750 s
    assert b["measured_cpu_s"] == 1900.0 and b["rl_share_of_cpu"] == pytest.approx(500 / 1900, abs=1e-4)
    assert b["projected_wall_s"] == 1750.0 and not b["fits"]
    assert b["cpu_s_to_cut_from_fixed_stages"] == 500.0  # (1,750 - 1,500) x 2
    assert b["largest_multiplier_inside_limit"] == 3.0  # 1 + 500 x 2 / 500
    assert b["packing"] == pytest.approx(0.95)  # 1,900 / (2 x 1,000)
    assert b["rl_share_of_cpu_at_multiplier"] == pytest.approx(2000 / 3400, abs=1e-4)
    assert b["systems"]["advisor"]["scaling_stages"] == ["dag_bar", "dag_regex", "control"]
    assert b["systems"]["planner"]["cpu_s_at_multiplier"] == 700.0 + 3 * 300.0
    assert m.budget(_report(), 1.0, 1500.0)["projected_wall_s"] == 1000.0
    tight = m.budget(_report(), 4.0, 600.0)  # the fixed stages alone take 1,000 - 500 / 2 = 750 s
    assert tight["wall_s_without_rl"] == 750.0 and tight["largest_multiplier_inside_limit"] == 0.0


def test_a_report_without_its_clocks_is_refused_by_name(tmp_path):
    script = Path(__file__).resolve().parents[1] / "scripts" / "reproduce_budget.py"
    bad = tmp_path / "reproduce.json"
    bad.write_text(json.dumps({"jobs": 2, "seconds": {"total": 10.0}}))
    res = subprocess.run([sys.executable, str(script), str(bad)], capture_output=True, text=True)
    assert res.returncode != 0 and "reproduce.json: the report has no cpu_seconds" in res.stderr
    bad.write_text('{"jobs": 2, "seconds": ')  # truncated
    res = subprocess.run([sys.executable, str(script), str(bad)], capture_output=True, text=True)
    assert res.returncode != 0 and "cannot read a reproduce.json" in res.stderr
