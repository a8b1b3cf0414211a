"""Collisions and time to collision: NAVSIM's NC and TTC on the ego and agent boxes.

Boxes are tested with the separating-axis theorem on the (trajectory, step, agent) triples that
pass a swept-bounding-box and a distance pre-filter (:func:`first_contacts`, compiled); the first
contact of each (trajectory, agent) pair decides, as NAVSIM's per-step loops with their
collided-track bookkeeping do. ``keep`` (N,) drops agents from NC and TTC (v2's log replay removes
those that touch the ego at t = 0; v1.1 keeps them).
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from laviplan.metrics.geometry import agent_states_at
from laviplan.metrics.pdm.constants import (
    AGENT_STOPPED,
    AHEAD_DEG,
    BEHIND_DEG,
    DT,
    EGO_RADIUS,
    EGO_STOPPED,
    HALF_L,
    HALF_W,
    N_STATES,
    STATIC_PENALTY,
    TTC_MIN_SPEED,
    TTC_STEPS,
)
from laviplan.metrics.pdm.geometry import ego_geometry, in_intersection, in_several_lanes, relative_angle, scene_cached

__all__ = ["collision_overlap", "AgentTracks", "agent_tracks", "ContactRows", "step_rows", "ttc_rows", "first_contacts",
           "initial_contacts", "no_at_fault_collisions", "time_to_collision"]


_CHUNK = 8  # rows per chunk of the swept-box pre-filter
_EGO_HALF = np.array([HALF_L, HALF_W])
_N_TRACK = N_STATES + TTC_STEPS[-1]  # agent steps that NC and TTC read: t = 0 .. 4.9 s


class AgentTracks(NamedTuple):
    """A scene's agents at 0.1 s from t = 0 (:func:`agent_tracks`): ``poses`` (N, T, 3) box centres,
    ``boxes`` (N, T, 4) centre x, y and heading cosine and sine, ``half`` (N, 2) half sizes,
    ``radius`` (N,) its circumradius plus the ego's, ``static`` (N,) static objects, ``stopped``
    (N,) static or stopped as the agent first appears (its first 0.1 s pose segment)."""

    poses: np.ndarray
    boxes: np.ndarray
    half: np.ndarray
    radius: np.ndarray
    static: np.ndarray
    stopped: np.ndarray


def _tracks(scene, times: np.ndarray) -> AgentTracks:
    poses = agent_states_at(scene.agent_poses, times)
    half = np.ascontiguousarray(scene.agent_sizes / 2)
    boxes = np.stack([poses[..., 0], poses[..., 1], np.cos(poses[..., 2]), np.sin(poses[..., 2])], -1)
    first_speed = np.hypot(*(scene.agent_poses[:, 1, :2] - scene.agent_poses[:, 0, :2]).T) / DT
    static = scene.agent_types == "static"
    return AgentTracks(poses, boxes, half, EGO_RADIUS + np.hypot(half[:, 0], half[:, 1]), static,
                       static | (first_speed <= AGENT_STOPPED))


def agent_tracks(scene) -> AgentTracks:
    """The scene's agents at t = 0, 0.1, .., 4.9 s (cached per scene)."""
    return scene_cached(scene, "agents", lambda s: _tracks(s, DT * np.arange(_N_TRACK)))


class ContactRows(NamedTuple):
    """The rows of :func:`first_contacts`: ego steps, agent steps, shifts (s) and order keys (M,)."""

    ego_step: np.ndarray
    agent_step: np.ndarray
    shift: np.ndarray
    key: np.ndarray


@lru_cache(maxsize=8)
def step_rows(n: int) -> ContactRows:
    """Row t: the ego at step t, unmoved, against the agents at step t (t = 0 .. n - 1)."""
    t = np.arange(n)
    return ContactRows(t, t, np.zeros(n), t)


@lru_cache(maxsize=4)
def ttc_rows(n_eval: int) -> ContactRows:
    """TTC's rows, offset-major (row s * n_eval + t: ego step t moved by offset s, against the
    agents at t + offset), keyed t * 4 + s: the first contact in (step, offset) order."""
    steps = np.asarray(TTC_STEPS)
    t = np.tile(np.arange(n_eval), len(steps))
    s = np.repeat(np.arange(len(steps)), n_eval)
    return ContactRows(t, t + steps[s], (steps * DT)[s], t * len(steps) + s)


def first_contacts(ego: np.ndarray, agents: AgentTracks, rows: ContactRows, keep=None, speed=None,
                   min_speed: float = -np.inf, touch: bool = False):
    """The first contact (touching counts) of each (trajectory, agent) pair over the rows.

    ``ego`` (K, T, 6): the boxes of :func:`laviplan.metrics.pdm.geometry.ego_geometry`. Row r tests
    ego step ``rows.ego_step[r]``, moved forward by ``rows.shift[r]`` seconds at its velocity,
    against the agents at ``rows.agent_step[r]``; only ego steps with ``speed`` (K, T) at least
    ``min_speed`` and the agents in ``keep`` (N,) count (default all). Returns (K, N) ints: the
    smallest ``rows.key[r]`` of a contact, -1 for none; with ``touch`` also (K, M) bools, any
    contact at each row.
    """
    from laviplan.metrics.pdm._geometry_kernel import box_contacts

    k, t = ego.shape[:2]
    n = len(agents.half)
    first = np.empty((k, n), dtype=np.int64)
    hits = np.zeros((k, len(rows.key)) if touch else (0, 0), dtype=bool)
    box_contacts(ego, _EGO_HALF, rows.ego_step, rows.shift, np.zeros((k, t)) if speed is None else speed,
                 float(min_speed), agents.boxes, rows.agent_step, agents.half, agents.radius,
                 np.ones(n, dtype=bool) if keep is None else keep, rows.key, _CHUNK, first, hits)
    return (first, hits) if touch else first


def _pairs(first: np.ndarray):
    """The (trajectory, agent) pairs with a contact, in that order, and the contact's key."""
    pk, pn = np.nonzero(first >= 0)
    return pk, pn, first[pk, pn]


def collision_overlap(scene, states, dt: float = DT, t0: float = 0.0) -> np.ndarray:
    """At-fault-free ego/agent box overlap: (K, T) bool.

    ``states`` (K, T, 3) are ego rear-axle poses (x, y, heading) in the scene frame at times
    ``t0 + dt * i``; the ego box is the Pacifica of :data:`EGO`. Entry ``[k, i]`` is True when
    that ego box overlaps (touching counts) any agent box (vehicles, pedestrians, bicycles and
    static objects alike) at the same time, agents interpolated linearly between their 0.1 s poses
    and extrapolated at constant velocity past 4 s. No at-fault rules, no time-0 exclusion: this
    is the raw occupancy overlap a reward can penalise.

    >>> from laviplan.data.scenes import Scene, example_scene_dict
    >>> s = Scene.model_validate(example_scene_dict())   # lead car at x=20 m doing 5 m/s
    >>> st = np.array([[[0, 0, 0], [19.0, 0, 0]]])       # at t=1 s: nose at 23.0 m, lead tail 22.75 m
    >>> collision_overlap(s, st, dt=1.0).tolist()
    [[False, True]]
    """
    st = np.asarray(states, dtype=np.float64)
    if st.ndim == 2:
        st = st[None]
    if st.ndim != 3 or st.shape[-1] != 3:
        raise ValueError(f"states must be (K, T, 3), got shape {st.shape}")
    k, t = st.shape[:2]
    if not scene.agents:
        return np.zeros((k, t), dtype=bool)
    agents = _tracks(scene, t0 + dt * np.arange(t))
    return first_contacts(ego_geometry(st)[2], agents, step_rows(t), touch=True)[1]


def initial_contacts(scene) -> np.ndarray:
    """(N,) bool: the agents whose box touches the ego box at t = 0 (the ego at the origin,
    heading 0; cached per scene)."""
    def build(s):
        return first_contacts(ego_geometry(np.zeros((1, 1, 3)))[2], agent_tracks(s), step_rows(1))[0] >= 0

    return scene_cached(scene, "initial_contacts", build)


def no_at_fault_collisions(scene, keep, ego, poses, speed, corners, off_road):
    """NC (K,) and the first at-fault step (K,) (-1 if none), of ego boxes ``ego`` (K, 41, 6)
    (:func:`~laviplan.metrics.pdm.geometry.ego_geometry`) with rear-axle ``poses`` (K, 41, 3),
    ``speed`` and ``off_road`` (K, 41) and box ``corners`` (K, 41, 4, 2)."""
    from laviplan.metrics.pdm._geometry_kernel import segments_touch_boxes

    kk = len(poses)
    nc = np.ones(kk)
    collision_step = np.full(kk, -1)
    agents = agent_tracks(scene)
    pk, pn, pt = _pairs(first_contacts(ego, agents, step_rows(ego.shape[1]), keep))
    if pk.size == 0:
        return nc, collision_step
    a_p = agents.poses[pn, pt]
    ego_stopped = speed[pk, pt] <= EGO_STOPPED
    behind = relative_angle(poses[pk, pt], a_p) > np.deg2rad(BEHIND_DEG)
    cc = corners[pk, pt]
    front = np.empty(len(pk), dtype=bool)  # the front bumper (FL - FR) touches the agent
    segments_touch_boxes(cc[:, 0], cc[:, 3], agents.boxes[pn, pt], agents.half[pn], front)
    lateral_fault = in_several_lanes(scene, cc) | off_road[pk, pt]
    fault = ~ego_stopped & (agents.stopped[pn] | (~behind & (front | lateral_fault)))
    value = np.where(agents.static[pn], STATIC_PENALTY, 0.0)
    np.minimum.at(nc, pk[fault], value[fault])
    step = np.full(kk, N_STATES)
    np.minimum.at(step, pk[fault], pt[fault])
    collision_step = np.where(step < N_STATES, step, -1)
    return nc, collision_step


def time_to_collision(scene, keep, ego, poses, speed, corners, off_road, n_eval=N_STATES):
    """TTC (K,): ego boxes at steps 0 .. ``n_eval - 1`` (v1.1: all 41; v2: 32, t <= 3.1 s) moved
    forward by 0, 0.3, 0.6, 0.9 s at the current speed, agents at the matching time; the first hit
    of each agent in (step, offset) order decides (arguments as :func:`no_at_fault_collisions`)."""
    k = len(poses)
    ttc = np.ones(k)
    if k == 0:
        return ttc
    agents = agent_tracks(scene)
    pk, pn, first = _pairs(first_contacts(ego, agents, ttc_rows(n_eval), keep, speed, TTC_MIN_SPEED))
    if pk.size == 0:
        return ttc
    ns = len(TTC_STEPS)
    pt, ps = first // ns, first % ns
    ego_p = poses[pk, pt]
    ang = relative_angle(ego_p, agents.poses[pn, pt + np.asarray(TTC_STEPS)[ps]])
    ahead = ang < np.deg2rad(AHEAD_DEG)
    behind = ang > np.deg2rad(BEHIND_DEG)
    area = in_several_lanes(scene, corners[pk, pt]) | off_road[pk, pt] | in_intersection(scene, ego_p[:, :2])
    zero = ahead | (area & ~behind)
    ttc[pk[zero]] = 0.0
    return ttc
