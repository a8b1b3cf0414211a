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

Poses alone cannot tell a lane change from a road that curves: on a gentle curve the lane's own
centreline ends 2 m or more to the side in the t=0 frame, with a final heading under 20 deg.
Where the map is at hand, :func:`classify_on_route` reads the direction against the route (the
centreline of the ego's lane along the route): a lane change is an end point in another lane than
the route's (2 m or more to the side of it, about half a lane), a turn is a final heading of 20 deg
or more, and everything else is straight. Labels and rewards use it whenever the scene is known,
and :func:`classify_trajectory` only when it is not.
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
    "classify_on_route",
    "route_offset",
    "action_margin",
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
    p, heading = _checked_poses(poses)
    xy = p[:, :2]
    if np.hypot(*xy[-1]) < r.min_displacement:
        direction = Direction.STRAIGHT
    elif abs(np.degrees(heading)) >= r.turn_heading_deg:
        direction = Direction.LEFT if heading > 0 else Direction.RIGHT
    elif abs(xy[-1, 1]) >= r.lane_change_lateral:
        direction = Direction.LEFT_CHANGE if xy[-1, 1] > 0 else Direction.RIGHT_CHANGE
    else:
        direction = Direction.STRAIGHT
    return Action(direction, _speed(xy, dt, v0, r))


def classify_on_route(
    poses, route, dt: float = 0.5, v0: float | None = None, rules: ClassifyRules | None = None
) -> Action:
    """Label a trajectory with its motion primitive, reading the direction against the map.

    ``route``: (M, 2) centreline of the ego's lane along the route, in the same frame as ``poses``
    (a scene's ``route``). Direction: a lane change (left or right of the route) when the end point
    lies ``rules.lane_change_lateral`` (2 m) or more from the route, i.e. in another lane than the
    route's; else a turn when the final heading is ``rules.turn_heading_deg`` (20 deg) or more;
    else straight. So a trajectory that follows its lane round a curve is never a lane change, and
    one that changes lanes on a curve is. Speed as in :func:`classify_trajectory`.

    >>> import numpy as np
    >>> t = np.arange(1, 9) * 0.5
    >>> curve = np.stack([200 * np.sin(t / 20), 200 * (1 - np.cos(t / 20)), t / 20], 1)  # 10 m/s, radius 200 m
    >>> format_action(classify_trajectory(curve, v0=10.0))  # 4.0 m to the side at 11.5 deg: read as a change
    '<LeftChange, Keep>'
    >>> s = np.linspace(-30, 120, 151)
    >>> lane = np.stack([200 * np.sin(s / 200), 200 * (1 - np.cos(s / 200))], 1)  # the route bends with the road
    >>> format_action(classify_on_route(curve, lane, v0=10.0))
    '<Straight, Keep>'
    >>> change = np.stack([10 * t, 3.5 * (1 - np.cos(np.pi * t / 4)) / 2, 0 * t], 1)  # one lane to the left
    >>> format_action(classify_on_route(change, [[-30, 0], [120, 0]], v0=10.0))
    '<LeftChange, Keep>'
    """
    r = rules or ClassifyRules()
    p, heading = _checked_poses(poses)
    xy = p[:, :2]
    offset = route_offset(route, xy[-1])
    if np.hypot(*xy[-1]) < r.min_displacement:
        direction = Direction.STRAIGHT
    elif abs(offset) >= r.lane_change_lateral:
        direction = Direction.LEFT_CHANGE if offset > 0 else Direction.RIGHT_CHANGE
    elif abs(np.degrees(heading)) >= r.turn_heading_deg:
        direction = Direction.LEFT if heading > 0 else Direction.RIGHT
    else:
        direction = Direction.STRAIGHT
    return Action(direction, _speed(xy, dt, v0, r))


def action_margin(
    poses, action: Action, route=None, dt: float = 0.5, v0: float | None = None, rules: ClassifyRules | None = None
) -> float:
    """How far inside (> 0) or outside (< 0) the region of ``action`` a trajectory lies: the signed
    margin of the classifier's own thresholds, each in units of its threshold.

    ``action_margin(...) >= 0`` exactly when :func:`classify_on_route` (with ``route``) or
    :func:`classify_trajectory` (without) labels the trajectory ``action``, up to ties on a
    threshold. Each rule the label needs contributes its margin (end displacement over
    ``min_displacement``, lateral offset over ``lane_change_lateral``, final heading over
    ``turn_heading_deg``, end speed over ``stop_speed``, speed change over ``speed_delta``); a
    label that needs all of several rules takes their minimum, one that any of several rules gives
    takes their maximum, and the primitive the minimum of its direction and its speed margins.
    A continuous reading of the binary alignment: the margin says how far a trajectory is from the
    advised primitive, which the 0/1 match does not.

    >>> import numpy as np
    >>> t = np.arange(1, 9) * 0.5
    >>> straight = np.stack([10 * t, 0 * t, 0 * t], 1)             # 10 m/s, on the lane's centre
    >>> action_margin(straight, parse_action("<Straight, Keep>"), v0=10.0)   # speed change 0 of 1.5 m/s
    1.0
    >>> action_margin(straight, parse_action("<LeftChange, Keep>"), v0=10.0)  # 2 m short of a lane change
    -1.0
    """
    r = rules or ClassifyRules()
    p, heading = _checked_poses(poses)
    xy = p[:, :2]
    moving = (float(np.hypot(*xy[-1])) - r.min_displacement) / r.min_displacement
    lateral = route_offset(route, xy[-1]) if route is not None else float(xy[-1, 1])
    lat = lateral / r.lane_change_lateral - 1.0  # > 0: at least a lane change to the left
    lat_r = -lateral / r.lane_change_lateral - 1.0
    head = float(np.degrees(heading)) / r.turn_heading_deg - 1.0
    head_r = -float(np.degrees(heading)) / r.turn_heading_deg - 1.0
    in_lane, no_turn = -max(lat, lat_r), -max(head, head_r)
    if route is not None:  # a lane change first, then a turn (classify_on_route's order)
        regions = {Direction.LEFT_CHANGE: min(moving, lat), Direction.RIGHT_CHANGE: min(moving, lat_r),
                   Direction.LEFT: min(moving, in_lane, head), Direction.RIGHT: min(moving, in_lane, head_r)}
    else:  # a turn first, then a lane change (classify_trajectory's order)
        regions = {Direction.LEFT: min(moving, head), Direction.RIGHT: min(moving, head_r),
                   Direction.LEFT_CHANGE: min(moving, no_turn, lat), Direction.RIGHT_CHANGE: min(moving, no_turn, lat_r)}
    regions[Direction.STRAIGHT] = max(-moving, min(in_lane, no_turn))
    v_start, v_end = _start_end_speeds(xy, dt, v0)
    delta = (v_end - v_start) / r.speed_delta
    going = (v_end - r.stop_speed) / r.stop_speed
    speeds = {Speed.STOP: -going, Speed.ACCELERATE: min(going, delta - 1.0),
              Speed.DECELERATE: min(going, -delta - 1.0), Speed.KEEP: min(going, 1.0 - abs(delta))}
    return float(min(regions[action.direction], speeds[action.speed]))


def route_offset(route, point) -> float:
    """Signed distance (m) of ``point`` from the ``route`` polyline: positive to the left of its
    direction of travel. The nearest segment decides; past either end the end segment continues.

    >>> route_offset([[0, 0], [10, 0], [20, 0]], [12, -3])
    -3.0
    >>> route_offset([[0, 0], [10, 0]], [15, 2])
    2.0
    """
    line = np.asarray(route, dtype=np.float64)
    q = np.asarray(point, dtype=np.float64)
    if line.ndim != 2 or line.shape[1] != 2 or len(line) < 2 or not np.isfinite(line).all():
        raise ValueError(f"route must be a finite (M >= 2, 2) polyline, got shape {line.shape}")
    keep = np.append(True, np.hypot(*np.diff(line, axis=0).T) > 1e-9)
    line = line[keep]
    if len(line) < 2:
        raise ValueError("route has zero length")
    a, ab = line[:-1], np.diff(line, axis=0)
    u = ((q - a) * ab).sum(1) / (ab * ab).sum(1)
    lo, hi = np.zeros(len(u)), np.ones(len(u))
    lo[0], hi[-1] = -np.inf, np.inf  # the end segments extend past the route's ends
    u = np.clip(u, lo, hi)
    near = a + u[:, None] * ab
    k = int(np.argmin(np.hypot(*(q - near).T)))
    d = q - near[k]
    cross = ab[k, 0] * d[1] - ab[k, 1] * d[0]
    return float(np.sign(cross) * np.hypot(*d))


def _checked_poses(poses) -> tuple[np.ndarray, float]:
    """The (N, 2|3) pose array, validated, and its final heading (from the last segment for (N, 2))."""
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[0] < 1 or p.shape[1] not in (2, 3):
        raise ValueError(f"poses must be (N, 3) or (N, 2), got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("poses contain NaN or inf")
    if p.shape[1] == 3:
        heading = float(p[-1, 2])
    else:
        prev = p[-2, :2] if len(p) > 1 else np.zeros(2)
        seg = p[-1, :2] - prev
        heading = float(np.arctan2(seg[1], seg[0])) if np.hypot(*seg) > 1e-6 else 0.0
    return p, float(np.arctan2(np.sin(heading), np.cos(heading)))


def _start_end_speeds(xy: np.ndarray, dt: float, v0: float | None) -> tuple[float, float]:
    """Start and end speed from segment speeds with p_0 = origin (start: ``v0`` or the first segment's)."""
    pts = np.vstack([np.zeros((1, 2)), xy])
    v = np.hypot(*np.diff(pts, axis=0).T) / dt
    return (float(v0) if v0 is not None else float(v[0])), float(v[-1])


def _speed(xy: np.ndarray, dt: float, v0: float | None, r: ClassifyRules) -> Speed:
    """Speed class: end speed vs start speed (:func:`_start_end_speeds`)."""
    v_start, v_end = _start_end_speeds(xy, dt, v0)
    if v_end < r.stop_speed:
        return Speed.STOP
    if v_end - v_start >= r.speed_delta:
        return Speed.ACCELERATE
    if v_end - v_start <= -r.speed_delta:
        return Speed.DECELERATE
    return Speed.KEEP
