"""The later frames of a synth-bev drive (:func:`follow_up_frames`, ``synth-bev
--follow-up-frames K``): frame k is the first frame's world 0.5 k s later in the frame of the
logged car's rear axle then (:func:`_world_at`), its history the states the ego drove, its QA facts
moved on (:func:`_facts_at`), with a new plan by the same drivers on the same intent.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from laviplan.data.synth.bev.agents import _Agent
from laviplan.data.synth.bev.expert import Intent, _expert_path, _human_path
from laviplan.data.synth.bev.paths import (
    DT,
    FRAME_DT,
    FRAME_STEPS,
    HISTORY_T,
    MAX_FOLLOW_UP,
    N_PAST,
    Path2D,
    _curvature,
    _into,
    _out_of,
    _shift,
)
from laviplan.data.synth.bev.scene import _frame
from laviplan.data.synth.bev.world import _World
from laviplan.metrics.pdms import WHEELBASE


def follow_up_frames(first: tuple[dict[str, Any], dict[str, Any]], n: int, intents: list[Intent] | None = None,
                     check: bool = True) -> tuple[list[tuple[dict[str, Any], dict[str, Any]]], str | None]:
    """The next ``n`` frames (at most :data:`MAX_FOLLOW_UP`) of the drive that ``first`` (the
    ``(scene, facts)`` of :func:`generate_scene`) starts, :data:`FRAME_DT` apart, and why the drive
    ended early (None when it did not).

    Frame k is the same world at t = 0.5 k re-expressed in the frame of the logged car's rear axle
    then (:func:`_world_at`): the ego drove the logged plan of each frame for 0.5 s, and its history
    is those states as odometry measures them. Frame k's log and reference are the same drivers on
    the same paths with ``intents[k - 1]`` (default: the first frame's intent; its ``driver`` is
    the log's), from that present state. The drive ends at the first frame whose reference fails
    the checks of :func:`generate_scene` (``"expert failed"``, the reason's old name), or once the ego has reached the centre of an
    intersection (``"intersection centre reached"``: the frames after it would show the scene
    kind no more).
    """
    if not 0 <= n <= MAX_FOLLOW_UP:
        raise ValueError(f"follow-up frames must be in 0 .. {MAX_FOLLOW_UP}, got {n}")
    scene0, facts0 = first
    world0, token = facts0["world"], scene0["token"]
    plan, pose, travel = facts0["plan"], np.zeros(3), 0.0
    driven: list[np.ndarray] = []  # the ego's states in the first frame, every 0.1 s from t = 0
    frames = []
    for k in range(1, n + 1):
        states = plan.states()
        states[0, :3] = 0.0  # each frame starts at its origin (the path's pose there is within 1e-3 of it)
        states[:, :3] = _out_of(pose, states[:, :3])
        driven.extend(states[:FRAME_STEPS])
        pose, travel = states[FRAME_STEPS, :3], travel + float(plan.s[FRAME_STEPS] - plan.s[0])
        steering = math.atan(WHEELBASE * float(_curvature(plan.path, plan.s[FRAME_STEPS])))
        world = _world_at(world0, k, pose, np.asarray(driven + [states[FRAME_STEPS]]), travel, steering)
        if world is None:
            return frames, "intersection centre reached"
        intent = intents[k - 1] if intents is not None else facts0["intent"]
        human = _human_path(world0, intent, token).moved(pose) if intent.driver is not None else None
        out = _frame(world, intent, _expert_path(world0, intent, token).moved(pose), f"{token}-f{k}", check, human)
        if out is None:
            return frames, "expert failed"
        frames.append(out)
        plan = out[1]["plan"]
    return frames, None


def _track_index(t: float) -> int:
    """Row of :data:`T_TRACK` at time ``t`` (s): a history frame before 0, else a 0.1 s step."""
    return int(round((t - HISTORY_T[0]) / FRAME_DT)) if t < -1e-9 else N_PAST + int(round(t / DT))


def _distance_to_ego(path: Path2D) -> float:
    """Distance (m) from the ego (the origin) to the path."""
    x, y, _ = path.at(_shift(path, 0))
    return float(np.hypot(x, y))


def _world_at(world0: _World, k: int, pose: np.ndarray, driven: np.ndarray, travel: float,
              steering: float) -> _World | None:
    """The first frame's world at t = 0.5 k in the frame of the ego's ``pose`` then (given in the
    first frame): the map moved, agents advanced along their tracks, the ego's present and past
    from ``driven`` (its states every 0.1 s from t = 0 to now, in the first frame; before t = 0 the
    first frame's history), the facts of the QA moved on by the ego's ``travel`` along its path.
    The route follows the same-direction lane the ego is in. None once the ego has reached an
    intersection's centre."""
    tau = k * FRAME_DT
    lay = world0.lay.moved(pose)
    route_lane = 0
    if world0.kind == "intersection":
        if lay.x0 < 1.0:
            return None
    else:
        route_lane = min(lay.lane_paths, key=lambda o: _distance_to_ego(lay.lane_paths[o]))
        lay.ego_path = lay.lane_paths[route_lane]
    agents = [dataclasses.replace(a, track=_into(pose, a.track[[_track_index(tau + t) for t in HISTORY_T[:-1]]
                                                               + list(range(_track_index(tau), len(a.track)))]))
              for a in world0.agents]
    past = np.asarray([world0.ego_past[_track_index(tau + t), 1:] if tau + t < -1e-9
                       else driven[int(round((tau + t) / DT))] for t in HISTORY_T])
    past[:, :3] = _into(pose, past[:, :3])
    past[-1, :3] = 0.0  # the present pose is the frame's origin
    past = np.column_stack([HISTORY_T, past])
    return dataclasses.replace(world0, lay=lay, v0=float(past[-1, 4]), a0=float(past[-1, 6]), agents=agents,
                               facts=_facts_at(world0, agents, travel, tau, route_lane), ego_past=past,
                               route_lane=route_lane, steering=steering, pose=pose)


def _facts_at(world0: _World, agents: list[_Agent], travel: float, tau: float, route_lane: int) -> dict[str, Any]:
    """The first frame's QA facts at t = ``tau``, the ego ``travel`` m further along its path: the
    distances to what lies ahead shrink (a moving lead moves on); what the ego passed is left out;
    a work zone the ego has left the lane of is beside it, no longer in its lane."""
    facts = dict(world0.facts)
    if "lead" in facts:
        state, g = facts["lead"]
        lead = next(a for a in world0.agents if a.role == "lead").poses
        facts["lead"] = (state, g - travel + float(np.hypot(*(lead[1, :2] - lead[0, :2]))) / DT * tau)
    for key in ("pedestrian", "workzone"):
        if key in facts:
            facts[key] -= travel
    if facts.get("pedestrian", 0.0) < 0.0:
        del facts["pedestrian"]
    if "workzone" in facts and route_lane != 0:
        g = facts.pop("workzone")
        if any(a.poses[0, 0] > 0.0 for a in agents if a.role in ("cone", "barrier")):
            facts["workzone_beside"] = ("right" if route_lane > 0 else "left", g)
    return facts
