"""The optional ``consistency`` reward: does the trajectory do what the reasoning says?

It scores each completion's own answer against the manoeuvre its ``<think>`` block states (rules in
:mod:`laviplan.metrics.text`), in the image plane of the row's ``width`` x ``height``. Use it next to
``format`` and ``planning`` to push against the vision-language-action misalignment that the
LaViPlan paper diagnoses::

    rewards:
      - {name: format}
      - {name: planning}
      - {name: consistency, weight: 0.5, params: {lateral_pct: 5.0}}

>>> r = make_consistency_reward()
>>> c = ["<think>cones right, shift left</think><answer>[[100, 190], [60, 10]]</answer>",
...      "<think>cones right, shift left</think><answer>[[100, 190], [160, 10]]</answer>",
...      "<think>nice weather</think><answer>[[100, 190], [100, 10]]</answer>"]
>>> r(c, width=[200] * 3, height=[200] * 3)
[1.0, 0.0, 0.0]
"""

from __future__ import annotations

from typing import Callable

from laviplan.answers import parse_trajectory
from laviplan.metrics.text import (
    DEFAULT_LATERAL_PCT,
    DEFAULT_STOP_LENGTH_PCT,
    is_consistent,
    parse_curve,
    parse_maneuver,
    trajectory_maneuver,
)
from laviplan.rewards.columns import column_at, positive

__all__ = ["make_consistency_reward", "consistency_reward"]


def make_consistency_reward(
    lateral_pct: float = DEFAULT_LATERAL_PCT,
    stop_length_pct: float = DEFAULT_STOP_LENGTH_PCT,
    consistent: float = 1.0,
    inconsistent: float = 0.0,
    unscored: float | None = 0.0,
) -> Callable[..., list[float | None]]:
    """A reward: ``consistent`` when the answer's lateral behaviour matches the stated manoeuvre,
    ``inconsistent`` when it contradicts it, and ``unscored`` when the reasoning states no manoeuvre
    or the answer does not parse (0.0 by default, so stating a manoeuvre is encouraged; None makes
    such rows "does not apply" for trl). Rows without a positive ``width`` / ``height`` get None.
    """

    def consistency_reward(completions, width=None, height=None, **kwargs) -> list[float | None]:
        out: list[float | None] = []
        for i, completion in enumerate(completions):
            w, h = column_at(width, i), column_at(height, i)
            if not (positive(w) and positive(h)):
                out.append(None)
                continue
            stated = parse_maneuver(completion)
            traj = parse_trajectory(completion)
            driven = trajectory_maneuver(traj, float(w), float(h), lateral_pct, stop_length_pct) if traj is not None else None
            if stated is None or driven is None:
                out.append(unscored)
            else:
                out.append(consistent if is_consistent(stated, driven, parse_curve(completion)) else inconsistent)
        return out

    return consistency_reward


consistency_reward = make_consistency_reward()
