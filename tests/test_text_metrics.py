"""Reasoning-action consistency and hazard-mention recall: hand-computed cases."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from laviplan.metrics.text import (
    MANEUVERS,
    consistency_rate,
    ground_truth_hazards,
    hazard_recall,
    hazard_recall_rate,
    is_consistent,
    maneuver_consistency,
    parse_maneuver,
    trajectory_maneuver,
)


@pytest.mark.parametrize(
    "text, label",
    [
        ("The right lane is blocked by cones, so I shift to the left lane.", "left"),
        ("Steer slightly right to pass the barrier.", "right"),
        ("Workers ahead; veer left around them.", "left"),
        ("Cones on the left. Keep the lane.", "keep"),
        ("Stay in the current lane and continue straight.", "keep"),
        ("The road is clear, go straight ahead.", "keep"),
        ("A flagger is stopping traffic: slow down and stop.", "stop"),
        ("Reduce speed near the workers.", "stop"),
        ("Don't steer right; merge left instead.", "left"),  # the negated match is skipped
        ("Shift left first, then move back to the right.", "right"),  # the last lateral match wins
        ("There is no need to slow down; keep the lane.", "keep"),
        ("The left lane is closed and the right lane is open.", None),  # hazard only, no manoeuvre
        ("", None),
    ],
)
def test_parse_maneuver(text, label):
    assert parse_maneuver(f"<think>{text}</think><answer>[[1, 2]]</answer>") == label


def test_think_text_sources():
    from laviplan.answers import think_text

    assert think_text([{"role": "assistant", "content": "<think>a</think><answer>x</answer>"}]) == "a"
    assert think_text("shift left <answer>[[1, 2]]</answer>") == "shift left"
    assert parse_maneuver("shift left <answer>[[1, 2]]</answer>") == "left"


def test_trajectory_maneuver_thresholds():
    # 200 x 100 image: the 5 % lateral threshold is 10 px, the 10 % stop length is 10 px.
    near = [100.0, 95.0]
    assert trajectory_maneuver([near, [109.0, 5.0]], 200, 100) == "keep"  # dx = 4.5 %
    assert trajectory_maneuver([near, [110.0, 5.0]], 200, 100) == "right"  # dx = 5 % exactly
    assert trajectory_maneuver([near, [90.0, 5.0]], 200, 100) == "left"
    assert trajectory_maneuver([[110.0, 5.0], near], 200, 100) == "right"  # point order does not matter
    assert trajectory_maneuver([near, [100.0, 86.0]], 200, 100) == "stop"  # arc length 9 px < 10 px
    assert trajectory_maneuver([near, [100.0, 85.0]], 200, 100) == "keep"  # 10 px is not a stop
    assert trajectory_maneuver([near, [130.0, 5.0]], 200, 100, lateral_pct=20.0) == "keep"  # 15 % < 20 %
    assert trajectory_maneuver([near], 200, 100) is None
    assert trajectory_maneuver([near, [float("nan"), 1.0]], 200, 100) is None
    assert trajectory_maneuver([near, [1.0, 1.0]], 0, 100) is None


def test_consistency_table():
    assert [is_consistent("left", d) for d in MANEUVERS] == [False, True, False, False]
    assert [is_consistent("right", d) for d in MANEUVERS] == [False, False, True, False]
    assert [is_consistent("keep", d) for d in MANEUVERS] == [True, False, False, True]
    assert [is_consistent("stop", d) for d in MANEUVERS] == [True, False, False, True]


def test_misaligned_completion_is_inconsistent():
    # The paper's failure mode: the text names the blocked lane and a left shift, the path goes right.
    c = "<think>Right lane blocked by cones, shift left.</think>"
    assert maneuver_consistency(c, [[160, 190], [200, 10]], width=320, height=192) is False
    assert maneuver_consistency(c, [[160, 190], [100, 10]], width=320, height=192) is True
    assert maneuver_consistency("<think>hmm</think>", [[160, 190], [100, 10]], 320, 192) is None


def test_consistency_rate_counts():
    ok = "<think>move left</think><answer>[[100, 90], [50, 10]]</answer>"  # dx = -25 %
    bad = "<think>stay in lane</think><answer>[[100, 90], [150, 10]]</answer>"  # dx = +25 %
    unparsed = "<think>move left</think><answer>oops</answer>"
    silent = "<think>nice day</think><answer>[[100, 90], [100, 10]]</answer>"
    out = consistency_rate([ok, ok, bad, unparsed, silent], 200, 100)
    assert out == {"rate": round(2 / 3, 4), "scored": 3, "stated_rate": 0.8, "n": 5}
    assert consistency_rate([silent], [200], [100])["rate"] is None


def test_hazard_recall_hand_computed():
    objects = [{"category_id": "Cone"}, {"category_id": "Work Vehicle"}, {"category_id": "Cone"}]
    assert ground_truth_hazards("No Description", objects) == {"cone", "vehicle"}
    assert ground_truth_hazards("Workers near a barricade", None) == {"worker", "barrier"}
    # Ground truth {cone, vehicle, worker}; the reasoning names cones and a truck: 2 / 3.
    c = "<think>Orange cones and a truck on the right, keep the lane.</think>"
    assert hazard_recall(c, "a worker", objects) == pytest.approx(2 / 3)
    assert hazard_recall(c, "No Description", []) is None
    rate = hazard_recall_rate([c, "<think>clear road</think>", c], ["a worker", "cones", None], [objects, None, []])
    # record 1: 2 of 3; record 2: 0 of 1; record 3: no ground truth (skipped)
    assert rate == {"recall": 0.5, "macro": round((2 / 3 + 0) / 2, 4), "scored": 2}


@given(st.text(max_size=300))
def test_parser_never_raises(text):
    assert parse_maneuver(text) in (*MANEUVERS, None)
    assert parse_maneuver(f"<think>{text}</think>") in (*MANEUVERS, None)


def test_consistency_reward_from_registry():
    from laviplan.rewards import get_reward

    r = get_reward("consistency", unscored=None)
    assert r.__name__ == "consistency_reward"
    c = [
        "<think>shift right</think><answer>[[100, 190], [150, 10]]</answer>",  # +25 %: consistent
        "<think>shift right</think><answer>[[100, 190], [100, 10]]</answer>",  # keep: inconsistent
        "<think>shift right</think><answer>garbage</answer>",  # unscored
        [{"role": "assistant", "content": "<think>keep lane</think><answer>[[100, 190], [101, 10]]</answer>"}],
        "<think>shift right</think><answer>[[100, 190], [150, 10]]</answer>",  # unknown size
    ]
    out = r(c, width=[200, 200, 200, 200, None], height=[200, 200, 200, 200, 200], trajectory=[[[0, 0]]] * 5)
    assert out == [1.0, 0.0, None, 1.0, None]
    assert get_reward("consistency")(c[2:3], width=200, height=200) == [0.0]


def test_named_curve_allows_its_direction():
    from laviplan.metrics.text import parse_curve

    c = "<think>Cones on the right shoulder and the road curves left; keep our lane and follow the curve left.</think>"
    assert parse_maneuver(c) == "keep" and parse_curve(c) == "left"
    left_path = [[160, 190], [100, 10]]  # dx = -60 px = -18.75 % of 320
    assert maneuver_consistency(c, left_path, 320, 192) is True
    assert maneuver_consistency(c, [[160, 190], [220, 10]], 320, 192) is False  # drives right
    assert is_consistent("right", "left", curve="left") and not is_consistent("right", "left")


def test_eval_roadwork_reports_consistency_and_hazard_recall(tmp_path):
    import json

    import numpy as np
    from PIL import Image
    from typer.testing import CliRunner

    from laviplan.cli import app

    (tmp_path / "images").mkdir()
    recs, preds = [], []
    # f0: straight GT (easy); f1: shift-left GT (hard). 160 x 96 images, 5 % lateral = 8 px.
    for i, (dx, desc) in enumerate([(0, "Cones on the right shoulder; keep our lane."),
                                    (-60, "Drums close the right lane ahead; shift left.")]):
        Image.new("RGB", (160, 96), (80, 80, 80)).save(tmp_path / "images" / f"f{i}.jpg")
        pts = [[80 + dx * t, 95 - 60 * t] for t in np.linspace(0, 1, 20)]
        recs.append({"id": f"f{i}", "image": f"images/f{i}.jpg", "description": desc,
                     "objects": [{"category_id": "Cone"}], "trajectory": [{"x": x, "y": y} for x, y in pts]})
        answer = json.dumps([[round(x, 1), round(y, 1)] for x, y in pts])
        # f0 states "keep" and drives straight (consistent); f1 states "shift left" and drives
        # its own straight answer (inconsistent), naming drums only.
        think = ["cones on the right, keep the lane", "drums ahead, shift left"][i]
        if i == 1:
            answer = json.dumps([[80, 95 - 3 * k] for k in range(20)])
        preds.append({"id": f"f{i}", "completion": f"<think>{think}</think><answer>{answer}</answer>"})
    ann = tmp_path / "annotations" / "trajectories_val_equidistant.json"
    ann.parent.mkdir()
    ann.write_text(json.dumps(recs))
    pred_file = tmp_path / "p.jsonl"
    pred_file.write_text("".join(json.dumps(p) + "\n" for p in preds))
    out = tmp_path / "eval"
    res = CliRunner().invoke(app, ["eval", "roadwork", "--data", str(ann), "--predictions", str(pred_file),
                                   "--output", str(out)])
    assert res.exit_code == 0, res.output
    assert "reasoning-action consistency 50.0%" in res.output
    assert "BERTScore / NLI skipped" in res.output  # no model folders given
    r = json.loads((out / "metrics.json").read_text())["reasoning"]
    assert r["all"]["consistency"] == {"rate": 0.5, "scored": 2, "stated_rate": 1.0, "n": 2}
    assert r["easy"]["consistency"]["rate"] == 1.0 and r["hard"]["consistency"]["rate"] == 0.0
    # GT hazards: f0 {cone}; f1 {drum, closure, cone}. Named: f0 {cone}; f1 {drum}. Micro 2 / 4.
    assert r["all"]["hazard_recall"]["recall"] == 0.5


def test_model_based_text_metrics_with_tiny_offline_models(tmp_path):
    """BERTScore and NLI from local folders (tiny random BERTs): identical texts score F1 = 1."""
    pytest.importorskip("transformers")
    from transformers import BertConfig, BertForSequenceClassification, BertModel

    from laviplan.eval.text_models import SKIPPED, bertscore_f1, nli_entailment, reasoning_model_metrics
    from laviplan.models.tiny_vlm import build_tokenizer

    tok = build_tokenizer()
    tok.padding_side = "right"
    cfg = dict(vocab_size=len(tok), hidden_size=32, num_hidden_layers=1, num_attention_heads=2,
               intermediate_size=64, pad_token_id=tok.pad_token_id)
    BertModel(BertConfig(**cfg)).save_pretrained(tmp_path / "enc")
    tok.save_pretrained(tmp_path / "enc")
    nli = BertForSequenceClassification(BertConfig(**cfg, num_labels=3, id2label={0: "entailment", 1: "neutral",
                                                                                 2: "contradiction"}))
    nli.save_pretrained(tmp_path / "nli")
    tok.save_pretrained(tmp_path / "nli")

    f1 = bertscore_f1(["cones on the right", "cones on the right"], ["cones on the right", "a worker left"],
                      str(tmp_path / "enc"))
    assert f1[0] == pytest.approx(1.0, abs=1e-5) and f1[1] < f1[0]
    res = nli_entailment(["cones ahead"], ["cones ahead"], str(tmp_path / "nli"))
    assert isinstance(res[0][0], bool) and 0.0 <= res[0][1] <= 1.0

    from pathlib import Path

    import numpy as np

    from laviplan.data.roadwork import RoadworkSample

    s = [RoadworkSample("a", Path("a.jpg"), 10, 10, np.zeros((2, 2)), description="Cones ahead; keep our lane."),
         RoadworkSample("b", Path("b.jpg"), 10, 10, np.zeros((2, 2)), description=None)]
    comps = {"a": "<think>Cones ahead; keep our lane.</think>", "b": "<think>x</think>"}
    assert reasoning_model_metrics(s, comps) == {"skipped": SKIPPED}
    m = reasoning_model_metrics(s, comps, str(tmp_path / "enc"), str(tmp_path / "nli"))
    assert m["n"] == 1 and m["bertscore_f1"] == pytest.approx(1.0, abs=1e-5) and 0 <= m["entailment_rate"] <= 1
