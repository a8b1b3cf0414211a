"""scripts/sweep_planner_dev.py's selection rule on hand-made per-seed dev scores."""

import json
from pathlib import Path

import pytest


def _write(folder: Path, run: str, expert: list[float], none: list[float], rises: bool = True) -> None:
    rec = {"run": run, "overrides": {}, "ids": [f"s{i}" for i in range(len(expert))], "expert": expert, "none": none,
           "cpu_seconds": 1.0}
    if run != "reference" and not run.endswith("_control"):
        rec["track"] = {"rises": rises, "slope": 1e-4}
        rec["kl"] = 0.01
    (folder / f"dev_{run}.json").write_text(json.dumps(rec))


def test_a_variant_wins_only_if_its_seed_level_interval_excludes_0_and_no_advice_does_not_fall(tmp_path, load_script):
    """3 seeds x 4 dev scenes. current 0.5 everywhere; `up` adds 0.10 / 0.12 / 0.08 in seeds 0-2 on every scene
    (mean +0.10, the interval above 0) and keeps no-advice PDMS; `up_but_blind` adds the same with the expert
    advice but loses 0.05 with none: it does not win. Each control sits 0.02 under its arm."""
    for s, d in enumerate((0.10, 0.12, 0.08)):
        folder = tmp_path / f"seed{s}"
        folder.mkdir()
        _write(folder, "reference", [0.4] * 4, [0.4] * 4)
        for run, e, n in (("current", 0.5, 0.5), ("up", 0.5 + d, 0.5), ("up_but_blind", 0.5 + d, 0.45)):
            _write(folder, run, [e, e + 0.01, e - 0.01, e], [n] * 4)
            _write(folder, f"{run}_control", [e - 0.02, e + 0.01 - 0.02, e - 0.03, e - 0.02], [n] * 4)
    summary = load_script("sweep_planner_dev").summarise(tmp_path, [0, 1, 2], ["current", "up", "up_but_blind"])
    cur, up, blind = (summary["variants"][v] for v in ("current", "up", "up_but_blind"))
    assert summary["reference"]["expert"] == [0.4] * 3 and summary["dev_scenes"] == 4
    assert cur["expert"]["vs_current"] is None and not cur["wins"]
    assert cur["expert"]["vs_control"]["mean"] == pytest.approx(0.02)
    assert cur["expert"]["vs_reference"]["mean"] == pytest.approx(0.1)
    assert up["expert"]["pdms"] == [0.6, 0.62, 0.58] and up["expert"]["vs_current"]["mean"] == pytest.approx(0.1)
    assert up["expert"]["vs_current"]["ci95"][0] > 0 and up["expert"]["vs_current"]["df"] == 2
    assert up["wins"] and up["track_rises"] == [True] * 3
    assert blind["none"]["vs_current"]["mean"] == pytest.approx(-0.05) and not blind["wins"]
    assert json.loads((tmp_path / "summary.json").read_text())["variants"]["up"]["wins"] is True
