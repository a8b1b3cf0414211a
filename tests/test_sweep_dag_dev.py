"""scripts/sweep_dag_dev.py's selection rule on hand-made per-seed results."""

import json
from pathlib import Path

import pytest


def _write(folder: Path, name: str, match: list[float], fixed: float) -> None:
    ids = [f"s{i}" for i in range(len(match))]
    if name == "sip":
        (folder / "sip_dev.json").write_text(json.dumps({"ids": ids, "match": match, "parsed": [True] * len(match)}))
    else:
        (folder / name).mkdir(parents=True)
        (folder / name / "dev.json").write_text(json.dumps({
            "overrides": {}, "ids": ids, "match": match, "parsed": [True] * len(match), "bar_rise": 0.0,
            "kl_mean": 0.01, "frac_reward_zero_std": 0.1, "cpu_seconds": 1.0}))
    (folder / f"fixed_{name}.json").write_text(json.dumps({"ids": ids, "sampled_match": [fixed] * len(match)}))


def test_a_variant_that_lowers_the_training_reward_in_one_seed_is_not_eligible(tmp_path, load_script):
    """SIP 0.25 on 4 dev scenes in every seed; current 0.5; x 0.75 / 1.0 / 0.5, so x - SIP is
    0.5 / 0.75 / 0.25 and x - current +0.25 / +0.5 / 0 (mean 0.25). The fixed-prompt training
    reward: SIP 0.5, current 0.6, x 0.7 / 0.7 / 0.4: x falls below SIP's in seed 2."""
    x = {0: [1, 1, 1, 0], 1: [1, 1, 1, 1], 2: [1, 1, 0, 0]}
    for s in range(3):
        folder = tmp_path / f"seed{s}"
        folder.mkdir()
        _write(folder, "sip", [1, 0, 0, 0], 0.5)
        _write(folder, "current", [1, 1, 0, 0], 0.6)
        _write(folder, "x", x[s], 0.4 if s == 2 else 0.7)
    summary = load_script("sweep_dag_dev").summarise(tmp_path, [0, 1, 2], ["current", "x"])
    cur, row = summary["variants"]["current"], summary["variants"]["x"]
    assert summary["sip_dev_all_match"] == [0.25] * 3
    assert cur["vs_sip"] == [0.25] * 3 and cur["fixed_prompt_rise"] == [pytest.approx(0.1)] * 3
    assert cur["eligible"] and not cur["wins"] and cur["vs_current"] is None
    assert row["dev_all_match"] == [0.75, 1.0, 0.5] and row["vs_sip"] == [0.5, 0.75, 0.25]
    assert row["fixed_prompt_rise"] == [pytest.approx(0.2), pytest.approx(0.2), pytest.approx(-0.1)]
    assert row["vs_current"]["mean"] == pytest.approx(0.25) and row["vs_current"]["k"] == 3
    assert not row["eligible"] and not row["wins"]
    assert json.loads((tmp_path / "summary.json").read_text())["variants"]["x"]["eligible"] is False


def test_the_variant_is_compared_with_its_own_control_only_where_every_seed_has_one(tmp_path, load_script):
    """x 0.75 / 1.0 on 4 dev scenes; its same-steps control 0.5 / 0.75, so x - control is +0.25 in
    both seeds (mean 0.25, k 2). current has a control in seed 0 only: no comparison. A probe of
    x's control at lr 1e-4 (all 4 scenes matched in both seeds) is reported apart: x - probe is
    -0.25 / 0, vs SIP +0.75."""
    x = {0: [1, 1, 1, 0], 1: [1, 1, 1, 1]}
    ctrl = {0: [1, 1, 0, 0], 1: [1, 1, 1, 0]}
    for s in range(2):
        folder = tmp_path / f"seed{s}"
        folder.mkdir()
        _write(folder, "sip", [1, 0, 0, 0], 0.5)
        _write(folder, "current", [1, 1, 0, 0], 0.6)
        _write(folder, "x", x[s], 0.7)
        for name in ("x", "current") if s == 0 else ("x",):
            (folder / f"control_{name}").mkdir()
            (folder / f"control_{name}" / "dev.json").write_text(json.dumps({"match": ctrl[s], "steps": 96}))
        (folder / "control_x@lr0.0001").mkdir()
        (folder / "control_x@lr0.0001" / "dev.json").write_text(json.dumps({"match": [1, 1, 1, 1], "steps": 96}))
    summary = load_script("sweep_dag_dev").summarise(tmp_path, [0, 1], ["current", "x"])
    assert summary["variants"]["current"]["control"] is None
    c = summary["variants"]["x"]["control"]
    assert c["dev_all_match"] == [0.5, 0.75] and c["steps"] == [96, 96]
    assert c["variant_vs_control"]["mean"] == pytest.approx(0.25) and c["variant_vs_control"]["k"] == 2
    assert c["vs_sip"] == [0.25, 0.5]
    probe = summary["variants"]["x"]["control_lr_probes"]["lr0.0001"]
    assert probe["vs_sip"] == [0.75, 0.75] and probe["variant_vs_control"]["mean"] == pytest.approx(-0.125)
    assert summary["variants"]["current"]["control_lr_probes"] == {}
