import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from laviplan.config import ConfigError
from laviplan.rewards import (
    format_reward,
    get_reward,
    make_format_reward,
    make_planning_reward,
    parse_trajectory,
    planning_reward,
)
from laviplan.rewards.config import RewardSpec, build_rewards


def wrap(points, think="ok"):
    return f"<think>{think}</think><answer>{json.dumps(points)}</answer>"


GT20 = [[float(i), float(100 - 5 * i)] for i in range(20)]


# ----------------------------------------------------------------- parse_trajectory


def test_parse_json_and_tuple_styles():
    assert parse_trajectory("<answer>[[1, 2], [3, 4]]</answer>").tolist() == [[1, 2], [3, 4]]
    assert parse_trajectory("<answer> [ (1.5,-2) ,(3e2, 0.5) ] </answer>").tolist() == [[1.5, -2], [300, 0.5]]
    out = parse_trajectory("<answer>[[1, 2]]</answer>")
    assert out.shape == (1, 2) and out.dtype == np.float64


@pytest.mark.parametrize(
    "text",
    [
        "no tags at all",
        "<answer></answer>",
        "<answer>[]</answer>",
        "<answer>[[1, 2], [3]]</answer>",  # ragged
        "<answer>[[1, 2, 3]]</answer>",
        "<answer>[[1, 'a']]</answer>",
        '<answer>[["1", "2"]]</answer>',
        "<answer>[[NaN, 1]]</answer>",
        "<answer>[[1e309, 1]]</answer>",  # overflows to inf
        "<answer>[[inf, 1]]</answer>",
        "<answer>[[1, 2]]</answer><answer>[[3, 4]]</answer>",  # several blocks
        "<answer>[[1, 2]]",  # unterminated
        "<answer>[[[1, 2]]]</answer>",
        "<answer>[[1, 2],]</answer>",
    ],
)
def test_parse_rejects(text):
    assert parse_trajectory(text) is None


def test_parse_chat_message_completion():
    msg = [{"role": "assistant", "content": "<answer>[[1, 2]]</answer>"}]
    assert parse_trajectory(msg).tolist() == [[1, 2]]
    parts = [{"role": "assistant", "content": [{"type": "text", "text": "<answer>[[5, 6]]</answer>"}]}]
    assert parse_trajectory(parts).tolist() == [[5, 6]]


# ----------------------------------------------------------------- format_reward


def test_format_reward_exact():
    assert format_reward([wrap(GT20)]) == [1.0]
    assert format_reward(["  \n" + wrap(GT20) + "\n "]) == [1.0]


@pytest.mark.parametrize(
    "text",
    [
        wrap(GT20[:19]),
        wrap(GT20 + [[1.0, 1.0]]),
        f"<answer>{json.dumps(GT20)}</answer>",  # no think
        "prefix " + wrap(GT20),
        wrap(GT20) + " suffix",
        wrap(GT20) + "<answer>[[1, 2]]</answer>",
        f"<think>a<think>b</think></think><answer>{json.dumps(GT20)}</answer>",
        f"<think>a<answer>x</answer></think><answer>{json.dumps(GT20)}</answer>",
        "<think>ok</think><answer>[" + ", ".join(f"({x}, {y})" for x, y in GT20) + "]</answer>",
        wrap(GT20).replace("[0.0, 100.0]", '[0.0, "100"]'),
        wrap(GT20).replace("[0.0, 100.0]", "[0.0, 1e309]"),
        "<think>ok</think><answer></answer>",
        "",
    ],
)
def test_format_reward_rejects_near_misses(text):
    assert format_reward([text]) == [0.0]


def test_format_reward_num_points_comes_from_the_factory_only():
    assert make_format_reward(num_points=19)([wrap(GT20[:19])]) == [1.0]
    # a dataset column called num_points (trl passes it as a list) changes nothing
    assert format_reward([wrap(GT20)], num_points=[20]) == [1.0]
    assert format_reward([wrap(GT20[:2])], num_points=2) == [0.0]


# ----------------------------------------------------------------- planning_reward


def test_planning_reward_hand_computed():
    gt = [[0, 0], [0, 10]]
    # errors (5, 0): ADE 2.5, FDE 0 -> -log(3.5)
    r = planning_reward([wrap([[3, 4], [0, 10]])], trajectory=[gt])
    assert r[0] == pytest.approx(-math.log(3.5))
    # errors (0, 10): ADE 5, FDE 10 -> -log 6 - log 11
    r = planning_reward([wrap([[0, 0], [6, 18]])], trajectory=[gt])
    assert r[0] == pytest.approx(-math.log(6) - math.log(11))
    assert planning_reward([wrap(gt)], trajectory=[gt]) == [0.0]


def test_planning_reward_floor_is_image_diagonal():
    gt = [[0, 0], [0, 10]]
    bad = ["garbage", wrap([[0, 0]]), "<answer>[[nan, 1], [1, 1]]</answer>", None, 12]
    r = planning_reward(bad, trajectory=[gt] * 5, width=[30] * 5, height=[40] * 5)
    assert r == pytest.approx([-2 * math.log(51)] * 5)
    # without a size: 1920x1080 diagonal
    r = planning_reward(["garbage"], trajectory=[gt])
    assert r[0] == pytest.approx(-2 * math.log1p(math.hypot(1920, 1080)))


def test_planning_floor_never_beats_in_image_prediction():
    rng = np.random.default_rng(0)
    w, h = 320, 192
    for _ in range(200):
        gt = rng.uniform([0, 0], [w, h], size=(20, 2))
        pred = rng.uniform([0, 0], [w, h], size=(20, 2))
        good, bad = planning_reward(
            [wrap(pred.tolist()), "nope"], trajectory=[gt.tolist()] * 2, width=[w] * 2, height=[h] * 2
        )
        assert good >= bad


def test_planning_reward_pct_units():
    f = make_planning_reward(units="pct")
    # dx/W = dy/H = 0.1 -> 100 * sqrt(0.02) = 14.142 for ADE and FDE
    r = f([wrap([[10, 20]])], trajectory=[[[0, 0]]], width=[100], height=[200])
    assert r[0] == pytest.approx(-2 * math.log1p(100 * math.sqrt(0.02)))
    assert f(["x"], trajectory=[[[0, 0]]], width=[100], height=[200])[0] == pytest.approx(
        -2 * math.log1p(100 * math.sqrt(2))
    )


def test_planning_reward_missing_ground_truth_is_none_and_kwargs_ignored():
    r = planning_reward([wrap([[1, 1]]), wrap([[1, 1]])], trajectory=[None, [[1, 1]]], prompts=["a", "b"],
                        completion_ids=[[1], [2]], trainer_state=None, id=["x", "y"])
    assert r == [None, 0.0]


def test_planning_reward_num_points_enforced():
    f = make_planning_reward(num_points=20)
    r = f([wrap([[0, 0]])], trajectory=[[[0, 0]]], width=[3], height=[4])
    assert r[0] == pytest.approx(-2 * math.log(6))


def test_planning_reward_trl_chat_convention():
    comps = [[{"role": "assistant", "content": wrap([[3, 4]])}]]
    assert planning_reward(prompts=[[{"role": "user", "content": "x"}]], completions=comps,
                           completion_ids=[[0]], trajectory=[[[0, 0]]])[0] == pytest.approx(-2 * math.log(6))


# ----------------------------------------------------------------- registry


def test_registry_and_dotted_path():
    f = get_reward("planning", units="px")
    assert f.__name__ == "planning_reward"
    g = get_reward("laviplan.rewards.trajectory.make_format_reward", num_points=1)
    assert g([wrap([[1, 2]])]) == [1.0]
    h = get_reward("laviplan.rewards:format_reward")
    assert h([wrap(GT20)]) == [1.0]
    with pytest.raises(KeyError, match="did you mean 'planning'"):
        get_reward("planing")
    with pytest.raises(KeyError, match="cannot import"):
        get_reward("no.such.module.fn")


def test_build_rewards_errors_name_the_key():
    funcs, weights = build_rewards([RewardSpec(name="format"), RewardSpec(name="planning", weight=2)])
    assert weights == [1.0, 2.0] and len(funcs) == 2
    with pytest.raises(ConfigError, match=r"rewards\[1\]\.name"):
        build_rewards([RewardSpec(name="format"), RewardSpec(name="nope")])
    with pytest.raises(ConfigError, match=r"rewards\[0\]\.params"):
        build_rewards([RewardSpec(name="format", params={"bogus": 1})])


# ----------------------------------------------------------------- property tests

near_miss = st.sampled_from(
    ["<think>", "</think>", "<answer>", "</answer>", "[", "]", "(", ")", ",", " ", "1", "-2.5",
     "1e309", "nan", '"a"', "[[1, 2]]", "<answer>[[1, 2]]</answer>"]
)


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(), st.lists(near_miss, max_size=40).map("".join)))
def test_rewards_never_raise_and_are_finite(text):
    gt = [[0.0, 0.0]] * 20
    for t in (text, [{"role": "assistant", "content": text}]):
        f = format_reward([t])[0]
        p = planning_reward([t], trajectory=[gt], width=[320], height=[192])[0]
        assert f in (0.0, 1.0)
        assert math.isfinite(p) and p <= 0.0
        out = parse_trajectory(t)
        assert out is None or (out.ndim == 2 and out.shape[1] == 2 and np.isfinite(out).all())


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6)), min_size=1, max_size=25))
def test_parse_roundtrip(points):
    text = wrap([list(p) for p in points])
    out = parse_trajectory(text)
    assert out is not None and np.allclose(out, np.array(points))
    assert make_format_reward(num_points=len(points))([text]) == [1.0]
