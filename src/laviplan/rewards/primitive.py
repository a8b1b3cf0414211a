"""Rewards for the motion advisor (Driving with Advice, DAG stage).

Completions look like ``<think>...</think><answer><Left, Acc></answer>``; the ground truth is the
``primitive`` dataset column (text such as ``"<Left, Acc>"``, or an :class:`~laviplan.actions.Action`).

- :func:`binary_alignment_reward` (BAR): ``1[a == a*]``, direction AND speed must match.
- :func:`regex_reward`: the paper's weaker baseline, 0.5 per matching component.
- :func:`advice_format_reward`: 1 iff one think block then one answer block holding exactly one
  valid primitive.

Rows without a ground-truth primitive get None (trl: "does not apply"). Never raises.

>>> c = ["<think>lead car braking</think><answer><Straight, Dec></answer>",
...      "<think>clear</think><answer><Straight, Acc></answer>",
...      "drive"]
>>> binary_alignment_reward(c, primitive=["<Straight, Dec>"] * 3)
[1.0, 0.0, 0.0]
>>> regex_reward(c, primitive=["<Straight, Dec>"] * 3)
[1.0, 0.5, 0.0]
>>> advice_format_reward(c)
[1.0, 1.0, 0.0]
"""

from __future__ import annotations

import re
from typing import Any

from laviplan.actions import Action, parse_action
from laviplan.answers import completion_text, predicted_action, split_think_answer
from laviplan.rewards.columns import column_at

__all__ = [
    "binary_alignment_reward",
    "regex_reward",
    "advice_format_reward",
    "make_binary_alignment_reward",
    "make_regex_reward",
    "make_advice_format_reward",
    "predicted_action",
]

_ONE_ACTION = re.compile(r"\s*<[^<>]*>\s*")


def _target(value: Any) -> Action | None:
    if isinstance(value, Action):
        return value
    return parse_action(value) if isinstance(value, str) else None


def _scores(completions, primitive, score) -> list[float | None]:
    out: list[float | None] = []
    for i, c in enumerate(completions):
        target = _target(column_at(primitive, i))
        if target is None:
            out.append(None)
            continue
        pred = predicted_action(c)
        out.append(0.0 if pred is None else score(pred, target))
    return out


def make_binary_alignment_reward():
    """BAR: 1.0 iff the answer's primitive equals the ``primitive`` column on both parts."""

    def binary_alignment_reward(completions, primitive=None, **kwargs) -> list[float | None]:
        return _scores(completions, primitive, lambda p, t: float(p == t))

    return binary_alignment_reward


def make_regex_reward(component_weight: float = 0.5):
    """Partial credit: ``component_weight`` for the direction plus the same for the speed."""

    def regex_reward(completions, primitive=None, **kwargs) -> list[float | None]:
        return _scores(
            completions,
            primitive,
            lambda p, t: component_weight * ((p.direction == t.direction) + (p.speed == t.speed)),
        )

    return regex_reward


def make_advice_format_reward():
    """1.0 iff ``<think>..</think><answer><Direction, Speed></answer>`` with one valid primitive."""

    def advice_format_reward(completions, **kwargs) -> list[float]:
        out = []
        for c in completions:
            blocks = split_think_answer(completion_text(c))
            ok = (
                blocks is not None
                and _ONE_ACTION.fullmatch(blocks[1]) is not None
                and parse_action(blocks[1]) is not None
            )
            out.append(1.0 if ok else 0.0)
        return out

    return advice_format_reward


binary_alignment_reward = make_binary_alignment_reward()
regex_reward = make_regex_reward()
advice_format_reward = make_advice_format_reward()
