"""The world of a synth-bev scene (:class:`_World`): everything a model may read, its present
and its past, drawn by :func:`_draw_world` from its own random stream before, and apart from, the
expert's intent: layout, scenario, speed limit, the ego's present speed and acceleration with the
past that measures them (:func:`_ego_past`) and the agents.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from laviplan.data.synth.bev.agents import _Agent, _populate, _static
from laviplan.data.synth.bev.layout import _intersection_layout, _Layout, _road_layout
from laviplan.data.synth.bev.paths import DT, HISTORY_T, SPEED_LIMITS_KMH, Path2D, _odometry, _shift
from laviplan.metrics.geometry import wrap_angle
from laviplan.metrics.pdms import FRONT as EGO_FRONT


@dataclass
class _World:
    """Everything a scene shows, its present and its past: drawn before, and apart from, the
    expert's intent, so the model inputs built from it cannot carry that intent."""

    kind: str
    scenario: str
    lay: _Layout
    v0: float  # present speed (m/s)
    a0: float  # present acceleration (m/s^2): the past's, as odometry measures it
    speed_limit: float  # m/s, of the ego lane (stated in the prompt, as a map gives it)
    agents: list[_Agent]
    facts: dict[str, Any]
    ego_past: np.ndarray  # (4, 8) history rows [t, x, y, heading, vx, vy, ax, ay] at HISTORY_T
    pass_side: int = 0  # the lane a blocker is passed in (+1 left, -1 right; 0: none)
    red: bool | None = None  # the route's traffic light at the stop line (None: no light)
    route_lane: int = 0  # the same-direction lane (offset key of ``lay.lane_paths``) the route follows
    steering: float | None = None  # the present front-wheel angle, written in follow-up frames
    pose: np.ndarray = field(default_factory=lambda: np.zeros(3))  # the ego's pose in the drive's first frame


def _ego_past(lane: Path2D, v0: float, a0: float) -> np.ndarray:
    """History rows of the ego at HISTORY_T: it drove its lane with the constant acceleration ``a0``
    (standing where that speed would be negative), reaching the origin at speed ``v0``."""
    t = np.arange(-2.0, 1e-9, DT)
    v = np.clip(v0 + a0 * t, 0.0, None)
    dist = np.concatenate([np.cumsum(((v[1:] + v[:-1]) / 2 * DT)[::-1])[::-1], [0.0]])  # to the origin
    arc = _shift(lane, 0) - dist
    rows = np.column_stack([t, _odometry(lane, arc, v, np.where(v > 0, a0, 0.0))])
    idx = [int(round((tk + 2.0) / DT)) for tk in HISTORY_T]
    rows = rows[idx]
    rows[:, 0] = HISTORY_T
    rows[-1, 1:4] = 0.0  # the present pose is the frame's origin
    return rows


def _draw_world(rng: np.random.Generator) -> _World:
    """Layout, scenario, speed limit, the present and past ego state and the agents."""
    kind = str(rng.choice(["straight", "straight", "curve", "intersection", "intersection"]))
    if kind == "intersection":
        scenario = str(rng.choice(["free", "free", "lead", "red_light", "pedestrian", "turn_stop"]))
        lay = _intersection_layout(rng, stop=scenario == "red_light", turn=scenario == "turn_stop")
    else:
        lay = _road_layout(rng, kind)
        scenario = str(rng.choice(["free", "free", "lead", "stopped_lead", "pedestrian", "workzone", "workzone"]))
    limit = float(rng.choice(SPEED_LIMITS_KMH["intersection" if kind == "intersection" else "road"])) / 3.6
    regime = str(rng.choice(["rest", "below", "at", "above"], p=[0.1, 0.35, 0.35, 0.2]))
    v0 = {"rest": 0.0, "below": limit * rng.uniform(0.25, 0.75), "at": limit * rng.uniform(0.88, 1.04),
          "above": limit * rng.uniform(1.15, 1.35)}[regime]
    if kind == "intersection":
        v0 = min(v0, 10.0)
    if scenario in ("stopped_lead", "pedestrian", "red_light") or (scenario == "workzone" and len(lay.lane_paths) == 1):
        v0 = min(v0, float(rng.uniform(3, 9)))
    if scenario == "turn_stop":
        v0 = float(rng.uniform(2.5, 5.5))
    if scenario == "red_light":
        v0 = float(min(v0, math.sqrt(max(0.0, 2 * 2.0 * (lay.stop_s - _shift(lay.ego_path, 0) - EGO_FRONT - 3.0)))))
    a0 = 0.0 if v0 < 0.1 else float(rng.uniform(-1.0, 1.0))
    pass_side = 0
    if scenario == "workzone":  # passed on the left where there is a lane, else on the right
        pass_side = next((sd for sd in (1, -1) if sd in lay.lane_paths), 0)
        if pass_side:
            v0 = min(v0, 9.0)
    agents, facts = _populate(rng, lay, v0, a0, scenario, clear=pass_side)
    if scenario == "turn_stop":
        # A pedestrian stepping onto the exit lane just after the turn: the expert stops mid-turn.
        path = lay.ego_path
        turning = np.nonzero(np.abs(wrap_angle(path.h)) >= 0.01)[0]
        turned = np.nonzero(np.abs(wrap_angle(path.h)) >= np.pi / 2 - 0.02)[0]
        s0, s1 = float(path.cum[turning[0]]), float(path.cum[turned[0]])
        s_ped = s0 + 0.3 * (s1 - s0) + 7.5 + float(rng.uniform(0, 2))
        x, y, h = path.at(s_ped)
        agents.append(_Agent("pedestrian_p", "pedestrian", 0.6, 0.6, _static(float(x), float(y), float(h) + np.pi / 2),
                             "pedestrian"))
        facts["pedestrian"] = s_ped - _shift(path, 0)
    red = None if kind != "intersection" else scenario == "red_light"
    ego_past = _ego_past(lay.lane_paths.get(0, lay.ego_path), v0, a0)
    return _World(kind, scenario, lay, v0, a0, limit, agents, facts, ego_past, pass_side, red)
