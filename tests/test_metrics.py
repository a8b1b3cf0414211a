import numpy as np
import pytest

from laviplan.metrics import ade, ade_pct, fde, fde_pct, is_hard, lateral_std, point_errors


def test_ade_fde_hand_computed():
    gt = np.array([[0, 0], [0, 10], [0, 20]], float)
    pred = np.array([[3, 4], [0, 10], [6, 28]], float)  # errors 5, 0, 10
    assert ade(pred, gt) == pytest.approx(5.0)
    assert fde(pred, gt) == pytest.approx(10.0)
    assert point_errors(pred, gt).tolist() == [5.0, 0.0, 10.0]


def test_batched():
    gt = np.zeros((2, 2, 2))
    pred = np.array([[[3, 4], [3, 4]], [[0, 0], [6, 8]]], float)
    assert ade(pred, gt).tolist() == [5.0, 5.0]
    assert fde(pred, gt).tolist() == [5.0, 10.0]


def test_pct_per_axis():
    gt = np.zeros((1, 2))
    pred = np.array([[32.0, 0.0]])  # 10 % of a 320 width
    assert ade_pct(pred, gt, 320, 192) == pytest.approx(10.0)
    pred = np.array([[32.0, 19.2]])  # 10 % on both axes -> 14.142 %
    assert fde_pct(pred, gt, 320, 192) == pytest.approx(100 * np.sqrt(0.02))
    # batched with per-sample sizes
    p = np.array([[[10.0, 0.0]], [[10.0, 0.0]]])
    out = ade_pct(p, np.zeros_like(p), [100, 200], [50, 50])
    assert out.tolist() == pytest.approx([10.0, 5.0])


def test_shape_mismatch_is_clear():
    with pytest.raises(ValueError, match="shape"):
        ade(np.zeros((3, 2)), np.zeros((4, 2)))


def test_easy_hard_rule():
    straight = [[160.0, 190.0 - 9 * i] for i in range(20)]
    curve = [[160.0 + 0.5 * i * i, 190.0 - 9 * i] for i in range(20)]
    assert lateral_std(straight, 320) == 0.0
    assert is_hard(straight, 320) is False
    assert is_hard(curve, 320) is True
    # std(x/W) of curve: hand check against numpy
    x = np.array([p[0] for p in curve]) / 320
    assert lateral_std(curve, 320) == pytest.approx(x.std())
    assert is_hard(curve, 320, threshold=1.0) is False
    assert is_hard(np.array([straight, curve]), [320, 320]).tolist() == [False, True]
