"""The Direction x Speed action space of Driving with Advice.

Text form: ``<Direction, Speed>`` with tokens ``Straight / Left / Right / LeftChange /
RightChange`` and ``Acc / Dec / Keep / Stop``, e.g. ``<Left, Acc>``.

>>> a = Action(Direction.LEFT, Speed.ACCELERATE)
>>> format_action(a)
'<Left, Acc>'
>>> parse_action(" < left change ,  KEEP > ")
Action(direction=<Direction.LEFT_CHANGE: 'left_change'>, speed=<Speed.KEEP: 'keep'>)
>>> parse_action("turn left please") is None
True

Labelling rules (:func:`classify_trajectory`) and why they differ from Senna / ReCogDrive
-----------------------------------------------------------------------------------------
Senna and ReCogDrive call a path a lane change only if the lateral end offset exceeds 4 m *and*
the end bearing is within 5 deg of straight ahead; otherwise a turn. A slow lane change over 4 s
rarely travels the >45 m that needs, so it is mislabelled as a turn. We decide turns by the final
heading (>= 20 deg), which a lane change does not reach, and lane changes by the final lateral
offset (>= 2 m, about half a lane), which a straight drive does not reach. Their speed rule
(STOP if max speed < 2 m/s, +-3 m/s for ACC/DEC) calls a car creeping at 1.9 m/s "stopped" and
misses moderate braking over a 4 s horizon; we use the end speed for STOP (< 0.5 m/s) and
+-1.5 m/s between start and end speed. Every threshold is a field of :class:`ClassifyRules`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import Enum

import numpy as np

__all__ = [
    "Direction",
    "Speed",
    "Action",
    "ClassifyRules",
    "ALL_ACTIONS",
    "format_action",
    "parse_action",
    "classify_trajectory",
]


class Direction(str, Enum):
    STRAIGHT = "straight"
    LEFT = "left"
    RIGHT = "right"
    LEFT_CHANGE = "left_change"
    RIGHT_CHANGE = "right_change"

    @property
    def token(self) -> str:
        return _DIR_TOKENS[self]


class Speed(str, Enum):
    ACCELERATE = "accelerate"
    DECELERATE = "decelerate"
    KEEP = "keep"
    STOP = "stop"

    @property
    def token(self) -> str:
        return _SPEED_TOKENS[self]


_DIR_TOKENS = {
    Direction.STRAIGHT: "Straight",
    Direction.LEFT: "Left",
    Direction.RIGHT: "Right",
    Direction.LEFT_CHANGE: "LeftChange",
    Direction.RIGHT_CHANGE: "RightChange",
}
_SPEED_TOKENS = {
    Speed.ACCELERATE: "Acc",
    Speed.DECELERATE: "Dec",
    Speed.KEEP: "Keep",
    Speed.STOP: "Stop",
}

# Accepted spellings, after lower-casing and removing spaces, '_' and '-'.
_DIR_ALIASES = {
    "straight": Direction.STRAIGHT,
    "left": Direction.LEFT,
    "right": Direction.RIGHT,
    "leftchange": Direction.LEFT_CHANGE,
    "leftlanechange": Direction.LEFT_CHANGE,
    "lanechangeleft": Direction.LEFT_CHANGE,
    "rightchange": Direction.RIGHT_CHANGE,
    "rightlanechange": Direction.RIGHT_CHANGE,
    "lanechangeright": Direction.RIGHT_CHANGE,
}
_SPEED_ALIASES = {
    "acc": Speed.ACCELERATE,
    "accelerate": Speed.ACCELERATE,
    "dec": Speed.DECELERATE,
    "decelerate": Speed.DECELERATE,
    "keep": Speed.KEEP,
    "stop": Speed.STOP,
}


@dataclass(frozen=True)
class Action:
    """One motion primitive: a direction and a speed."""

    direction: Direction
    speed: Speed

    def __str__(self) -> str:
        return format_action(self)

    @property
    def index(self) -> int:
        """Position in :data:`ALL_ACTIONS` (row-major: direction, then speed)."""
        return list(Direction).index(self.direction) * len(Speed) + list(Speed).index(self.speed)


ALL_ACTIONS: tuple[Action, ...] = tuple(Action(d, s) for d in Direction for s in Speed)


def format_action(action: Action) -> str:
    """``Action(LEFT, ACCELERATE)`` -> ``'<Left, Acc>'``."""
    return f"<{action.direction.token}, {action.speed.token}>"


_ACTION_RE = re.compile(r"<\s*([A-Za-z][A-Za-z _\-]*?)\s*,\s*([A-Za-z][A-Za-z _\-]*?)\s*>")


def _norm(token: str) -> str:
    return re.sub(r"[\s_\-]+", "", token).lower()


def parse_action(text) -> Action | None:
    """Read ``<Direction, Speed>`` from text (case- and space-tolerant); None if there is none.

    The first valid ``<d, s>`` pair wins. For a model completion, read its answer block with
    :func:`laviplan.answers.read_action` (lenient) or :func:`laviplan.answers.predicted_action`
    (strict), so that a primitive named in the reasoning does not count.
    """
    if not isinstance(text, str):
        return None
    for d_raw, s_raw in _ACTION_RE.findall(text):
        d = _DIR_ALIASES.get(_norm(d_raw))
        s = _SPEED_ALIASES.get(_norm(s_raw))
        if d is not None and s is not None:
            return Action(d, s)
    return None


@dataclass(frozen=True)
class ClassifyRules:
    """Thresholds of :func:`classify_trajectory` (metres, seconds, degrees)."""

    min_displacement: float = 1.0  # below: direction straight (barely moving)
    turn_heading_deg: float = 20.0  # |final heading| at or above: a turn
    lane_change_lateral: float = 2.0  # else |final y| at or above: a lane change
    stop_speed: float = 0.5  # end speed below: stop
    speed_delta: float = 1.5  # end - start speed at or beyond +-: accelerate / decelerate


def classify_trajectory(
    poses, dt: float = 0.5, v0: float | None = None, rules: ClassifyRules | None = None
) -> Action:
    """Label a BEV trajectory with its motion primitive.

    ``poses``: (N, 3) array of ``x`` forward, ``y`` left (m) and heading (rad, counter-clockwise),
    in the ego frame at t=0, sampled every ``dt`` seconds starting at ``t = dt``. An (N, 2) array is
    accepted; its final heading is then taken from the last segment. ``v0`` is the ego speed at
    t=0, when known; otherwise the first segment speed stands in for the start speed.

    >>> import numpy as np
    >>> t = np.arange(1, 9) * 0.5
    >>> straight = np.stack([10 * t, 0 * t, 0 * t], 1)
    >>> format_action(classify_trajectory(straight, v0=10.0))
    '<Straight, Keep>'
    >>> braking = np.stack([10 * t - 1.25 * t**2, 0 * t, 0 * t], 1)  # 10 m/s, -2.5 m/s^2
    >>> format_action(classify_trajectory(braking, v0=10.0))
    '<Straight, Dec>'
    """
    r = rules or ClassifyRules()
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[0] < 1 or p.shape[1] not in (2, 3):
        raise ValueError(f"poses must be (N, 3) or (N, 2), got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("poses contain NaN or inf")
    xy = p[:, :2]
    if p.shape[1] == 3:
        heading = float(p[-1, 2])
    else:
        prev = xy[-2] if len(xy) > 1 else np.zeros(2)
        seg = xy[-1] - prev
        heading = float(np.arctan2(seg[1], seg[0])) if np.hypot(*seg) > 1e-6 else 0.0
    heading = float(np.arctan2(np.sin(heading), np.cos(heading)))

    # Direction.
    if np.hypot(*xy[-1]) < r.min_displacement:
        direction = Direction.STRAIGHT
    elif abs(np.degrees(heading)) >= r.turn_heading_deg:
        direction = Direction.LEFT if heading > 0 else Direction.RIGHT
    elif abs(xy[-1, 1]) >= r.lane_change_lateral:
        direction = Direction.LEFT_CHANGE if xy[-1, 1] > 0 else Direction.RIGHT_CHANGE
    else:
        direction = Direction.STRAIGHT

    # Speed, from segment speeds with p_0 = origin.
    pts = np.vstack([np.zeros((1, 2)), xy])
    v = np.hypot(*np.diff(pts, axis=0).T) / dt
    v_start = float(v0) if v0 is not None else float(v[0])
    v_end = float(v[-1])
    if v_end < r.stop_speed:
        speed = Speed.STOP
    elif v_end - v_start >= r.speed_delta:
        speed = Speed.ACCELERATE
    elif v_end - v_start <= -r.speed_delta:
        speed = Speed.DECELERATE
    else:
        speed = Speed.KEEP
    return Action(direction, speed)
