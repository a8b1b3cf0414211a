"""Comparisons on common ground: models that parse different samples are scored on the same ones."""

from pathlib import Path

import numpy as np
import pytest

from laviplan.data.roadwork import RoadworkSample
from laviplan.eval.compare import compare_on_common_ground, format_comparison_table


def _gt(sid, hard):
    x_far = 80.0 if hard else 50.0  # std(x/W) of a 2-point path: 0.15 (hard) or 0 (easy)
    return RoadworkSample(sid, Path("x.jpg"), 100, 100, np.array([[50.0, 99.0], [x_far, 10.0]]))


def _shifted(sample, dx):
    return sample.trajectory + np.array([dx, 0.0])


@pytest.fixture
def case():
    samples = [_gt("e1", False), _gt("e2", False), _gt("e3", False), _gt("h1", True), _gt("h2", True)]
    by = {s.id: s for s in samples}
    preds = {
        # A parses everything but is 4 px off on e3 and h2, the samples B fails on
        "A": {"e1": _shifted(by["e1"], 1), "e2": _shifted(by["e2"], 1), "e3": _shifted(by["e3"], 4),
              "h1": _shifted(by["h1"], 2), "h2": _shifted(by["h2"], 4)},
        # B parses only e1, e2, h1 (e3 unparsed, h2 missing): on its own answers it looks better than A
        "B": {"e1": _shifted(by["e1"], 1), "e2": _shifted(by["e2"], 1), "e3": None, "h1": _shifted(by["h1"], 2)},
        # C has a wrong point count on e2 (unparsed)
        "C": {"e1": _shifted(by["e1"], 3), "e2": np.zeros((3, 2)), "e3": _shifted(by["e3"], 3),
              "h1": _shifted(by["h1"], 3), "h2": _shifted(by["h2"], 3)},
    }
    return samples, preds


def test_every_model_is_scored_on_the_samples_all_parsed(case):
    samples, preds = case
    res = compare_on_common_ground(samples, preds, num_points=2)
    assert res["n"] == 5 and res["common_ids"] == ["e1", "h1"] and res["n_common"] == 2
    assert res["common"] == {"all": 2, "easy": 1, "hard": 1}
    a, b, c = (res["models"][k] for k in "ABC")
    # the same samples for every model: A's 4 px misses on e3 / h2 are not in its means
    assert a["easy"]["ade_px"] == b["easy"]["ade_px"] == 1.0 and a["hard"]["ade_px"] == b["hard"]["ade_px"] == 2.0
    assert c["easy"]["ade_px"] == c["hard"]["ade_px"] == 3.0
    assert a["all"]["n"] == b["all"]["n"] == c["all"]["n"] == 2
    # ... and each model's own parse rate beside it, over every sample (a missing one is unparsed)
    assert a["all"]["parse_rate"] == 1.0 and b["all"]["parse_rate"] == pytest.approx(3 / 5)
    assert b["easy"]["parse_rate"] == pytest.approx(2 / 3) and b["hard"]["parse_rate"] == 0.5
    assert c["easy"]["n_parsed"] == 2 and c["easy"]["n_total"] == 3
    assert a["easy"]["ade_pct"] == pytest.approx(1.0)  # 1 px of a 100 px image, in %


def test_own_means_differ_which_is_why_the_table_does_not_use_them(case):
    from laviplan.eval.roadwork import score_predictions

    samples, preds = case
    own_a = score_predictions(samples, preds["A"], num_points=2)
    own_b = score_predictions(samples, {s.id: preds["B"].get(s.id) for s in samples}, num_points=2)
    assert own_a["easy"]["ade_px"] == 2.0 and own_b["easy"]["ade_px"] == 1.0  # B "wins" on its own subset
    common = compare_on_common_ground(samples, preds, num_points=2)["models"]
    assert common["A"]["easy"]["ade_px"] == common["B"]["easy"]["ade_px"]  # a tie on common ground


def test_no_common_sample_gives_none_and_the_table_says_so(case):
    samples, preds = case
    preds = {**preds, "D": {s.id: None for s in samples}}
    res = compare_on_common_ground(samples, preds, num_points=2)
    assert res["n_common"] == 0 and res["models"]["A"]["easy"]["ade_pct"] is None
    assert "over the 0 of 5 samples" in format_comparison_table(res)
    with pytest.raises(ValueError, match="no models"):
        compare_on_common_ground(samples, {})


def test_table_states_the_common_ground(case):
    samples, preds = case
    res = compare_on_common_ground(samples, preds, num_points=2)
    text = format_comparison_table(res, {"A": "model A", "B": "model B"}, {"A": {"note": "x"}, "B": {"note": "y"}})
    lines = text.splitlines()
    assert lines[0].startswith("| Method | ADE% Easy | ADE% Hard | FDE% Easy | FDE% Hard | parse rate") and "note" in lines[0]
    assert lines[2].startswith("| model A | 1.00 | 2.00 |") and "100.0% / 100.0% / 100.0%" in lines[2]
    assert "60.0% / 66.7% / 50.0%" in lines[3] and lines[3].endswith("| y |")
    assert "over the 2 of 5 samples that every model above parsed (1 easy, 1 hard)" in text


def test_demo_table_is_on_common_ground(case):
    """The demo's table with hand-built predictions: the three arms on the same samples, parse rates,
    and the measured steps / samples of the two arms that start from the SFT model."""
    from laviplan.pipeline.laviplan import _table

    samples, preds = case
    named = {"sft": preds["A"], "sft_same_samples": preds["B"], "rft": preds["C"]}
    common = compare_on_common_ground(samples, named, num_points=2)
    results = {k: {**common["models"][k], "consistency": 0.5, "distinct_reasonings": 3} for k in named}
    arms = {"sft_same_samples": {"steps": 40, "samples_seen": 80},
            "rft": {"steps": 40, "samples_seen": 80, "completions": 320}, "equal": True}
    text = _table(common, results, 80, arms)
    assert "| SFT | 1.00 | 2.00 |" in text and "| SFT + RFT (80 prompt visits) | 3.00 | 3.00 |" in text
    assert "over the 2 of 5 samples that every model above parsed" in text
    assert "40 / 40 optimiser steps and 80 / 80 samples seen" in text and "| 50.0% |" in text
