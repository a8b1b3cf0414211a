"""Rewards read dataset columns of any type trl can deliver, parameters only from factories, and
misconfiguration is loud at the first step."""

import logging
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from laviplan.actions import ALL_ACTIONS, format_action
from laviplan.config import ConfigError
from laviplan.rewards import (
    advice_format_reward,
    binary_alignment_reward,
    consistency_reward,
    format_reward,
    planning_reward,
    regex_reward,
)
from laviplan.rewards.config import RewardSpec, check_reward_columns
from laviplan.rewards.diffusion import smoothness_reward, trajectory_jerk
from laviplan.train.monitoring import reward_health

CURVE = [[100, 190], [95, 150], [85, 100], [70, 40]]


def _completion(shift: int, text: str) -> str:
    pts = ", ".join(f"[{x + shift}, {y}]" for x, y in CURVE)
    return f"<think>{text}</think><answer>[{pts}]</answer>"


def forms(column, as_array_ok=True):
    """The same column as trl may deliver it: list, tuple, numpy array, and numpy scalar cells."""
    out = [list(column), tuple(column)]
    if as_array_ok:
        out.append(np.asarray(column))
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in column):
        out.append([np.int64(v) if float(v).is_integer() else np.float64(v) for v in column])
    return out


rows = st.lists(
    st.tuples(
        st.integers(-40, 40),                                   # answer shift in px
        st.sampled_from(["shift left", "keep the lane", "nothing"]),
        st.integers(120, 400),                                  # width
        st.integers(120, 300),                                  # height
        st.sampled_from(ALL_ACTIONS),                           # ground-truth primitive
        st.sampled_from(ALL_ACTIONS),                           # predicted primitive
    ),
    min_size=1, max_size=6,
)


@settings(max_examples=40, deadline=None)
@given(rows)
def test_every_reward_reads_every_column_form_identically(batch):
    comps = [_completion(s, t) for s, t, *_ in batch]
    traj = [[[x + 3, y] for x, y in CURVE] for _ in batch]
    widths, heights = [w for _, _, w, *_ in batch], [h for _, _, _, h, *_ in batch]
    prims = [format_action(g) for *_, g, _ in batch]
    advice = [f"<think>x</think><answer>{format_action(p)}</answer>" for *_, p in batch]

    ref_planning = planning_reward(comps, trajectory=traj, width=widths, height=heights)
    ref_consistency = consistency_reward(comps, width=widths, height=heights)
    for t in forms(traj, as_array_ok=True):
        for w, h in zip(forms(widths), forms(heights)):
            assert planning_reward(comps, trajectory=t, width=w, height=h) == ref_planning
            assert consistency_reward(comps, width=w, height=h) == ref_consistency
    ref_bar = binary_alignment_reward(advice, primitive=prims)
    ref_regex = regex_reward(advice, primitive=prims)
    for p in forms(prims):
        assert binary_alignment_reward(advice, primitive=p) == ref_bar
        assert regex_reward(advice, primitive=p) == ref_regex
    assert None not in ref_bar and None not in ref_planning
    # one value for every row (a scalar column) equals that value repeated
    w0, h0, p0 = widths[0], heights[0], prims[0]
    for w in (w0, np.int64(w0), np.array(w0)):
        assert planning_reward(comps, trajectory=traj, width=w, height=h0) == planning_reward(
            comps, trajectory=traj, width=[w0] * len(comps), height=[h0] * len(comps))
    for p in (p0, np.str_(p0)):
        assert binary_alignment_reward(advice, primitive=p) == binary_alignment_reward(advice, primitive=[p0] * len(advice))
    assert format_reward(comps, num_points=[7] * len(comps)) == format_reward(comps)
    assert advice_format_reward(advice, primitive=np.asarray(prims)) == advice_format_reward(advice)


def test_numpy_cells_found_before_were_rejected():
    comp = ["<think>x</think><answer><Left, Acc></answer>"]
    assert binary_alignment_reward(comp, primitive=np.array(["<Left, Acc>"])) == [1.0]
    c = [_completion(-40, "shift left")]
    assert consistency_reward(c, width=[np.int64(200)], height=[np.int64(200)]) == [1.0]


def test_a_column_shadowing_a_parameter_is_an_error_naming_both():
    specs = [RewardSpec(name="format"), RewardSpec(name="planning", params={"units": "pct"})]
    check_reward_columns(specs, ["prompt", "trajectory", "width", "height"])
    with pytest.raises(ConfigError, match=r"rewards\[0\] \(format\): dataset column 'num_points'.*parameter 'num_points'"):
        check_reward_columns(specs, ["prompt", "num_points"])
    with pytest.raises(ConfigError, match=r"rewards\[1\] \(planning\): dataset column 'units'"):
        check_reward_columns(specs, ["units"])


# ----------------------------------------------------------------------------- smoothness


def test_constant_acceleration_is_perfectly_smooth():
    t = np.arange(1, 9) * 0.5
    for v0, a in ((10.0, 2.0), (10.0, -2.5), (0.0, 1.0)):
        x = v0 * t + a * t**2 / 2
        traj = np.stack([x, 0 * t, 0 * t], 1)
        assert smoothness_reward(traj, v0=[v0, 0.0]).tolist() == [0.0]  # the best possible score
        np.testing.assert_allclose(trajectory_jerk(traj, v0=v0), 0.0, atol=1e-9)
    # no v0: jerk from the positions alone, also zero
    np.testing.assert_allclose(trajectory_jerk(np.stack([t**2, 0 * t], 1)), 0.0, atol=1e-9)


def test_smoothness_by_hand():
    # constant 10 m/s from a start speed of 8: a_0 = 2 (10 - 8) / 0.5 = 8 m/s^2, a_1.. = 0, so the
    # first jerk is (0 - 8) / 0.5 = -16 m/s^3 and the other six are 0: mean |j| = 16 / 7
    t = np.arange(1, 9) * 0.5
    traj = np.stack([10 * t, 0 * t, 0 * t], 1)
    j = trajectory_jerk(traj, v0=8.0)[0]
    assert j[:, 0].tolist() == [-16.0, 0, 0, 0, 0, 0, 0] and not j[:, 1].any()
    assert smoothness_reward(traj, v0=[8.0, 0.0])[0] == pytest.approx(-(16 / 7) / 8.37)


# ----------------------------------------------------------------------------- first step


def test_reward_health_by_hand():
    h = reward_health([1.0, 3.0, 2.0, 2.0, None, float("inf")], group_size=2)
    assert h["none_share"] == pytest.approx(1 / 6, abs=1e-4) and h["nonfinite_share"] == pytest.approx(1 / 6, abs=1e-4)
    assert h["group_std"] == pytest.approx((math.sqrt(2) + 0.0) / 2, abs=1e-4)  # third group has < 2 values
    assert h["constant"] == 0.0
    assert reward_health([None, None], 2)["none_share"] == 1.0
    assert reward_health([0.5, 0.5, 0.5, 0.5], 2)["constant"] == 1.0


def test_monitor_warns_at_the_first_step_naming_reward_and_column(caplog):
    from laviplan.train.monitoring import RewardMonitor

    def lane_reward(completions, trajectories=None, **kwargs):
        return [None for _ in completions]

    logged = {}
    mon = RewardMonitor([format_reward, lane_reward], [1.0, 1.0], num_generations=2)
    f, g = mon.wrapped()
    kwargs = {"trajectory": [CURVE] * 4, "width": [200] * 4, "log_metric": logged.__setitem__, "prompts": [""] * 4}
    comps = [_completion(0, "x")] * 4
    with caplog.at_level(logging.INFO, logger="laviplan.train.monitoring"):
        f(completions=comps, **kwargs)
        g(completions=comps, **kwargs)
    text = "\n".join(r.getMessage() for r in caplog.records)
    assert "reward lane_reward returned None for every row" in text
    assert "it reads column 'trajectories', which the batch lacks (did you mean 'trajectory'?)" in text
    assert "reward format_reward is constant" in text  # 4 identical completions: no signal
    assert logged["reward_check/lane_reward/none_share"] == 1.0
    assert logged["reward_check/format_reward/none_share"] == 0.0
    caplog.clear()
    f(completions=comps, **kwargs)
    g(completions=comps, **kwargs)
    assert not [r for r in caplog.records if r.levelname == "WARNING"]  # only the first step is loud
