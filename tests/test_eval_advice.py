import numpy as np
import pytest

from laviplan.actions import parse_action
from laviplan.eval.advice import draw_confusion, score_advice


def test_hand_made_predictions(tmp_path):
    gold = {"s1": "<Left, Acc>", "s2": "<Left, Acc>", "s3": "<Straight, Stop>", "s4": "<RightChange, Keep>"}
    targets = {k: parse_action(v) for k, v in gold.items()}
    preds = {
        "s1": "<think>clear road, turning left</think><answer><Left, Acc></answer>",  # right
        "s2": "<Left, Keep>",  # direction right, speed wrong
        "s3": "<think>x</think><answer>stop now</answer>",  # unparsed
        "s4": "<RightChange, Keep>",  # right
    }
    m = score_advice(preds, targets)
    assert m["n"] == 4
    assert m["all_match"] == 0.5
    assert m["direction_acc"] == 0.75
    assert m["speed_acc"] == 0.5
    assert m["parse_rate"] == 0.75
    pp = m["per_primitive"]

    assert m["per_direction"]["Left"] == {"precision": 1.0, "recall": 1.0, "support": 2}
    assert m["per_speed"]["Acc"] == {"precision": 1.0, "recall": 0.5, "support": 2}
    assert m["per_speed"]["Keep"]["precision"] == 0.5
    assert len(pp) == 20
    conf = np.array(m["confusion"])
    assert conf.shape == (20, 21) and conf.sum() == 4 and conf[:, 20].sum() == 1
    out = tmp_path / "c.png"
    draw_confusion(conf, out)
    assert out.stat().st_size > 1000


def test_missing_and_extra_tokens_are_named():
    t = {"a": parse_action("<Left, Acc>")}
    with pytest.raises(ValueError, match="no prediction for 1 scene.*a"):
        score_advice({}, t)
    with pytest.raises(ValueError, match="unknown scene token.*zz"):
        score_advice({"a": "<Left, Acc>", "zz": "<Left, Acc>"}, t)
