"""The other road users of synth-bev: :class:`_Agent` (a box with its track through the past
into the future at the times of ``T_TRACK``) and :func:`_populate`, which places the agents of a
scenario on a layout (leads moving or at the end of a queue, a crossing pedestrian, work-zone
cones and a barrier) plus the background traffic (neighbours, oncoming, parked cars, cross
traffic at a red light), with the facts the intent and the QA read.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from laviplan.data.scenes import N_AGENT_POSES
from laviplan.data.synth.bev.layout import _Layout
from laviplan.data.synth.bev.paths import N_PAST, T_TRACK, Path2D, _shift
from laviplan.metrics.geometry import wrap_angle
from laviplan.metrics.pdms import FRONT as EGO_FRONT


@dataclass
class _Agent:
    id: str
    type: str
    length: float
    width: float
    track: np.ndarray  # box-centre poses at T_TRACK: the history frames before t=0, then t = 0, 0.1, ...
    role: str = ""

    @property
    def poses(self) -> np.ndarray:
        """(41, 3) poses at t = 0, 0.1, ..., 4 s (the scene's ``agents[].poses``)."""
        return self.track[N_PAST:N_PAST + N_AGENT_POSES]

    @property
    def past(self) -> np.ndarray:
        """(4, 3) poses at :data:`HISTORY_T` (the scene's ``history.agents``)."""
        return self.track[: N_PAST + 1]


def _along(path: Path2D, s0: float, v: float) -> np.ndarray:
    """Track on a path through arc ``s0`` at t=0 at the constant speed ``v``, past and future."""
    x, y, h = path.at(s0 + v * T_TRACK)
    return np.stack([x, y, wrap_angle(h)], 1)


def _static(x: float, y: float, h: float) -> np.ndarray:
    return np.tile([x, y, h], (len(T_TRACK), 1)).astype(np.float64)


_VEH = [(4.6, 1.9), (4.9, 2.0), (4.3, 1.8), (5.2, 2.1)]


def _vehicle_size(rng):
    length, width = _VEH[int(rng.integers(len(_VEH)))]
    return length + float(rng.uniform(-0.2, 0.2)), width


def _populate(rng: np.random.Generator, lay: _Layout, v0: float, a0: float, scenario: str,
              clear: int = 0) -> tuple[list[_Agent], dict]:
    """Agents for a scenario; returns them and facts for the expert and the QA. ``clear``: the
    same-direction lane (+1 left, -1 right) kept free of background traffic (the lane a blocker
    is passed in)."""
    agents: list[_Agent] = []
    facts: dict[str, Any] = {"scenario": scenario}
    base = lay.lane_paths.get(0, lay.ego_path)
    s_ego = _shift(base, 0)
    n = 0

    def add(type_, length, width, track, role):
        nonlocal n
        agents.append(_Agent(f"{role}_{n}", type_, length, width, track, role))
        n += 1

    # Room to stop from the present state: comfortable braking, after the jerk-limited turn from a0.
    stop_dist = v0 * v0 / (2 * 2.2) + v0 * max(0.0, a0 + 2.2) / 6.0 + 3.5 + float(rng.uniform(0, 4))
    if scenario == "stopped_lead":
        # The end of a queue: a stopped car in the ego lane and one in every neighbour lane.
        g = stop_dist
        for off, p in lay.lane_paths.items():
            length, width = _vehicle_size(rng)
            gap = g if off == 0 else g + float(rng.uniform(-4, 4))
            add("vehicle", length, width, _along(p, _shift(p, 0) + gap + EGO_FRONT + length / 2, 0.0),
                "lead" if off == 0 else "queue")
        facts["lead"] = ("stopped", g)
    elif scenario == "lead":
        g = float(rng.uniform(max(8.0, v0 * 1.2), 38))
        vl = float(rng.uniform(0.4, 1.2) * max(v0, 3.0))
        length, width = _vehicle_size(rng)
        add("vehicle", length, width, _along(base, s_ego + g + EGO_FRONT + length / 2, vl), "lead")
        facts["lead"] = ("moving", g)
    elif scenario == "pedestrian":
        g = stop_dist + 1.0
        x, y, h = base.at(s_ego + g + EGO_FRONT + 1.5)
        side = float(rng.choice([-1, 1]))
        off = side * float(rng.uniform(2.5, 4.5))
        px, py = x - off * np.sin(h), y + off * np.cos(h)
        vp = float(rng.uniform(0.9, 1.5))
        hd = float(h) + (np.pi / 2 if side < 0 else -np.pi / 2)
        track = np.stack([px + vp * T_TRACK * np.cos(hd), py + vp * T_TRACK * np.sin(hd),
                          np.full_like(T_TRACK, wrap_angle(hd))], 1)
        add("pedestrian", 0.6, 0.6, track, "pedestrian")
        facts["pedestrian"] = g
    elif scenario == "workzone":
        # Passed in the ``clear`` lane when there is one (room to change lanes first), else a stop.
        g = float(rng.uniform(max(22.0, v0 * 2.2 + 10), 38)) if clear else stop_dist
        length = float(rng.uniform(8, 16))
        for k, d in enumerate(np.arange(0.0, length, 2.5)):
            x, y, h = base.at(s_ego + g + EGO_FRONT + d)
            lat = (k % 2 - 0.5) * 1.6
            add("static", 0.8, 0.8, _static(x - lat * np.sin(h), y + lat * np.cos(h), float(h)), "cone")
        x, y, h = base.at(s_ego + g + EGO_FRONT - 0.5)
        add("static", 1.0, 3.2, _static(float(x), float(y), float(h) + np.pi / 2), "barrier")
        facts["workzone"] = g

    # Background traffic in other lanes, oncoming, parked, cross traffic (never in the ego's way).
    for off, p in lay.lane_paths.items():
        if off == 0 or off == clear or scenario == "stopped_lead":
            continue
        if rng.random() < 0.5:
            sp = _shift(p, 0) + float(rng.choice([-1, 1])) * float(rng.uniform(8, 40))
            length, width = _vehicle_size(rng)
            add("vehicle", length, width, _along(p, sp, max(0.0, v0 + float(rng.uniform(-2, 2)))), "neighbour")
    for p in lay.oncoming:
        for _ in range(int(rng.integers(0, 3))):
            sp = float(rng.uniform(0, p.length - 20))
            length, width = _vehicle_size(rng)
            add("vehicle", length, width, _along(p, sp, float(rng.uniform(5, 14))), "oncoming")
    if lay.parking is not None:
        for _ in range(int(rng.integers(0, 4))):
            sp = _shift(lay.parking, 0) + float(rng.uniform(-15, 70))
            x, y, h = lay.parking.at(sp)
            add("vehicle", 4.5, 1.9, _static(float(x), float(y), float(h)), "parked")
    if lay.cross and scenario == "red_light":  # the cross road has green
        for p in lay.cross:
            if rng.random() < 0.7:
                add("vehicle", *_vehicle_size(rng), _along(p, float(rng.uniform(20, 70)), float(rng.uniform(6, 12))),
                    "cross")
    return agents, facts
