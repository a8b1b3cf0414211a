"""LaViPlan's verifiable rewards: the format reward and the planning reward.

The answer format itself (tags, parsing) lives in :mod:`laviplan.answers`.

All functions follow trl's reward signature: ``f(completions, <dataset columns>, **kwargs)``.
``completions`` are strings or chat-message lists (``[{"role": "assistant", "content": ...}]``);
other columns arrive as keyword arguments and unknown ones are ignored. They never raise on
model output and never return NaN.

>>> c = "<think>lane clear</think><answer>[[10, 100], [10, 50]]</answer>"
>>> parse_trajectory(c).tolist()
[[10.0, 100.0], [10.0, 50.0]]
>>> make_format_reward(num_points=2)([c])
[1.0]
>>> [round(r, 4) for r in planning_reward([c], trajectory=[[[10, 100], [13, 54]]])]
[-3.0445]
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from laviplan.answers import answer_body, completion_text, parse_answer_points, parse_trajectory, split_think_answer
from laviplan.rewards.columns import column_at, positive

__all__ = [
    "completion_text",
    "parse_trajectory",
    "format_reward",
    "planning_reward",
    "make_format_reward",
    "make_planning_reward",
    "DEFAULT_NUM_POINTS",
    "DEFAULT_FLOOR_ERROR_PX",
]

DEFAULT_NUM_POINTS = 20
#: Error used for an unusable answer when the image size is unknown: the diagonal of 1920x1080.
DEFAULT_FLOOR_ERROR_PX = math.hypot(1920.0, 1080.0)

def _format_ok(text: str, num_points: int) -> bool:
    blocks = split_think_answer(text)
    if blocks is None:
        return False
    parsed = parse_answer_points(blocks[1])
    return parsed is not None and parsed[1] and len(parsed[0]) == 2 * num_points


def make_format_reward(num_points: int = DEFAULT_NUM_POINTS) -> Callable[..., list[float]]:
    """A format reward for ``num_points`` points (see :func:`format_reward`)."""

    def format_reward(completions, **kwargs) -> list[float]:
        return [1.0 if _format_ok(completion_text(c), num_points) else 0.0 for c in completions]

    return format_reward


def _ground_truth(value: Any) -> tuple[float, ...] | None:
    """A ground-truth (N, 2) trajectory as a flat tuple, or None if absent or invalid."""
    if value is None:
        return None
    if isinstance(value, np.ndarray):
        value = value.tolist()
    try:
        if not value or not all(len(pair) == 2 for pair in value):
            return None
        flat = tuple(map(float, [v for pair in value for v in pair]))
    except (TypeError, ValueError, OverflowError):
        return None
    if not all(map(math.isfinite, flat)):
        return None
    return flat


def make_planning_reward(
    units: str = "px",
    num_points: int | None = None,
    floor_error: float | None = None,
) -> Callable[..., list[float | None]]:
    """A planning reward ``-log(1 + ADE) - log(1 + FDE)``.

    ``units``: ``"px"`` (distances in the answer's coordinate space, the default) or ``"pct"``
    (per-axis % of resolution, needs ``width`` / ``height`` columns).
    ``num_points``: required point count; None means "as many as the ground truth".
    ``floor_error``: the error used for ADE and FDE when an answer is unusable (missing, malformed,
    wrong point count). None means the image diagonal when ``width`` / ``height`` are known (100 *
    sqrt(2) in pct units), else the 1920x1080 diagonal. With ground truth inside the image, a
    parseable prediction inside the image always scores at least this floor.
    A row whose ground truth is missing gets None (trl: "does not apply").
    """
    if units not in ("px", "pct"):
        raise ValueError(f"units must be 'px' or 'pct', got {units!r}")

    def planning_reward(completions, trajectory=None, width=None, height=None, **kwargs) -> list[float | None]:
        widths, heights = width, height
        out: list[float | None] = []
        for i, completion in enumerate(completions):
            gt = _ground_truth(column_at(trajectory, i))
            if gt is None:
                out.append(None)
                continue
            w, h = column_at(widths, i), column_at(heights, i)
            size_known = positive(w) and positive(h)
            if units == "pct" and not size_known:
                out.append(None)
                continue
            if floor_error is not None:
                floor = float(floor_error)
            elif units == "pct":
                floor = 100.0 * math.sqrt(2.0)
            else:
                floor = math.hypot(w, h) if size_known else DEFAULT_FLOOR_ERROR_PX
            body = answer_body(completion_text(completion))
            parsed = parse_answer_points(body) if body is not None else None
            pred = parsed[0] if parsed is not None else None
            need = 2 * (num_points if num_points is not None else len(gt) // 2)
            if pred is None or len(pred) != need or len(pred) != len(gt):
                a = f = floor
            else:
                sx, sy = (100.0 / w, 100.0 / h) if units == "pct" else (1.0, 1.0)
                errs = [
                    math.hypot((pred[k] - gt[k]) * sx, (pred[k + 1] - gt[k + 1]) * sy)
                    for k in range(0, len(gt), 2)
                ]
                a, f = sum(errs) / len(errs), errs[-1]
                if not (math.isfinite(a) and math.isfinite(f)):
                    a = f = floor
            out.append(0.0 - math.log1p(a) - math.log1p(f))
        return out

    return planning_reward


format_reward = make_format_reward()
format_reward.__doc__ = """1.0 iff the completion is exactly ``<think>...</think><answer>...</answer>``.

Whitespace around the blocks is allowed, nothing else; neither block may contain think/answer
tags; the answer must be a JSON list of exactly 20 finite ``[x, y]`` pairs
(``make_format_reward(num_points)`` or ``params: {num_points: N}`` in a config for another count).
Else 0.0. Dataset columns are ignored: a column called ``num_points`` does not change the count.

>>> one = make_format_reward(num_points=1)
>>> one(["<think>ok</think> <answer>[[1, 2]]</answer>"])
[1.0]
>>> one(["<answer>[[1, 2]]</answer>", "<think>a</think><answer>[(1, 2)]</answer>"])
[0.0, 0.0]
"""

planning_reward = make_planning_reward()
planning_reward.__doc__ = """``-log(1 + ADE) - log(1 + FDE)`` in pixels against the ``trajectory`` column.

An unusable answer (unparseable, or a point count that differs from the ground truth) scores the
floor ``-2 log(1 + D)`` with ``D`` the image diagonal from the ``width`` / ``height`` columns
(1920x1080's diagonal when unknown). Rows without ground truth get None. Never raises, never NaN.

>>> planning_reward(["<answer>[[0, 0], [3, 4]]</answer>"], trajectory=[[[0, 0], [3, 4]]])
[0.0]
>>> [round(r, 4) for r in planning_reward(["no answer"], trajectory=[[[0, 0]]], width=[3], height=[4])]
[-3.5835]
"""

