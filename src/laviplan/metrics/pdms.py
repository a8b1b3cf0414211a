"""A fast, NAVSIM-v1.1-faithful PDM score on BEV scenes (:mod:`laviplan.data.scenes`).

``score_scene(scene, trajectories)`` scores K candidate trajectories ``(K, 8, 3)`` (x, y, heading
at t = 0.5 .. 4 s in the ego rear-axle frame) of one scene at once and returns arrays ``(K,)``
for ``nc, dac, ttc, ep, c, pdms`` with ``PDMS = NC * DAC * (5 TTC + 5 EP + 2 C) / 12``.

Pipeline, as NAVSIM v1.1 (REFERENCES.md section 5):

1. The start pose (0, 0, 0) is prepended and the poses are interpolated linearly to 10 Hz
   (41 states; headings along the short arc).
2. ``simulate=True``: each interpolation is tracked by nuPlan's LQR controller (longitudinal
   Q=10, R=1; lateral Q=diag(1, 10, 0), R=1; one-step formulation over a 1 s horizon; stopping
   controller below 0.2 m/s) driving a kinematic bicycle (Pacifica: wheelbase 3.089 m, rear axle
   to front bumper 4.049 m, to rear bumper 1.127 m, width 2.297 m; first-order lags 0.2 s on
   acceleration and 0.05 s on steering; Euler steps of 0.1 s). ``simulate=False`` scores the
   interpolation directly (speeds and accelerations by finite differences).
3. NC: ego boxes against agent boxes at every 0.1 s step. For each (trajectory, agent) only the
   first contact counts, as NAVSIM's bookkeeping does: it is not at fault when the ego is stopped
   (<= 0.05 m/s) or the agent is behind (> 150 deg from the ego heading); at fault when the agent
   is stopped (static objects always are) or the ego's front bumper touches it; a lateral contact
   is at fault only when the ego is in several lanes or off-road. At fault scores 0 against a
   vehicle, pedestrian or bicycle and 0.5 against a static object. Agents already touching the
   ego at t=0 are ignored.
4. DAC: 0 if any ego corner leaves the drivable area at any step.
5. TTC: at each step the ego box is moved forward at its current velocity by 0, 0.3, 0.6 and
   0.9 s and tested against the agents at the matching time (up to 4.9 s: agents are extrapolated
   at constant velocity past their 4 s log). Skipped when the ego speed is below 5e-3 m/s. The
   first hit of each agent decides: TTC 0 if the agent is ahead (within ``AHEAD_DEG`` of the
   heading) or the ego is in several lanes / off-road and the agent is not behind.
6. EP: route progress of the ego box centre (end minus start, clipped at 0), multiplied by the
   trajectory's NC*DAC, divided by max(its own, the reference's likewise). The reference (the
   scene's ``reference``, or the expert when null) is simulated and scored with the candidates.
   If that maximum is <= 5 m, EP = 1 (0 when NC*DAC = 0).
7. C: 1 only if, over the 41 (simulated) states, with Savitzky-Golay derivatives as NAVSIM:
   longitudinal acc in [-4.05, 2.40], |lateral acc| <= 4.89 (0 for the bicycle model),
   |jerk| <= 8.37, |longitudinal jerk| <= 4.13, |yaw rate| <= 0.95, |yaw acc| <= 1.93.

Deviations from NAVSIM (also in data_cards/navsim.md):

- no traffic lights (no red-light "agents"), no DDC (its weight is 0 in PDMS anyway);
- lanes for "ego in several lanes" are the scene's ``lanes`` polygons (a corner in more than one
  lane and no lane holding all four corners); with ``lanes: []`` the ego is never in several
  lanes; the drivable area is the scene's ``drivable_area`` polygons;
- the reference for EP is ``reference`` or, when null, the expert (NAVSIM uses PDM-Closed);
- the tracker's reference velocity and curvature come from finite differences of the 10 Hz
  interpolation (nuPlan fits them by regularised least squares); the initial steering angle is 0
  (the scene has no steering state);
- an agent's "stopped" test uses its speed at the contact step (from its poses).

Speed: numpy over K and time (one sequential loop over the 40 simulation steps, which is a
recurrence); collisions by separating-axis tests on the pairs that pass a distance pre-filter.
``scripts/bench_pdms.py`` measures trajectories per second.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from laviplan.metrics.geometry import (
    agent_speeds_at,
    agent_states_at,
    box_corners,
    boxes_overlap,
    polyline_project,
    segment_box_overlap,
    wrap_angle,
)

__all__ = [
    "EGO",
    "AHEAD_DEG",
    "BEHIND_DEG",
    "COMFORT_BOUNDS",
    "interpolate_trajectories",
    "simulate_trajectories",
    "comfort_metrics",
    "ego_boxes",
    "collision_overlap",
    "score_scene",
    "pdms_from_subscores",
]

DT = 0.1
N_STATES = 41
WHEELBASE = 3.089
FRONT, REAR, WIDTH = 4.049, 1.127, 2.297
EGO = {"wheelbase": WHEELBASE, "front": FRONT, "rear": REAR, "width": WIDTH}
HALF_L = (FRONT + REAR) / 2
HALF_W = WIDTH / 2
CENTER_OFFSET = FRONT - HALF_L  # rear axle -> box centre
EGO_RADIUS = float(np.hypot(HALF_L, HALF_W))

EGO_STOPPED = 5e-2  # m/s: collisions while the ego is slower are not at fault
AGENT_STOPPED = 5e-2
TTC_MIN_SPEED = 5e-3
BEHIND_DEG = 150.0
AHEAD_DEG = 20.0  # REFERENCES.md section 5 ("within 20 deg of heading")
TTC_STEPS = (0, 3, 6, 9)
PROGRESS_THRESHOLD = 5.0
STATIC_PENALTY = 0.5

COMFORT_BOUNDS = {
    "lon_acc": (-4.05, 2.40),
    "lat_acc": 4.89,
    "jerk": 8.37,
    "lon_jerk": 4.13,
    "yaw_rate": 0.95,
    "yaw_acc": 1.93,
}

# nuPlan LQR tracker settings.
_TRACK_HORIZON = 10
_Q_LON, _R_LON = 10.0, 1.0
_Q_LAT = np.array([1.0, 10.0, 0.0])
_R_LAT = 1.0
_STOP_GAIN, _STOP_V = 0.5, 0.2
_TAU_ACC, _TAU_STEER = 0.2, 0.05
_MAX_STEER = np.pi / 3


# --------------------------------------------------------------------------- trajectories


def _as_trajectories(trajectories) -> np.ndarray:
    t = np.asarray(trajectories, dtype=np.float64)
    if t.ndim == 2:
        t = t[None]
    if t.ndim != 3 or t.shape[1:] != (8, 3):
        raise ValueError(f"trajectories must be (K, 8, 3), got shape {t.shape}")
    if not np.isfinite(t).all():
        raise ValueError("trajectories contain NaN or inf")
    return t


def interpolate_trajectories(trajectories) -> np.ndarray:
    """(K, 8, 3) poses at 0.5 s -> (K, 41, 3) at 0.1 s from t=0 (start pose prepended).

    >>> t = np.stack([np.arange(1, 9) * 2.0, np.zeros(8), np.zeros(8)], 1)
    >>> interpolate_trajectories(t)[0, :3, 0].round(3).tolist()
    [0.0, 0.4, 0.8]
    """
    t = _as_trajectories(trajectories)
    k = len(t)
    full = np.concatenate([np.zeros((k, 1, 3)), t], axis=1)  # (K, 9, 3)
    h = np.unwrap(full[..., 2], axis=1)
    u = np.arange(N_STATES) / 5.0
    i = np.minimum(np.floor(u).astype(int), 7)
    w = (u - i)[None, :]
    out = np.empty((k, N_STATES, 3))
    out[..., 0] = full[:, i, 0] * (1 - w) + full[:, i + 1, 0] * w
    out[..., 1] = full[:, i, 1] * (1 - w) + full[:, i + 1, 1] * w
    out[..., 2] = wrap_angle(h[:, i] * (1 - w) + h[:, i + 1] * w)
    return out


def simulate_trajectories(ref: np.ndarray, v0: float, a0: float = 0.0) -> dict[str, np.ndarray]:
    """Track (K, 41, 3) reference states with the LQR + kinematic bicycle; returns (K, 41) arrays
    ``x, y, heading, v, a, steer, yaw_rate`` (rear-axle states, t = 0 .. 4 s)."""
    ref = np.asarray(ref, dtype=np.float64)
    k, n = ref.shape[:2]
    # Reference speed and curvature of the 40 segments of the interpolation (nuPlan fits them by
    # regularised least squares; finite differences here). As nuPlan's BatchLQRTracker, the
    # lookahead index is clamped to the last segment and the curvature window is padded with it.
    hr = np.unwrap(ref[..., 2], axis=1)
    d = np.diff(ref[..., :2], axis=1)
    seg_v = (d[..., 0] * np.cos(hr[:, :-1]) + d[..., 1] * np.sin(hr[:, :-1])) / DT  # (K, n-1)
    ds = np.hypot(d[..., 0], d[..., 1])
    dh = np.diff(hr, axis=1)
    kappa = np.where(ds > 1e-3, dh / np.maximum(ds, 1e-3), 0.0)
    kappa = np.where(seg_v < 0, -kappa, kappa)
    kappa = np.concatenate([kappa, np.repeat(kappa[:, -1:], _TRACK_HORIZON, axis=1)], axis=1)

    # The lateral LQR rolls the error state [lateral, heading, steering] forward 10 steps with the
    # velocity profile v_m = v + a_cmd*DT*m and the reference curvatures. Every term of that
    # rollout is a quadratic form in (v, w = a_cmd*DT) with constant or per-step coefficients,
    # precomputed here, so each simulation step is a handful of (K,) operations.
    nh = _TRACK_HORIZON
    m = np.arange(nh, dtype=np.float64)
    q = DT / WHEELBASE
    s1, s2 = m.sum(), (m**2).sum()
    t1, t2 = (m * (m - 1) / 2).sum(), (m * m * (m - 1) / 2).sum()
    u1 = ((m - 1) * m * (2 * m - 1) / 6).sum()
    u2 = (m * (m - 1) * m * (2 * m - 1) / 6).sum()
    cn1, cn2 = nh, nh * (nh - 1) / 2  # C_N = q (v cn1 + w cn2)
    dn1, dn2 = nh * (nh - 1) / 2, (nh - 1) * nh * (2 * nh - 1) / 6  # D_N = q (v dn1 + w dn2)
    # Windowed curvature sums: K0[m] = sum_{j<m} kappa_j, K1[m] = sum_{j<m} j kappa_j and their
    # sums over m, as dot products of each 10-step window with fixed weights.
    tri = (nh - 1) * nh / 2 - m * (m + 1) / 2  # sum_{m'=j+1}^{N-1} m'
    weights = np.stack([nh - 1 - m, m * (nh - 1 - m), tri, m * tri, np.ones(nh), m], axis=1)
    win = np.lib.stride_tricks.sliding_window_view(kappa, nh, axis=1)[:, : n - 1]  # (K, n-1, 10)
    sums = np.ascontiguousarray((win @ weights).transpose(2, 1, 0))  # (6, n-1, K), time-major
    p0, p12, p3 = sums[0], sums[1] + sums[2], sums[3]
    k0n, k1n = sums[4], sums[5]
    # Time-major reference arrays (rows are contiguous).
    xr, yr = np.ascontiguousarray(ref[..., 0].T), np.ascontiguousarray(ref[..., 1].T)
    hrt = np.ascontiguousarray(hr.T)
    ch, sh = np.cos(hrt), np.sin(hrt)
    v_ref_t = np.ascontiguousarray(seg_v[:, np.minimum(np.arange(n - 1) + nh, n - 2)].T)  # (n-1, K)
    qa, qh = _Q_LAT[0], _Q_LAT[1]
    b_lon = nh * DT
    gain_lon = (b_lon * _Q_LON) / (b_lon**2 * _Q_LON + _R_LON)
    alpha_a = DT / (DT + _TAU_ACC)
    alpha_s = DT / (DT + _TAU_STEER)
    c_vc = (q * s1, q * (t1 + s2), q * t2)
    c_ey = (DT**2 * q * t1, DT**2 * q * (u1 + t2), DT**2 * q * u2)
    two_pi = 2 * np.pi

    x = np.zeros(k)
    y = np.zeros(k)
    h = np.zeros(k)
    v = np.full(k, float(v0))
    a = np.full(k, float(a0))
    steer = np.zeros(k)
    yaw = v * np.tan(steer) / WHEELBASE
    keys = ("x", "y", "heading", "v", "a", "steer", "yaw_rate")
    rows = {key: np.empty((n, k)) for key in keys}
    for key, val in zip(keys, (x, y, h, v, a, steer, yaw)):
        rows[key][0] = val
    for i in range(n - 1):
        # Longitudinal: one-step LQR towards the reference speed 1 s ahead (or the stopper).
        v_ref = v_ref_t[i]
        stop = (v_ref <= _STOP_V) & (v <= _STOP_V)
        acc_cmd = np.where(stop, _STOP_GAIN, gain_lon) * (v_ref - v)
        # Lateral: error state w.r.t. the reference pose at step i.
        ey = ch[i] * (y - yr[i]) - sh[i] * (x - xr[i])
        eh = (h - hrt[i] + np.pi) % two_pi - np.pi
        w = acc_cmd * DT
        vv, vw, ww = v * v, v * w, w * w
        sum_v = nh * v + w * s1
        sum_vc = c_vc[0] * vv + c_vc[1] * vw + c_vc[2] * ww
        sum_vg = DT * (vv * p0[i] + vw * p12[i] + ww * p3[i])
        x_ey = ey + DT * (eh * sum_v + steer * sum_vc - sum_vg)
        x_eh = eh + steer * q * (v * cn1 + w * cn2) - DT * (v * k0n[i] + w * k1n[i])
        x_eh = (x_eh + np.pi) % two_pi - np.pi
        b_ey = c_ey[0] * vv + c_ey[1] * vw + c_ey[2] * ww
        b_eh = DT * q * (v * dn1 + w * dn2)
        steer_rate_cmd = (qa * b_ey * x_ey + qh * b_eh * x_eh) / (qa * b_ey * b_ey + qh * b_eh * b_eh + _R_LAT)
        steer_rate_cmd[stop] = 0.0  # the stopping controller does not steer (sign folded below)
        # Kinematic bicycle with first-order actuator lags, Euler step (old v, heading, steering).
        a = a + alpha_a * (acc_cmd - a)
        x = x + v * np.cos(h) * DT
        y = y + v * np.sin(h) * DT
        h = h + yaw * DT  # unwrapped inside the loop, wrapped on output
        v = v + a * DT
        steer = np.clip(steer - alpha_s * DT * steer_rate_cmd, -_MAX_STEER, _MAX_STEER)
        yaw = v * np.tan(steer) / WHEELBASE
        for key, val in zip(keys, (x, y, h, v, a, steer, yaw)):
            rows[key][i + 1] = val
    out = {key: rows[key].T for key in keys}
    out["heading"] = wrap_angle(out["heading"])
    return out


def _kinematics_from_poses(states: np.ndarray, v0: float, a0: float) -> dict[str, np.ndarray]:
    """``simulate=False``: speeds and accelerations of the interpolated poses."""
    d = np.diff(states[..., :2], axis=1)
    v = np.concatenate(
        [np.full((len(states), 1), float(v0)),
         (d[..., 0] * np.cos(states[:, :-1, 2]) + d[..., 1] * np.sin(states[:, :-1, 2])) / DT],
        axis=1,
    )
    a = np.gradient(v, DT, axis=1)
    a[:, 0] = a0
    return {"x": states[..., 0], "y": states[..., 1], "heading": states[..., 2], "v": v, "a": a}


# --------------------------------------------------------------------------- comfort


@lru_cache(maxsize=32)
def _savgol_matrix(n: int, window: int, poly: int, deriv: int, delta: float) -> np.ndarray:
    """(n, n) operator of a Savitzky-Golay filter with polynomial edge fits (scipy's 'interp')."""
    window = min(window, n)
    m = np.zeros((n, n))
    fact = float(np.prod(np.arange(1, deriv + 1))) if deriv else 1.0
    for i in range(n):
        start = int(np.clip(i - window // 2, 0, n - window))
        tau = np.arange(start, start + window) - i
        vander = np.vander(tau.astype(np.float64), poly + 1, increasing=True)
        m[i, start : start + window] = np.linalg.pinv(vander)[deriv] * fact / delta**deriv
    return m


def _savgol(y: np.ndarray, window: int, poly: int, deriv: int = 0) -> np.ndarray:
    return y @ _savgol_matrix(y.shape[-1], window, poly, deriv, DT).T


def comfort_metrics(states: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """NAVSIM's six comfort signals (K, T) from states with ``a`` and ``heading`` (lateral acc is
    0 for the kinematic bicycle)."""
    lon_acc = np.round(_savgol(states["a"], 8, 2), 8)
    heading = np.unwrap(states["heading"], axis=1)
    return {
        "lon_acc": lon_acc,
        "lat_acc": np.zeros_like(lon_acc),
        "jerk": np.round(_savgol(np.abs(lon_acc), 15, 2, 1), 8),
        "lon_jerk": np.round(_savgol(lon_acc, 15, 2, 1), 8),
        "yaw_rate": np.round(_savgol(heading, 15, 2, 1), 8),
        "yaw_acc": np.round(_savgol(heading, 15, 3, 2), 8),
    }


def _comfortable(states: dict[str, np.ndarray]) -> np.ndarray:
    m = comfort_metrics(states)
    lo, hi = COMFORT_BOUNDS["lon_acc"]
    ok = ((m["lon_acc"] >= lo) & (m["lon_acc"] <= hi)).all(1)
    for key in ("lat_acc", "jerk", "lon_jerk", "yaw_rate", "yaw_acc"):
        ok &= (np.abs(m[key]) <= COMFORT_BOUNDS[key]).all(1)
    return ok.astype(np.float64)


# --------------------------------------------------------------------------- geometry


def ego_boxes(states) -> np.ndarray:
    """Ego box centre poses (..., 3) from rear-axle states (..., 3)."""
    s = np.asarray(states, dtype=np.float64)
    c = s.copy()
    c[..., 0] += CENTER_OFFSET * np.cos(s[..., 2])
    c[..., 1] += CENTER_OFFSET * np.sin(s[..., 2])
    return c


def _overlap_hits(ego_c: np.ndarray, agents: np.ndarray, agent_half: np.ndarray):
    """Where ego boxes (K, M, 3) overlap agent boxes (M, N, 3) (half sizes (N, 2)): the index
    arrays ``(k, m, n)`` of every touching triple (sparse; the boxes touch or intersect).

    Pre-filters: a (trajectory, agent) pair is examined only when their swept bounding boxes come
    within the two box radii, and a step only when the centres do; the separating-axis test runs
    on what is left.
    """
    empty = (np.zeros(0, int),) * 3
    k, m = ego_c.shape[:2]
    n = agents.shape[1]
    if n == 0 or k == 0:
        return empty
    radius = EGO_RADIUS + np.hypot(agent_half[:, 0], agent_half[:, 1])  # (N,)
    ex, ey = ego_c[..., 0], ego_c[..., 1]  # per-column reductions are much faster than [..., :2]
    e_lo = np.stack([ex.min(1), ey.min(1)], -1)  # (K, 2)
    e_hi = np.stack([ex.max(1), ey.max(1)], -1)
    ax, ay = agents[..., 0], agents[..., 1]
    a_lo = np.stack([ax.min(0), ay.min(0)], -1)  # (N, 2)
    a_hi = np.stack([ax.max(0), ay.max(0)], -1)
    r = radius[None, :, None]
    near = ((e_lo[:, None] <= a_hi[None] + r) & (e_hi[:, None] >= a_lo[None] - r)).all(-1)
    kk, nn = np.nonzero(near)
    if kk.size == 0:
        return empty
    e = ego_c[kk]  # (P, M, 3)
    a = agents[:, nn].transpose(1, 0, 2)  # (P, M, 3)
    dist = np.hypot(a[..., 0] - e[..., 0], a[..., 1] - e[..., 1])
    pi, mi = np.nonzero(dist <= radius[nn][:, None])
    if pi.size == 0:
        return empty
    hit = boxes_overlap(e[pi, mi], (HALF_L, HALF_W), a[pi, mi], agent_half[nn[pi]])
    return kk[pi[hit]], mi[hit], nn[pi[hit]]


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
    hk, hm, _ = _overlap_hits(ego_boxes(st), ag, scene.agent_sizes / 2)
    out = np.zeros((k, t), dtype=bool)
    out[hk, hm] = True
    return out


# --------------------------------------------------------------------------- scoring


def _lane_flags(scene, corners: np.ndarray) -> np.ndarray:
    """'Ego in several lanes' for boxes (M, 4, 2): a corner in > 1 lane and no lane with all 4."""
    import shapely

    m = len(corners)
    if m == 0 or not scene.lanes:
        return np.zeros(m, dtype=bool)
    flat = corners.reshape(-1, 2)
    inside = np.stack([shapely.intersects_xy(p, flat[:, 0], flat[:, 1]) for p in scene.lane_polygons])
    inside = inside.reshape(len(scene.lanes), m, 4)
    touched = inside.any(-1).sum(0) > 1
    whole = inside.all(-1).any(0)
    return touched & ~whole


def _relative_angle(ego_pose: np.ndarray, point: np.ndarray) -> np.ndarray:
    ang = np.arctan2(point[..., 1] - ego_pose[..., 1], point[..., 0] - ego_pose[..., 0])
    return np.abs(wrap_angle(ang - ego_pose[..., 2]))


def pdms_from_subscores(nc, dac, ttc, ep, c):
    """``NC * DAC * (5 TTC + 5 EP + 2 C) / 12``, elementwise.

    >>> float(pdms_from_subscores(0.5, 1.0, 0.0, 1.0, 1.0))
    0.2916666666666667
    """
    return np.asarray(nc) * np.asarray(dac) * (5 * np.asarray(ttc) + 5 * np.asarray(ep) + 2 * np.asarray(c)) / 12


def score_scene(scene, trajectories, simulate: bool = True, details: bool = False) -> dict[str, Any]:
    """PDM sub-scores of K candidate trajectories (K, 8, 3) in one scene; each value is (K,).

    Keys ``nc, dac, ttc, ep, c, pdms``; with ``details=True`` also ``states`` (the simulated or
    interpolated (K, 41, 3) rear-axle states), ``collision_step`` (K,) (first at-fault step, -1
    if none), ``progress`` (K,) in metres and ``off_road`` (K, 41).

    >>> from laviplan.data.scenes import Scene, example_scene_dict
    >>> s = Scene.model_validate(example_scene_dict())
    >>> {k: float(v[0]) for k, v in score_scene(s, [s.expert]).items()}
    {'nc': 1.0, 'dac': 1.0, 'ttc': 1.0, 'ep': 1.0, 'c': 1.0, 'pdms': 1.0}
    """
    import shapely

    cand = _as_trajectories(trajectories)
    k = len(cand)
    allt = np.concatenate([cand, scene.reference_array[None]], axis=0)  # reference scored last
    kk = k + 1
    ref = interpolate_trajectories(allt)
    v0 = float(scene.ego.velocity[0])
    a0 = float(scene.ego.acceleration[0])
    st = simulate_trajectories(ref, v0, a0) if simulate else _kinematics_from_poses(ref, v0, a0)
    poses = np.stack([st["x"], st["y"], st["heading"]], axis=-1)  # (K+1, 41, 3)
    speed = np.abs(st["v"])
    centers = ego_boxes(poses)
    corners = box_corners(poses, HALF_L, HALF_W, CENTER_OFFSET)  # (K+1, 41, 4, 2)

    # DAC.
    flat = corners.reshape(-1, 2)
    on_road = shapely.intersects_xy(scene.drivable_union, flat[:, 0], flat[:, 1]).reshape(kk, N_STATES, 4)
    off_road = ~on_road.all(-1)
    dac = (~off_road.any(1)).astype(np.float64)

    nc = np.ones(kk)
    ttc = np.ones(kk)
    collision_step = np.full(kk, -1)
    n_agents = len(scene.agents)
    if n_agents:
        types = scene.agent_types
        half = scene.agent_sizes / 2
        times = DT * np.arange(N_STATES + TTC_STEPS[-1])
        ag = agent_states_at(scene.agent_poses, times)  # (N, 50, 3)
        ag_speed = agent_speeds_at(scene.agent_poses, times)  # (N, 50)
        ag_t = ag.transpose(1, 0, 2)  # (50, N, 3)
        # Agents touching the ego at t=0 are ignored (NAVSIM's initially collided tracks).
        initial = np.zeros(n_agents, dtype=bool)
        initial[_overlap_hits(centers[:1, :1], ag_t[:1], half)[2]] = True

        # ---- NC: the first contact of each (trajectory, agent) decides.
        hk, hm, hn = _overlap_hits(centers, ag_t[:N_STATES], half)
        keep = ~initial[hn]
        pk, pn, pt = _first_hits(hk[keep], hm[keep], hn[keep], n_agents)
        if pk.size:
            ego_p = poses[pk, pt]
            a_p = ag[pn, pt]
            ego_stopped = speed[pk, pt] <= EGO_STOPPED
            agent_stopped = (types[pn] == "static") | (ag_speed[pn, pt] <= AGENT_STOPPED)
            behind = _relative_angle(ego_p, a_p) > np.radians(BEHIND_DEG)
            cc = corners[pk, pt]
            front = segment_box_overlap(cc[:, 0], cc[:, 3], a_p, half[pn])
            lateral_fault = _lane_flags(scene, cc) | off_road[pk, pt]
            fault = ~ego_stopped & (agent_stopped | (~behind & (front | lateral_fault)))
            value = np.where(types[pn] == "static", STATIC_PENALTY, 0.0)
            np.minimum.at(nc, pk[fault], value[fault])
            step = np.full(kk, N_STATES)
            np.minimum.at(step, pk[fault], pt[fault])
            collision_step = np.where(step < N_STATES, step, -1)

        # ---- TTC: ego boxes moved forward by s*0.1 s at the current velocity, agents at t+s;
        # the first hit of each agent in (t, s) order decides.
        steps = np.asarray(TTC_STEPS)
        ns = len(steps)
        dxy = np.stack([np.cos(poses[..., 2]) * st["v"], np.sin(poses[..., 2]) * st["v"]], -1)
        proj = np.repeat(centers[:, :, None], ns, axis=2)  # (K+1, 41, 4, 3)
        proj[..., :2] += dxy[:, :, None] * (steps * DT)[None, None, :, None]
        tidx = np.arange(N_STATES)[:, None] + steps[None]  # (41, 4)
        hk, hm, hn = _overlap_hits(proj.reshape(kk, N_STATES * ns, 3), ag_t[tidx].reshape(N_STATES * ns, n_agents, 3), half)
        keep = ~initial[hn] & (speed[hk, hm // ns] >= TTC_MIN_SPEED)
        pk, pn, first = _first_hits(hk[keep], hm[keep], hn[keep], n_agents)
        if pk.size:
            pt, ps = first // ns, first % ns
            ego_p = poses[pk, pt]
            a_p = ag[pn, pt + steps[ps]]
            ang = _relative_angle(ego_p, a_p)
            ahead = ang < np.radians(AHEAD_DEG)
            behind = ang > np.radians(BEHIND_DEG)
            several = _lane_flags(scene, corners[pk, pt]) | off_road[pk, pt]
            zero = ahead | (several & ~behind)
            ttc[pk[zero]] = 0.0

    # ---- EP
    route = scene.route_array
    start = polyline_project(route, centers[:1, 0, :2])[0]
    end = polyline_project(route, centers[:, -1, :2])
    progress = np.clip(end - start, 0.0, None)
    multi = nc * dac
    raw = progress * multi
    best = np.maximum(raw[:k], raw[k])
    ep = np.where(best > PROGRESS_THRESHOLD, raw[:k] / np.maximum(best, 1e-9), np.where(multi[:k] > 0, 1.0, 0.0))

    c = _comfortable(st)
    out: dict[str, Any] = {
        "nc": nc[:k],
        "dac": dac[:k],
        "ttc": ttc[:k],
        "ep": ep,
        "c": c[:k],
    }
    out["pdms"] = pdms_from_subscores(out["nc"], out["dac"], out["ttc"], out["ep"], out["c"])
    if details:
        out.update(states=poses[:k], collision_step=collision_step[:k], progress=progress[:k],
                   off_road=off_road[:k], reference_states=poses[k])
    return out
