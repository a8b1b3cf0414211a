"""Collisions and time to collision: NAVSIM's NC and TTC on the ego and agent boxes.

Boxes are tested with the separating-axis theorem on the (trajectory, step, agent) triples that
pass a swept-bounding-box and a distance pre-filter (:func:`overlap_hits`); the first contact of
each (trajectory, agent) pair decides, as NAVSIM's per-step loops with their collided-track
bookkeeping do. ``keep`` (N,) drops agents from NC and TTC (v2's log replay removes those that
touch the ego at t = 0; v1.1 keeps them).
"""

from __future__ import annotations

import numpy as np

from laviplan.metrics.geometry import agent_states_at, boxes_overlap, segment_box_overlap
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
from laviplan.metrics.pdm.geometry import ego_boxes, in_intersection, in_several_lanes, relative_angle

__all__ = ["collision_overlap", "initial_contacts", "no_at_fault_collisions", "time_to_collision", "overlap_hits"]


_CHUNK = 8  # time steps per chunk of the swept-box pre-filter


def overlap_hits(ego: tuple, agents: tuple, agent_half: np.ndarray):
    """Where ego boxes overlap agent boxes: the index arrays ``(k, m, n)`` of every touching
    (trajectory, step, agent) triple (sparse; touching counts).

    ``ego`` is the ego box centres' (x, y, heading), each (M, K) (time-major); ``agents`` the
    agents' (x, y, heading), each (M, N); ``agent_half`` (N, 2) half lengths and widths.

    Pre-filters: the M steps are cut into chunks of 8; a (chunk, trajectory, agent) triple is
    examined only when the boxes' swept bounding boxes over the chunk come within the two box
    radii, and a step only when the centres do; the separating-axis test runs on what is left.
    """
    empty = (np.zeros(0, int),) * 3
    m, k = ego[0].shape
    n = agents[0].shape[1]
    if n == 0 or k == 0 or m == 0:
        return empty
    radius = EGO_RADIUS + np.hypot(agent_half[:, 0], agent_half[:, 1])  # (N,)
    n_chunks = -(-m // _CHUNK)
    m_pad = n_chunks * _CHUNK

    def chunked(a):  # (M, X) -> (chunks, 8, X); padded steps repeat the last one (their hits are dropped)
        out = np.empty((m_pad, a.shape[1]))
        out[:m] = a
        out[m:] = a[-1]
        return out.reshape(n_chunks, _CHUNK, a.shape[1])

    e = [chunked(a) for a in ego]
    g = [chunked(a) for a in agents]
    near = np.ones((n_chunks, k, n), dtype=bool)
    for ec, gc in zip(e[:2], g[:2]):
        near &= ec.min(1)[:, :, None] <= gc.max(1)[:, None, :] + radius
        near &= ec.max(1)[:, :, None] >= gc.min(1)[:, None, :] - radius
    cc, kk, nn = np.nonzero(near)
    if cc.size == 0:
        return empty
    ex, ey = e[0][cc, :, kk], e[1][cc, :, kk]  # (P, 8)
    gx, gy = g[0][cc, :, nn], g[1][cc, :, nn]  # (P, 8)
    dx, dy = gx - ex, gy - ey
    pi, li = np.nonzero(dx * dx + dy * dy <= (radius[nn] ** 2)[:, None])
    if pi.size == 0:
        return empty
    pc, pk, pn = cc[pi], kk[pi], nn[pi]
    e_pose = np.stack([ex[pi, li], ey[pi, li], e[2][pc, li, pk]], -1)
    g_pose = np.stack([gx[pi, li], gy[pi, li], g[2][pc, li, pn]], -1)
    hit = boxes_overlap(e_pose, (HALF_L, HALF_W), g_pose, agent_half[pn])
    mi = pc * _CHUNK + li
    hit &= mi < m
    return pk[hit], mi[hit], pn[hit]


def _time_major(poses: np.ndarray) -> tuple:
    """(x, y, heading) of poses (A, M, 3), each as an (M, A) array."""
    return tuple(poses[..., i].T for i in range(3))


def _first_hits(k_idx: np.ndarray, m_idx: np.ndarray, n_idx: np.ndarray, n_agents: int):
    """For each (k, n) pair among the hits, the smallest m: arrays ``(k, n, m)``."""
    if k_idx.size == 0:
        return k_idx, n_idx, m_idx
    key = k_idx * n_agents + n_idx
    order = np.lexsort((m_idx, key))
    key, m_sorted = key[order], m_idx[order]
    first = np.ones(len(key), dtype=bool)
    first[1:] = key[1:] != key[:-1]
    return key[first] // n_agents, key[first] % n_agents, m_sorted[first]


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
    times = t0 + dt * np.arange(t)
    ag = agent_states_at(scene.agent_poses, times).transpose(1, 0, 2)  # (T, N, 3)
    hk, hm, _ = overlap_hits(_time_major(ego_boxes(st)), tuple(ag[..., i] for i in range(3)), scene.agent_sizes / 2)
    out = np.zeros((k, t), dtype=bool)
    out[hk, hm] = True
    return out


def initial_contacts(scene, ag: np.ndarray) -> np.ndarray:
    """(N,) bool: the agents whose box touches the ego box at t = 0 (agents ``ag`` (N, M, 3) box
    poses at 0.1 s from t = 0; the ego at the origin, heading 0)."""
    out = np.zeros(len(scene.agents), dtype=bool)
    ego0 = ego_boxes(np.zeros((1, 1, 3)))
    out[overlap_hits(_time_major(ego0), _time_major(ag[:, :1]), scene.agent_sizes / 2)[2]] = True
    return out


def no_at_fault_collisions(scene, ag, keep, poses, speed, centers, corners, off_road):
    """NC (K,) and the first at-fault step (K,) (-1 if none)."""
    kk = len(poses)
    n_agents = len(scene.agents)
    types = scene.agent_types
    half = scene.agent_sizes / 2
    nc = np.ones(kk)
    collision_step = np.full(kk, -1)
    hk, hm, hn = overlap_hits(_time_major(centers), _time_major(ag[:, :N_STATES]), half)
    sel = keep[hn]
    pk, pn, pt = _first_hits(hk[sel], hm[sel], hn[sel], n_agents)
    if pk.size == 0:
        return nc, collision_step
    # An agent's "stopped" state is judged as it first appears: its first 0.1 s pose segment.
    first_speed = np.hypot(*(scene.agent_poses[:, 1, :2] - scene.agent_poses[:, 0, :2]).T) / DT
    static = types == "static"
    agent_stopped = static | (first_speed <= AGENT_STOPPED)
    a_p = ag[pn, pt]
    ego_stopped = speed[pk, pt] <= EGO_STOPPED
    behind = relative_angle(poses[pk, pt], a_p) > np.deg2rad(BEHIND_DEG)
    cc = corners[pk, pt]
    front = segment_box_overlap(cc[:, 0], cc[:, 3], a_p, half[pn])  # front bumper: FL - FR
    lateral_fault = in_several_lanes(scene, cc) | off_road[pk, pt]
    fault = ~ego_stopped & (agent_stopped[pn] | (~behind & (front | lateral_fault)))
    value = np.where(static[pn], STATIC_PENALTY, 0.0)
    np.minimum.at(nc, pk[fault], value[fault])
    step = np.full(kk, N_STATES)
    np.minimum.at(step, pk[fault], pt[fault])
    collision_step = np.where(step < N_STATES, step, -1)
    return nc, collision_step


def time_to_collision(scene, ag, keep, poses, speed, centers, corners, off_road, cos_h, sin_h, n_eval=N_STATES):
    """TTC (K,): ego boxes at steps 0 .. ``n_eval - 1`` (v1.1: all 41; v2: 32, t <= 3.1 s) moved
    forward by 0, 0.3, 0.6, 0.9 s at the current speed, agents at the matching time; the first hit
    of each agent in (step, offset) order decides."""
    k = len(poses)
    n_agents = len(scene.agents)
    ttc = np.ones(k)
    if k == 0:
        return ttc
    steps = np.asarray(TTC_STEPS)
    ns = len(steps)
    # Projected box centres, offset-major so that each chunk of the pre-filter is one offset:
    # rows s * n_eval + t, columns the K trajectories.
    m = n_eval
    shift = (steps * DT)[:, None, None]  # (offsets, 1, 1)
    c, vx, vy = centers[:, :m], (cos_h * speed)[:, :m], (sin_h * speed)[:, :m]
    proj_x = (c[..., 0].T[None] + vx.T[None] * shift).reshape(ns * m, k)
    proj_y = (c[..., 1].T[None] + vy.T[None] * shift).reshape(ns * m, k)
    proj_h = np.broadcast_to(c[..., 2].T[None], (ns, m, k)).reshape(ns * m, k)
    tidx = (steps[:, None] + np.arange(m)[None]).reshape(-1)  # the agents' step of each row
    agents = tuple(ag[:, tidx, i].T for i in range(3))
    hk, hm, hn = overlap_hits((proj_x, proj_y, proj_h), agents, scene.agent_sizes / 2)
    ht, hs = hm % m, hm // m
    sel = keep[hn] & (speed[hk, ht] >= TTC_MIN_SPEED)
    pk, pn, first = _first_hits(hk[sel], (ht * ns + hs)[sel], hn[sel], n_agents)
    if pk.size == 0:
        return ttc
    pt, ps = first // ns, first % ns
    ego_p = poses[pk, pt]
    ang = relative_angle(ego_p, ag[pn, pt + steps[ps]])
    ahead = ang < np.deg2rad(AHEAD_DEG)
    behind = ang > np.deg2rad(BEHIND_DEG)
    area = in_several_lanes(scene, corners[pk, pt]) | off_road[pk, pt] | in_intersection(scene, ego_p[:, :2])
    zero = ahead | (area & ~behind)
    ttc[pk[zero]] = 0.0
    return ttc
