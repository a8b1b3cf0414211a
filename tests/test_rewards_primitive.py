import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from laviplan.actions import Action, Direction, Speed
from laviplan.rewards import advice_format_reward, binary_alignment_reward, get_reward, regex_reward


def ans(a, think="ok"):
    return f"<think>{think}</think><answer>{a}</answer>"


@pytest.mark.parametrize(
    "completion,bar,rgx,fmt",
    [
        (ans("<Left, Acc>"), 1.0, 1.0, 1.0),
        (ans(" < left ,acc > "), 1.0, 1.0, 1.0),  # case/space tolerant
        (ans("<Left, Keep>"), 0.0, 0.5, 1.0),  # direction only
        (ans("<Right, Acc>"), 0.0, 0.5, 1.0),  # speed only
        (ans("<Right, Stop>"), 0.0, 0.0, 1.0),
        (ans("<LeftChange, Acc>"), 0.0, 0.5, 1.0),
        ("<answer><Left, Acc></answer>", 1.0, 1.0, 0.0),  # no think: aligned but unformatted
        (ans("<Left, Acc> <Right, Stop>"), 0.0, 0.0, 0.0),  # hedging with two primitives scores 0
        (ans("Left, Acc"), 0.0, 0.0, 0.0),
        (ans("<Up, Fast>"), 0.0, 0.0, 0.0),
        ("<think><Left, Acc></think><answer>none</answer>", 0.0, 0.0, 0.0),  # reasoning does not count
        (ans("<Left, Acc>") + ans("<Left, Acc>"), 0.0, 0.0, 0.0),  # two answer blocks
        ("", 0.0, 0.0, 0.0),
        ([{"role": "assistant", "content": ans("<Left, Acc>")}], 1.0, 1.0, 1.0),
    ],
)
def test_hand_computed(completion, bar, rgx, fmt):
    gt = ["<Left, Acc>"]
    assert binary_alignment_reward([completion], primitive=gt) == [bar]
    assert regex_reward([completion], primitive=gt) == [rgx]
    assert advice_format_reward([completion]) == [fmt]


def test_action_column_and_missing_ground_truth():
    c = [ans("<Straight, Stop>")] * 3
    gt = [Action(Direction.STRAIGHT, Speed.STOP), None, "garbage"]
    assert binary_alignment_reward(c, primitive=gt, prompts=None, trainer_state=None) == [1.0, None, None]


def test_registry_names_and_params():
    assert get_reward("binary_alignment").__name__ == "binary_alignment_reward"
    r = get_reward("regex", component_weight=0.25)
    assert r([ans("<Left, Keep>")], primitive=["<Left, Acc>"]) == [0.25]


@settings(max_examples=200, deadline=None)
@given(st.text())
def test_never_raise(text):
    for f in (binary_alignment_reward, regex_reward):
        assert f([text], primitive=["<Left, Acc>"])[0] in (0.0, 0.5, 1.0)
    assert advice_format_reward([text])[0] in (0.0, 1.0)
