"""NAVSIM v1.1's PDM score on BEV scenes (:mod:`laviplan.data.scenes`), vectorised over K candidates.

``score_scene(scene, trajectories)`` scores K candidate trajectories ``(K, 8, 3)`` (x, y, heading
at t = 0.5 .. 4 s in the ego rear-axle frame) of one scene at once and returns arrays ``(K,)``
for ``nc, dac, ttc, ep, c, pdms`` with ``PDMS = NC * DAC * (5 TTC + 5 EP + 2 C) / 12``. Each
candidate is scored together with the scene's reference only, as NAVSIM scores each prediction
with the PDM-Closed trajectory: candidates never normalise one another.

The pipeline follows NAVSIM v1.1's ``pdm_score`` (simulator, scorer and comfort metrics):

1. The start pose (0, 0, 0) is prepended and the poses are interpolated linearly to 10 Hz
   (41 states; headings unwrapped, then interpolated).
2. ``simulate=True``: each interpolation is tracked by nuPlan's batch LQR tracker driving a
   kinematic bicycle. Reference speed and curvature are fitted to the 41 poses by regularised
   least squares (jerk penalty 1e-4, curvature-rate penalty 1e-2, initial-curvature penalty
   1e-10); the longitudinal LQR (Q 10, R 1) tracks the fitted speed 1 s ahead, the lateral LQR
   (Q diag(1, 10, 0), R 1) the lateral and heading error over a 10-step (1 s) rollout of the
   fitted curvatures; a proportional stopping controller (gain 0.5, no steering) takes over when
   both the reference and the ego speed are <= 0.2 m/s. The bicycle is the nuPlan Pacifica
   (wheelbase 3.089 m, rear axle to front bumper 4.049 m, to rear bumper 1.127 m, width
   2.297 m) with first-order lags of 0.2 s on acceleration and 0.05 s on steering, steering
   clipped to +-pi/3, Euler steps of 0.1 s. It starts from the scene's ego velocity, acceleration
   and steering angle. ``simulate=False`` scores the interpolation directly (speeds and
   accelerations by finite differences).
3. NC: ego boxes against agent boxes at every 0.1 s step; the first contact of each
   (trajectory, agent) decides. Not at fault when the ego is stopped (speed <= 0.05 m/s);
   otherwise at fault when the agent is stopped (static objects always are; an agent is judged
   as it first appears, i.e. on its speed over its first 0.1 s pose segment, not at contact);
   otherwise not at fault when the agent is behind (its centre more than 150 deg from the ego
   heading, seen from the ego rear axle); otherwise at fault when the ego's front bumper touches
   it, or, for a lateral contact, when the ego is in several lanes or off-road. At fault scores 0
   against a vehicle, pedestrian or bicycle and 0.5 against a static object. Agents touching the
   ego at t=0 are scored like any other (``ignore_initial_contacts=True`` drops them instead).
   The ego's speed, here and in TTC, is the norm of its velocity state (the scene's [vx, vy] at
   t=0, the bicycle's speed after).
4. Areas (per step, from the four ego corners, strictly inside a polygon): off-road when a
   corner lies in no drivable polygon (``drivable_area`` and ``intersections``); in several lanes
   when corners lie in more than one lane polygon and no lane holds all four. DAC = 0 when the
   ego is off-road at any step.
5. TTC: at each step whose ego speed is >= 5e-3 m/s, the ego box is moved forward along its
   heading at its current speed by 0, 0.3, 0.6 and 0.9 s and tested against the agents at the
   matching time (agents past 4 s move on at constant velocity). The first hit of each agent in
   (step, offset) order decides: TTC = 0 when the agent's centre is ahead of the ego rear axle
   (< 30 deg from the heading), or when it is not behind (<= 150 deg) and the ego is in several
   lanes, off-road, or has its rear axle inside an intersection polygon.
6. EP: progress of the ego box centre along the route (end minus start projection, clipped at
   0), times NC * DAC, divided by the larger of that and the reference's likewise; when that
   maximum is <= 5 m, EP = 1 (0 where NC * DAC = 0).
7. C: 1 only if all six comfort signals of the 41 states lie strictly inside NAVSIM's bounds
   (Savitzky-Golay filters as NAVSIM v1.1 computes them, see :func:`comfort_metrics`).

Deviations from NAVSIM v1.1 (measured effects in data_cards/navsim.md):

- no driving-direction compliance (DDC; its weight in PDMS is 0); no traffic lights (NAVSIM
  v1.1's metric-cache observations hold none either);
- the drivable area, lanes and intersections are the scene's polygons; polygons with holes are
  filled;
- EP's reference is the scene's ``reference`` or, when null, the expert (NAVSIM: PDM-Closed),
  given as 8 poses and interpolated like a candidate (NAVSIM samples PDM-Closed at 0.1 s);
- an agent's "stopped" test uses its first pose segment (NAVSIM: the logged velocity); agents
  past 4 s are extrapolated at constant velocity (NAVSIM: logged up to 5 s).

Speed: numpy over K and time; one sequential loop over the 40 simulation steps (a recurrence),
whose lateral LQR is folded into a handful of (K,) operations per step; the least-squares
speed fit is one fixed 40 x 40 matrix for all trajectories, the curvature fit a tridiagonal
solve vectorised over K; collisions by separating-axis tests on the pairs that pass a distance
pre-filter. ``scripts/bench_pdms.py`` measures trajectories per second.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from laviplan.metrics.geometry import (
    agent_states_at,
    boxes_overlap,
    polyline_project,
    segment_box_overlap,
)

__all__ = [
    "EGO",
    "AHEAD_DEG",
    "BEHIND_DEG",
    "COMFORT_BOUNDS",
    "check_trajectories",
    "interpolate_trajectories",
    "tracker_reference_profiles",
    "simulate_trajectories",
    "comfort_metrics",
    "ego_boxes",
    "collision_overlap",
    "score_scene",
    "pdms_from_subscores",
]

DT = 0.1
N_STATES = 41
N_POSES = 8
WHEELBASE = 3.089
FRONT, REAR, WIDTH = 4.049, 1.127, 2.297
EGO = {"wheelbase": WHEELBASE, "front": FRONT, "rear": REAR, "width": WIDTH}
HALF_L = (FRONT + REAR) / 2
HALF_W = WIDTH / 2
CENTER_OFFSET = FRONT - HALF_L  # rear axle -> box centre
EGO_RADIUS = float(np.hypot(HALF_L, HALF_W))

EGO_STOPPED = 5e-2  # m/s: collisions while the ego is this slow are not at fault
AGENT_STOPPED = 5e-2  # m/s: nuPlan's is_track_stopped threshold
TTC_MIN_SPEED = 5e-3  # m/s: TTC is not checked at steps where the ego is slower
AHEAD_DEG = 30.0  # nuPlan's is_agent_ahead default
BEHIND_DEG = 150.0  # nuPlan's is_agent_behind default
TTC_STEPS = (0, 3, 6, 9)  # 0, 0.3, 0.6, 0.9 s
PROGRESS_THRESHOLD = 5.0
STATIC_PENALTY = 0.5

#: Strict bounds: a signal passes when lo < value < hi at every state.
COMFORT_BOUNDS = {
    "lon_acc": (-4.05, 2.40),
    "lat_acc": (-4.89, 4.89),
    "jerk": (-8.37, 8.37),
    "lon_jerk": (-4.13, 4.13),
    "yaw_rate": (-0.95, 0.95),
    "yaw_acc": (-1.93, 1.93),
}

# nuPlan / NAVSIM batch LQR tracker and kinematic bicycle settings.
_TRACK_HORIZON = 10
_Q_LON, _R_LON = 10.0, 1.0
_Q_LAT = np.array([1.0, 10.0, 0.0])
_R_LAT = 1.0
_JERK_PENALTY = 1e-4
_CURVATURE_RATE_PENALTY = 1e-2
_INITIAL_CURVATURE_PENALTY = 1e-10
_STOP_GAIN, _STOP_V = 0.5, 0.2
_TAU_ACC, _TAU_STEER = 0.2, 0.05
_MAX_STEER = np.pi / 3


# --------------------------------------------------------------------------- trajectories


def _principal(a: np.ndarray) -> np.ndarray:
    """Angles to [-pi, pi) (nuPlan's ``principal_value``), without trigonometric functions."""
    return a - 2 * np.pi * np.floor((a + np.pi) / (2 * np.pi))


def check_trajectories(trajectories) -> tuple[np.ndarray, list[str | None]]:
    """Candidates as a (K, 8, 3) float array and, per candidate, why it cannot be scored (or None).

    Accepts a (K, 8, 3) array, one (8, 3) trajectory, or a sequence of K per-candidate arrays
    (which may differ in shape). A candidate is unscorable when it is not numeric, not (8, 3),
    or holds NaN or inf; its rows in the returned array are zeros. Never raises.

    >>> arr, why = check_trajectories([np.zeros((8, 3)), np.zeros((7, 3)), np.full((8, 3), np.nan)])
    >>> arr.shape, why
    ((3, 8, 3), [None, 'shape (7, 3), expected (8, 3)', 'contains NaN or inf'])
    """
    items: list[Any]
    try:
        arr = np.asarray(trajectories, dtype=np.float64)
    except (TypeError, ValueError):
        arr = None
    if arr is not None and arr.ndim == 3 and arr.shape[1:] == (N_POSES, 3):  # the common case, vectorised
        finite = np.isfinite(arr).all(axis=(1, 2))
        if finite.all():
            return arr, [None] * len(arr)
        return np.where(finite[:, None, None], arr, 0.0), [None if f else "contains NaN or inf" for f in finite]
    if arr is not None and arr.ndim == 2:
        items = [arr]
    elif arr is not None and arr.ndim >= 3:
        items = list(arr)
    elif isinstance(trajectories, (list, tuple)) or (arr is None and hasattr(trajectories, "__len__")):
        items = list(trajectories)
    else:
        items = [trajectories]
    out = np.zeros((len(items), N_POSES, 3))
    reasons: list[str | None] = []
    for i, item in enumerate(items):
        try:
            t = np.asarray(item, dtype=np.float64)
        except (TypeError, ValueError):
            reasons.append("not a numeric array")
            continue
        if t.shape != (N_POSES, 3):
            reasons.append(f"shape {t.shape}, expected ({N_POSES}, 3)")
        elif not np.isfinite(t).all():
            reasons.append("contains NaN or inf")
        else:
            out[i] = t
            reasons.append(None)
    return out, reasons


def _as_trajectories(trajectories) -> np.ndarray:
    arr, reasons = check_trajectories(trajectories)
    bad = [i for i, r in enumerate(reasons) if r is not None]
    if bad:
        more = f" (+{len(bad) - 1} more)" if len(bad) > 1 else ""
        raise ValueError(f"trajectories must be (K, 8, 3) finite poses: trajectory {bad[0]}: {reasons[bad[0]]}{more}")
    return arr


def interpolate_trajectories(trajectories) -> np.ndarray:
    """(K, 8, 3) poses at 0.5 s -> (K, 41, 3) at 0.1 s from t=0 (start pose prepended).

    >>> t = np.stack([np.arange(1, 9) * 2.0, np.zeros(8), np.zeros(8)], 1)
    >>> interpolate_trajectories(t)[0, :3, 0].round(3).tolist()
    [0.0, 0.4, 0.8]
    """
    t = _as_trajectories(trajectories)
    full = np.concatenate([np.zeros((len(t), 1, 3)), t], axis=1)  # (K, 9, 3)
    weights = _interpolation_weights()
    out = np.empty((len(t), N_STATES, 3))
    out[..., 0] = full[..., 0] @ weights
    out[..., 1] = full[..., 1] @ weights
    out[..., 2] = _principal(np.unwrap(full[..., 2], axis=1) @ weights)
    return out


@lru_cache(maxsize=1)
def _interpolation_weights() -> np.ndarray:
    """(9, 41) linear-interpolation weights from the poses at 0, 0.5, .., 4 s to 0, 0.1, .., 4 s."""
    u = np.arange(N_STATES) / 5.0
    i = np.minimum(np.floor(u).astype(int), N_POSES - 1)
    w = u - i
    out = np.zeros((N_POSES + 1, N_STATES))
    out[i, np.arange(N_STATES)] = 1 - w
    out[i + 1, np.arange(N_STATES)] += w
    out.flags.writeable = False
    return out


# --------------------------------------------------------------------------- tracker


@lru_cache(maxsize=8)
def _speed_fit_matrix(m: int, dt: float = DT, jerk_penalty: float = _JERK_PENALTY) -> np.ndarray:
    """(m, m) map from the m pose displacements along the heading to the fitted speed profile.

    nuPlan's fit has the unknowns ``[v_0, a_0 .. a_{m-2}]``, speeds ``v_j = v_0 + dt * sum_{i<j}
    a_i`` and displacements ``dt * v_j * (cos h_j, sin h_j)``, with a penalty on the differences
    of consecutive accelerations (jerk). As ``cos^2 + sin^2 = 1`` its normal equations do not
    depend on the headings: the fit is this fixed matrix applied to the displacements projected
    on the headings.
    """
    integrate = np.tril(np.ones((m, m))) * dt
    integrate[:, 0] = 1.0  # speed profile = integrate @ [v_0, a_0, ...]
    displace = dt * integrate
    rows = np.arange(m - 2)
    jerk = np.zeros((m - 2, m))
    jerk[rows, rows + 1] = -1.0
    jerk[rows, rows + 2] = 1.0
    normal = displace.T @ displace + jerk_penalty * jerk.T @ jerk
    out = integrate @ np.linalg.pinv(normal) @ displace.T
    out.flags.writeable = False
    return out


def _fit_curvature(heading_change: np.ndarray, speed: np.ndarray, dt: float = DT) -> np.ndarray:
    """Curvature profiles (K, m) from heading changes and fitted speeds (K, m).

    nuPlan's fit: unknowns ``[kappa_0, kappa_rate_0 .. kappa_rate_{m-2}]``, heading changes
    ``dt * v_j * kappa_j``, penalties 1e-2 on each curvature rate and 1e-10 on the initial
    curvature. Written in the curvatures themselves (``kappa_rate_i = (kappa_{i+1} - kappa_i) /
    dt``), its normal equations are tridiagonal; they are solved here by the Thomas algorithm,
    vectorised over K (time-major arrays).
    """
    k, m = heading_change.shape
    g = (speed * dt).T  # (m, K): heading change per unit curvature
    rhs = g * heading_change.T
    mu = _CURVATURE_RATE_PENALTY / dt**2
    diag = g * g + 2.0 * mu
    diag[0] -= mu
    diag[-1] -= mu
    diag[0] += _INITIAL_CURVATURE_PENALTY
    c = np.empty((m, k))
    r = np.empty((m, k))
    c[0] = -mu / diag[0]
    r[0] = rhs[0] / diag[0]
    for j in range(1, m):
        den = diag[j] + mu * c[j - 1]
        c[j] = -mu / den
        r[j] = (rhs[j] + mu * r[j - 1]) / den
    kappa = np.empty((m, k))
    kappa[-1] = r[-1]
    for j in range(m - 2, -1, -1):
        kappa[j] = r[j] - c[j] * kappa[j + 1]
    return kappa.T


def tracker_reference_profiles(poses) -> tuple[np.ndarray, np.ndarray]:
    """The tracker's reference speed and curvature, (K, N-1) each, of poses (K, N, 3) at 0.1 s.

    Regularised least squares as nuPlan's ``get_velocity_curvature_profiles_with_derivatives_
    from_poses``: speeds from the displacements (jerk-penalised), then curvatures from the
    heading changes given those speeds (curvature-rate-penalised).

    >>> p = np.stack([np.arange(41) * 0.5, np.zeros(41), np.zeros(41)], 1)[None]   # 5 m/s, straight
    >>> v, kappa = tracker_reference_profiles(p)
    >>> bool(np.allclose(v, 5.0) and np.allclose(kappa, 0.0))
    True
    """
    poses = np.asarray(poses, dtype=np.float64)
    d = np.diff(poses, axis=1)
    h = poses[:, :-1, 2]
    along = d[..., 0] * np.cos(h) + d[..., 1] * np.sin(h)
    speed = along @ _speed_fit_matrix(d.shape[1]).T
    curvature = _fit_curvature(_principal(d[..., 2]), speed)
    return speed, curvature


def simulate_trajectories(
    ref: np.ndarray, v0: float, a0: float = 0.0, *, vy0: float = 0.0, ay0: float = 0.0, steer0: float = 0.0
) -> dict[str, np.ndarray]:
    """Track (K, 41, 3) reference states with the LQR + kinematic bicycle.

    Returns (K, 41) arrays ``x, y, heading, v, vy, a, ay, steer, yaw_rate`` (rear-axle states,
    t = 0 .. 4 s; ``v``/``a`` longitudinal, ``vy``/``ay`` lateral: the initial values at t=0 and
    0 afterwards, as the bicycle model has no lateral motion) and ``cos_heading`` /
    ``sin_heading`` (computed by the loop anyway, reused for the box geometry).
    """
    ref = np.asarray(ref, dtype=np.float64)
    k, n = ref.shape[:2]
    nh = _TRACK_HORIZON
    speed_ref, kappa = tracker_reference_profiles(ref)  # (K, n-1)
    # The lookahead index is clamped to the last profile entry and the curvature window is padded
    # with that entry, as in the batch tracker.
    kappa = np.concatenate([kappa, np.repeat(kappa[:, -1:], nh, axis=1)], axis=1)

    # The lateral LQR rolls the error state [lateral, heading, steering] forward 10 steps with the
    # velocity profile v_m = v + a_cmd*DT*m and the reference curvatures. Every term of that
    # rollout is a quadratic form in (v, w = a_cmd*DT) with constant or per-step coefficients,
    # precomputed here, so each simulation step is a handful of (K,) operations.
    m = np.arange(nh, dtype=np.float64)
    q = DT / WHEELBASE
    s1, s2 = m.sum(), (m**2).sum()
    t1, t2 = (m * (m - 1) / 2).sum(), (m * m * (m - 1) / 2).sum()
    u1 = ((m - 1) * m * (2 * m - 1) / 6).sum()
    u2 = (m * (m - 1) * m * (2 * m - 1) / 6).sum()
    dn1, dn2 = nh * (nh - 1) / 2, (nh - 1) * nh * (2 * nh - 1) / 6  # D_N = q (v dn1 + w dn2)
    # Windowed curvature sums: K0[m] = sum_{j<m} kappa_j, K1[m] = sum_{j<m} j kappa_j and their
    # sums over m, as dot products of each 10-step window with fixed weights.
    tri = (nh - 1) * nh / 2 - m * (m + 1) / 2  # sum_{m'=j+1}^{N-1} m'
    weights = np.stack([nh - 1 - m, m * (nh - 1 - m), tri, m * tri, np.ones(nh), m], axis=1)
    win = np.lib.stride_tricks.sliding_window_view(kappa, nh, axis=1)[:, : n - 1]  # (K, n-1, 10)
    sums = np.ascontiguousarray((win @ weights).transpose(2, 1, 0))  # (6, n-1, K), time-major
    p0, p12, p3 = sums[0], sums[1] + sums[2], sums[3]
    k0n, k1n = sums[4], sums[5]
    # Per step, the rollout terms are products of z = [v, w, v*v, v*w, w*w] with constant weights
    # (one small matrix product, rows below) and with per-trajectory weights (per_step).
    qa, qh = _Q_LAT[0], _Q_LAT[1]
    to_lateral = np.array([0.0, 0.0, DT**2 * q * t1, DT**2 * q * (u1 + t2), DT**2 * q * u2])  # input -> lateral error
    to_heading = np.array([DT * q * dn1, DT * q * dn2, 0.0, 0.0, 0.0])  # input -> heading error
    lin_weights = np.stack([
        [DT * nh, DT * s1, 0.0, 0.0, 0.0],  # DT * sum_m v_m (heading-error term of the lateral error)
        [0.0, 0.0, DT * q * s1, DT * q * (t1 + s2), DT * q * t2],  # steering term of the lateral error
        [q * nh, q * nh * (nh - 1) / 2, 0.0, 0.0, 0.0],  # steering term of the heading error
        qa * to_lateral,
        qh * to_heading,
        to_lateral,
        to_heading,
    ])
    per_step = -np.stack([DT * k0n, DT * k1n, DT**2 * p0, DT**2 * p12, DT**2 * p3], axis=1)  # (n-1, 5, K)
    # Time-major reference arrays (rows are contiguous).
    xr, yr = np.ascontiguousarray(ref[..., 0].T), np.ascontiguousarray(ref[..., 1].T)
    hrt = np.ascontiguousarray(ref[..., 2].T)
    ch, sh = np.cos(hrt), np.sin(hrt)
    v_ref_t = np.ascontiguousarray(speed_ref[:, np.minimum(np.arange(n - 1) + nh, n - 2)].T)  # (n-1, K)
    slow_ref = v_ref_t <= _STOP_V  # the stopping controller needs a slow reference (and a slow ego)
    slow_any = slow_ref.any(axis=1)
    b_lon = nh * DT
    gain_lon = (b_lon * _Q_LON) / (b_lon**2 * _Q_LON + _R_LON)
    alpha_a = DT / (DT + _TAU_ACC)
    steer_step = DT * DT / (DT + _TAU_STEER)
    yaw_step = DT / WHEELBASE
    two_pi = 2 * np.pi

    # States, time-major (n, K); each step writes row i + 1 in place.
    keys = ("x", "y", "heading", "v", "a", "steer", "cos_heading", "sin_heading")
    rows = {key: np.zeros((n, k)) for key in keys}
    rows["v"][0], rows["a"][0], rows["steer"][0] = float(v0), float(a0), float(steer0)
    x, y, h, v, a, steer = (rows[key][0] for key in keys[:6])
    z = np.empty((5, k))
    for i in range(n - 1):
        # Longitudinal: one-step LQR towards the reference speed 1 s ahead, or the stopper.
        err = v_ref_t[i] - v
        acc_cmd = gain_lon * err
        stop = slow_ref[i] & (v <= _STOP_V) if slow_any[i] else None
        if stop is not None:
            acc_cmd[stop] = _STOP_GAIN * err[stop]
        # Lateral: error state w.r.t. the reference pose at step i, rolled out 10 steps.
        ey = ch[i] * (y - yr[i]) - sh[i] * (x - xr[i])
        eh = h - hrt[i]
        eh -= two_pi * np.rint(eh / two_pi)
        z[0] = v
        np.multiply(acc_cmd, DT, out=z[1])
        np.multiply(v, v, out=z[2])
        np.multiply(v, z[1], out=z[3])
        np.multiply(z[1], z[1], out=z[4])
        lin = lin_weights @ z
        per = z * per_step[i]
        x_ey = ey + eh * lin[0] + steer * lin[1] + (per[2] + per[3] + per[4])
        x_eh = eh + steer * lin[2] + (per[0] + per[1])
        x_eh -= two_pi * np.rint(x_eh / two_pi)
        steer_rate_cmd = (lin[3] * x_ey + lin[4] * x_eh) / (lin[3] * lin[5] + lin[4] * lin[6] + _R_LAT)
        if stop is not None:
            steer_rate_cmd[stop] = 0.0  # the stopping controller does not steer (sign folded below)
        # Kinematic bicycle with first-order actuator lags, Euler step (old v, heading, steering).
        v_dt = v * DT
        x = np.add(x, v_dt * np.cos(h, out=rows["cos_heading"][i]), out=rows["x"][i + 1])
        y = np.add(y, v_dt * np.sin(h, out=rows["sin_heading"][i]), out=rows["y"][i + 1])
        h = np.add(h, yaw_step * v * np.tan(steer), out=rows["heading"][i + 1])  # unwrapped; wrapped on output
        a = np.add(a, alpha_a * (acc_cmd - a), out=rows["a"][i + 1])
        v = np.add(v, a * DT, out=rows["v"][i + 1])
        steer = np.maximum(steer - steer_step * steer_rate_cmd, -_MAX_STEER)
        steer = np.minimum(steer, _MAX_STEER, out=rows["steer"][i + 1])
    np.cos(h, out=rows["cos_heading"][-1])
    np.sin(h, out=rows["sin_heading"][-1])
    out = {key: rows[key].T for key in keys}
    out["yaw_rate"] = out["v"] * np.tan(out["steer"]) / WHEELBASE
    out["heading"] = _principal(out["heading"])
    out["vy"] = _initial_only(k, n, vy0)
    out["ay"] = _initial_only(k, n, ay0)
    return out


def _initial_only(k: int, n: int, value: float) -> np.ndarray:
    out = np.zeros((k, n))
    out[:, 0] = value
    return out


def _kinematics_from_poses(states: np.ndarray, v0: float, a0: float, *, vy0: float = 0.0, ay0: float = 0.0,
                           steer0: float = 0.0) -> dict[str, np.ndarray]:
    """``simulate=False``: the interpolated poses, speeds and accelerations by finite differences."""
    k, n = states.shape[:2]
    d = np.diff(states[..., :2], axis=1)
    v = np.concatenate(
        [np.full((k, 1), float(v0)),
         (d[..., 0] * np.cos(states[:, :-1, 2]) + d[..., 1] * np.sin(states[:, :-1, 2])) / DT],
        axis=1,
    )
    a = np.gradient(v, DT, axis=1)
    a[:, 0] = a0
    return {"x": states[..., 0], "y": states[..., 1], "heading": states[..., 2], "v": v, "a": a,
            "vy": _initial_only(k, n, vy0), "ay": _initial_only(k, n, ay0)}


# --------------------------------------------------------------------------- comfort


def _phase_unwrap(headings: np.ndarray) -> np.ndarray:
    """Headings made continuous: each step's jump is moved by the multiple of 2 pi nearest to it."""
    two_pi = 2.0 * np.pi
    adjust = np.zeros_like(headings)
    adjust[..., 1:] = np.cumsum(np.round(np.diff(headings, axis=-1) / two_pi), axis=-1)
    return headings - two_pi * adjust


@lru_cache(maxsize=32)
def _savgol_operator(n: int, window: int, poly: int, deriv: int, delta: float) -> np.ndarray:
    """(n, n) matrix of ``scipy.signal.savgol_filter`` (mode ``interp``) on signals of length n.

    The filter is linear in its input, so its matrix is the filter applied to the identity; one
    matrix product then filters K signals at once with the same result as K filter calls (up to
    floating-point rounding) at a fraction of the cost (scipy fits the edges with one least-squares
    solve per call).
    """
    from scipy.signal import savgol_filter

    window = min(window, n)
    kwargs = {"deriv": deriv, "delta": delta} if deriv else {}
    out = savgol_filter(np.eye(n), window_length=window, polyorder=poly, axis=-1, **kwargs)
    out.flags.writeable = False
    return out  # row j: the filtered j-th unit signal; filtered(y) = y @ out


def comfort_metrics(states: dict[str, np.ndarray], dt: float = DT) -> dict[str, np.ndarray]:
    """NAVSIM v1.1's six comfort signals (K, T) of states with ``a``, ``heading`` and optionally
    ``ay`` (lateral acceleration, 0 when absent), each rounded to 8 decimals.

    The Savitzky-Golay filters (``scipy.signal.savgol_filter``, mode ``interp``) are those NAVSIM
    v1.1 computes (T = 41 states; several window arguments of its helpers are not passed on, and
    these are the windows that result):

    - ``lon_acc`` / ``lat_acc``: the acceleration states smoothed with window T, order 2;
    - ``jerk`` / ``lon_jerk``: the acceleration magnitude / longitudinal acceleration smoothed
      with window 8, order 2, then differentiated with window T, order 2;
    - ``yaw_rate``: first derivative of the unwrapped heading, window 5, order 2;
    - ``yaw_acc``: second derivative of the unwrapped heading, window 5, order 3.

    An even window (8) is evaluated by scipy half a step late in the interior (the fit over
    i - 3 .. i + 4 at i + 0.5), while the first and last four outputs come from the fits over the
    first and last eight states at their own times.
    """
    ax = np.asarray(states["a"], dtype=np.float64)
    ay = np.asarray(states["ay"], dtype=np.float64) if "ay" in states else np.zeros_like(ax)
    n = ax.shape[-1]
    delta = float(np.diff(np.arange(n, dtype=np.float64) * dt).mean())

    def smooth(y, window, poly, deriv=0):
        return np.round(y @ _savgol_operator(n, window, poly, deriv, delta if deriv else 1.0), 8)

    heading = _phase_unwrap(np.asarray(states["heading"], dtype=np.float64))
    return {
        "lon_acc": smooth(ax, n, 2),
        "lat_acc": smooth(ay, n, 2),
        "jerk": smooth(smooth(np.hypot(ax, ay), 8, 2), n, 2, deriv=1),
        "lon_jerk": smooth(smooth(ax, 8, 2), n, 2, deriv=1),
        "yaw_rate": smooth(heading, 5, 2, deriv=1),
        "yaw_acc": smooth(heading, 5, 3, deriv=2),
    }


def _comfortable(states: dict[str, np.ndarray]) -> np.ndarray:
    if len(states["a"]) == 0:
        return np.zeros(0)
    signals = comfort_metrics(states)
    ok = np.ones(len(states["a"]), dtype=bool)
    for key, (lo, hi) in COMFORT_BOUNDS.items():
        ok &= ((signals[key] > lo) & (signals[key] < hi)).all(axis=-1)
    return ok.astype(np.float64)


# --------------------------------------------------------------------------- geometry


def _ego_geometry(poses: np.ndarray, c: np.ndarray | None = None, s: np.ndarray | None = None):
    """Box centres (..., 3), corners (..., 4, 2) (front-left, rear-left, rear-right, front-right)
    and heading cosines and sines (...) of ego rear-axle poses (..., 3) (cosines and sines are
    computed unless given)."""
    if c is None or s is None:
        c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])
    centers = np.empty(poses.shape)
    cx = centers[..., 0] = poses[..., 0] + CENTER_OFFSET * c
    cy = centers[..., 1] = poses[..., 1] + CENTER_OFFSET * s
    centers[..., 2] = poses[..., 2]
    lc, ls, wc, ws = HALF_L * c, HALF_L * s, HALF_W * c, HALF_W * s
    corners = np.empty(poses.shape[:-1] + (4, 2))
    corners[..., 0, 0], corners[..., 0, 1] = cx + lc - ws, cy + ls + wc
    corners[..., 1, 0], corners[..., 1, 1] = cx - lc - ws, cy - ls + wc
    corners[..., 2, 0], corners[..., 2, 1] = cx - lc + ws, cy - ls - wc
    corners[..., 3, 0], corners[..., 3, 1] = cx + lc + ws, cy + ls - wc
    return centers, corners, c, s


def ego_boxes(states) -> np.ndarray:
    """Ego box centre poses (..., 3) from rear-axle states (..., 3)."""
    s = np.asarray(states, dtype=np.float64)
    c = s.copy()
    c[..., 0] += CENTER_OFFSET * np.cos(s[..., 2])
    c[..., 1] += CENTER_OFFSET * np.sin(s[..., 2])
    return c


_CHUNK = 8  # time steps per chunk of the swept-box pre-filter


def _overlap_hits(ego: tuple, agents: tuple, agent_half: np.ndarray):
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
    hk, hm, _ = _overlap_hits(_time_major(ego_boxes(st)), tuple(ag[..., i] for i in range(3)), scene.agent_sizes / 2)
    out = np.zeros((k, t), dtype=bool)
    out[hk, hm] = True
    return out


def _inside_any(polygons: list, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Is each point (x, y) strictly inside at least one of the (prepared) polygons? (boundary
    points are outside, as shapely's ``contains``).

    Many points (the DAC test of K x 41 x 4 corners) go through :func:`_inside_any_grid`, which
    settles the points far from every polygon boundary on a grid and tests the rest exactly.
    """
    if x.size >= _GRID_MIN_POINTS:
        return _inside_any_grid(polygons, x, y)
    return _inside_any_exact(polygons, x, y)


def _inside_any_exact(polygons: list, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    import shapely

    if len(polygons) == 1:
        return shapely.contains_xy(polygons[0], x, y)
    out = np.zeros(x.shape, dtype=bool)
    for poly in polygons:
        x0, y0, x1, y1 = poly.bounds
        idx = np.nonzero(~out & (x > x0) & (x < x1) & (y > y0) & (y < y1))[0]
        if idx.size:
            out[idx] = shapely.contains_xy(poly, x[idx], y[idx])
    return out


_GRID_MIN_POINTS = 4000
_GRID_CELL = 0.25  # m
_GRID_MAX_CELLS = 400_000


def _inside_any_grid(polygons: list, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """:func:`_inside_any_exact`'s answer, with most points settled on a grid of 0.25 m cells.

    Every polygon boundary is sampled at most one cell apart (both ends of each edge included), so
    each boundary point lies in a cell next to (or holding) a sample; the cells holding samples,
    dilated by two cells, are "dirty". A clean cell is then at least one cell width away from every
    boundary, so all of it lies on one side: each run of clean cells along a grid row is settled by
    one exact test of its first cell's centre. Points in clean cells take their run's answer;
    points in dirty cells (within about 0.75 m of a boundary) are tested exactly.
    """
    x0, y0 = float(x.min()) - 3 * _GRID_CELL, float(y.min()) - 3 * _GRID_CELL
    nx = int((float(x.max()) - x0) / _GRID_CELL) + 4
    ny = int((float(y.max()) - y0) / _GRID_CELL) + 4
    if nx * ny > _GRID_MAX_CELLS:
        return _inside_any_exact(polygons, x, y)
    # Boundary samples -> dirty cells.
    dirty = np.zeros((ny, nx), dtype=bool)
    x1, y1 = x0 + nx * _GRID_CELL, y0 + ny * _GRID_CELL
    for poly in polygons:
        for ring in [poly.exterior, *poly.interiors]:
            pts = np.asarray(ring.coords)[:, :2]
            a, b = pts[:-1], pts[1:]
            near = ((np.minimum(a[:, 0], b[:, 0]) <= x1) & (np.maximum(a[:, 0], b[:, 0]) >= x0)
                    & (np.minimum(a[:, 1], b[:, 1]) <= y1) & (np.maximum(a[:, 1], b[:, 1]) >= y0))
            a, d = a[near], (b - a)[near]
            if not len(a):
                continue
            n = np.ceil(np.hypot(d[:, 0], d[:, 1]) / _GRID_CELL).astype(int) + 1  # samples per edge
            seg = np.repeat(np.arange(len(d)), n)
            t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n - 1, n)
            sx = np.floor((a[seg, 0] + t * d[seg, 0] - x0) / _GRID_CELL).astype(int)
            sy = np.floor((a[seg, 1] + t * d[seg, 1] - y0) / _GRID_CELL).astype(int)
            keep = (sx >= 0) & (sx < nx) & (sy >= 0) & (sy < ny)
            dirty[sy[keep], sx[keep]] = True
    for _ in range(2):  # dilate by one cell (8-neighbourhood), twice
        grown = dirty.copy()
        grown[1:] |= dirty[:-1]
        grown[:-1] |= dirty[1:]
        dirty = grown.copy()
        dirty[:, 1:] |= grown[:, :-1]
        dirty[:, :-1] |= grown[:, 1:]
    # Runs of clean cells along rows, each settled by its first cell.
    clean = ~dirty
    first = clean.copy()
    first[:, 1:] &= dirty[:, :-1]
    first, clean = first.ravel(), clean.ravel()
    starts = np.nonzero(first)[0]
    run = np.cumsum(first) - 1
    cx = x0 + (starts % nx + 0.5) * _GRID_CELL
    cy = y0 + (starts // nx + 0.5) * _GRID_CELL
    cell = np.full(clean.size, -1, dtype=np.int8)  # -1 dirty, 0 outside, 1 inside
    cell[clean] = _inside_any_exact(polygons, cx, cy)[run[clean]]
    # Points.
    ix = np.floor((x - x0) / _GRID_CELL).astype(int)
    iy = np.floor((y - y0) / _GRID_CELL).astype(int)
    where = cell[iy * nx + ix]
    out = where == 1
    near = np.nonzero(where < 0)[0]
    if near.size:
        out[near] = _inside_any_exact(polygons, x[near], y[near])
    return out


def _in_several_lanes(scene, corners: np.ndarray) -> np.ndarray:
    """'Ego in several lanes' for boxes (M, 4, 2): corners strictly inside more than one lane
    polygon, and no lane polygon holding all four corners."""
    import shapely

    m = len(corners)
    if m == 0 or not scene.lanes:
        return np.zeros(m, dtype=bool)
    flat = corners.reshape(-1, 2)
    inside = np.stack([shapely.contains_xy(p, flat[:, 0], flat[:, 1]) for p in scene.lane_polygons])
    inside = inside.reshape(len(scene.lanes), m, 4)
    touched = inside.any(-1).sum(0) > 1
    whole = inside.all(-1).any(0)
    return touched & ~whole


def _in_intersection(scene, points: np.ndarray) -> np.ndarray:
    """Is each point (M, 2) strictly inside an intersection polygon?"""
    if len(points) == 0 or not scene.intersections:
        return np.zeros(len(points), dtype=bool)
    return _inside_any(scene.intersection_polygons, points[:, 0], points[:, 1])


def _relative_angle(ego_pose: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Angle (rad, in [0, pi]) between the ego heading and the direction from the ego reference
    point to ``point``, as nuPlan's ``get_agent_relative_angle`` computes it (arccos of the dot
    product with the normalised direction): NaN when the points coincide or the dot product
    rounds past 1, and NaN is neither ahead nor behind."""
    dx = point[..., 0] - ego_pose[..., 0]
    dy = point[..., 1] - ego_pose[..., 1]
    norm = np.sqrt(dx * dx + dy * dy)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.cos(ego_pose[..., 2]) * (dx / norm) + np.sin(ego_pose[..., 2]) * (dy / norm)
        return np.arccos(cos)


def pdms_from_subscores(nc, dac, ttc, ep, c):
    """``NC * DAC * (5 TTC + 5 EP + 2 C) / 12``, elementwise.

    >>> float(pdms_from_subscores(0.5, 1.0, 0.0, 1.0, 1.0))
    0.2916666666666667
    """
    return np.asarray(nc) * np.asarray(dac) * (5 * np.asarray(ttc) + 5 * np.asarray(ep) + 2 * np.asarray(c)) / 12


# --------------------------------------------------------------------------- scoring

_SCORE_KEYS = ("nc", "dac", "ttc", "ep", "c", "pdms")


def score_scene(
    scene,
    trajectories,
    simulate: bool = True,
    details: bool = False,
    invalid: str = "raise",
    ignore_initial_contacts: bool = False,
) -> dict[str, Any]:
    """PDM sub-scores of K candidate trajectories (K, 8, 3) in one scene; each value is (K,).

    Keys ``nc, dac, ttc, ep, c, pdms``. With ``details=True`` also ``states`` (the simulated or
    interpolated (K, 41, 3) rear-axle states), ``speed`` and ``acceleration`` (K, 41),
    ``collision_step`` (K,) (first at-fault step, -1 if none), ``progress`` (K,) in metres,
    ``off_road`` (K, 41), ``reference_states`` (41, 3) and ``invalid`` (K,) (why a candidate
    could not be scored, or None).

    ``invalid="raise"`` raises ``ValueError`` for a candidate that is not (8, 3) or holds NaN
    or inf; ``invalid="fail"`` scores such a candidate 0 on every key instead (the reason in
    ``details["invalid"]``). ``ignore_initial_contacts=True`` leaves agents that touch the ego
    box at t=0 out of NC and TTC (nuPlan's closed-loop observation does this; NAVSIM v1.1's
    metric cache, the default here, does not).

    >>> from laviplan.data.scenes import Scene, example_scene_dict
    >>> s = Scene.model_validate(example_scene_dict())
    >>> {k: float(v[0]) for k, v in score_scene(s, [s.expert]).items()}
    {'nc': 1.0, 'dac': 1.0, 'ttc': 1.0, 'ep': 1.0, 'c': 1.0, 'pdms': 1.0}
    >>> float(score_scene(s, [np.full((8, 3), np.nan)], invalid="fail")["pdms"][0])
    0.0
    """
    if invalid not in ("raise", "fail"):
        raise ValueError(f"invalid must be 'raise' or 'fail', got {invalid!r}")
    cand, reasons = check_trajectories(trajectories)
    ok = np.array([r is None for r in reasons], dtype=bool)
    if invalid == "raise" and not ok.all():
        _as_trajectories(trajectories)  # raises, naming the first bad candidate
    res = _score_valid(scene, cand[ok], simulate, ignore_initial_contacts)
    if ok.all():
        out = {key: res[key] for key in _SCORE_KEYS}
        if details:
            out.update({key: res[key] for key in res if key not in _SCORE_KEYS}, invalid=reasons)
        return out
    k = len(cand)
    out = {}
    for key, val in res.items():
        if key == "reference_states":
            out[key] = val
            continue
        fill = -1 if key == "collision_step" else False if val.dtype == bool else 0.0 if key in _SCORE_KEYS else np.nan
        full = np.full((k,) + val.shape[1:], fill, dtype=val.dtype)
        full[ok] = val
        out[key] = full
    if not details:
        return {key: out[key] for key in _SCORE_KEYS}
    out["invalid"] = reasons
    return out


def _score_valid(scene, cand: np.ndarray, simulate: bool, ignore_initial_contacts: bool) -> dict[str, Any]:
    """All scores and details of valid candidates (K, 8, 3); the reference is scored with them."""
    k = len(cand)
    allt = np.concatenate([cand, scene.reference_array[None]], axis=0)  # reference scored last
    kk = k + 1
    ref = interpolate_trajectories(allt)
    ego = scene.ego
    init = {"v0": float(ego.velocity[0]), "a0": float(ego.acceleration[0]), "vy0": float(ego.velocity[1]),
            "ay0": float(ego.acceleration[1]), "steer0": float(ego.steering_angle)}
    st = simulate_trajectories(ref, **init) if simulate else _kinematics_from_poses(ref, **init)
    poses = np.stack([st["x"], st["y"], st["heading"]], axis=-1)  # (K+1, 41, 3)
    speed = np.hypot(st["v"], st["vy"])
    centers, corners, cos_h, sin_h = _ego_geometry(poses, st.get("cos_heading"), st.get("sin_heading"))  # FL, RL, RR, FR

    # Off-road per step, and DAC.
    flat = corners.reshape(-1, 2)
    on_road = _inside_any(scene.drivable_polygons, flat[:, 0], flat[:, 1]).reshape(kk, N_STATES, 4)
    off_road = ~on_road.all(-1)
    dac = (~off_road.any(1)).astype(np.float64)

    nc = np.ones(kk)
    ttc = np.ones(k)
    collision_step = np.full(kk, -1)
    if scene.agents:
        ag = agent_states_at(scene.agent_poses, DT * np.arange(N_STATES + TTC_STEPS[-1]))  # (N, 50, 3)
        keep = np.ones(len(scene.agents), dtype=bool)
        if ignore_initial_contacts:
            keep[_overlap_hits(_time_major(centers[:1, :1]), _time_major(ag[:, :1]), scene.agent_sizes / 2)[2]] = False
        nc, collision_step = _no_at_fault_collisions(scene, ag, keep, poses, speed, centers, corners, off_road)
        ttc = _time_to_collision(scene, ag, keep, poses[:k], speed[:k], centers[:k], corners[:k], off_road[:k],
                                 cos_h[:k], sin_h[:k])

    # EP: progress of the box centre along the route, against the reference's.
    start = polyline_project(scene.route_array, centers[0, 0, :2])[0]
    end = polyline_project(scene.route_array, centers[:, -1, :2])
    progress = np.clip(end - start, 0.0, None)
    multi = nc * dac
    raw = progress * multi
    best = np.maximum(raw[:k], raw[k])
    with np.errstate(invalid="ignore", divide="ignore"):
        ep = np.where(best > PROGRESS_THRESHOLD, raw[:k] / best, np.where(multi[:k] > 0, 1.0, 0.0))

    c = _comfortable({key: val[:k] for key, val in st.items()})
    out: dict[str, Any] = {"nc": nc[:k], "dac": dac[:k], "ttc": ttc, "ep": ep, "c": c}
    out["pdms"] = pdms_from_subscores(out["nc"], out["dac"], out["ttc"], out["ep"], out["c"])
    out.update(states=poses[:k], speed=speed[:k], acceleration=st["a"][:k], collision_step=collision_step[:k],
               progress=progress[:k], off_road=off_road[:k], reference_states=poses[k])
    return out


def _no_at_fault_collisions(scene, ag, keep, poses, speed, centers, corners, off_road):
    """NC (K,) and the first at-fault step (K,) (-1 if none)."""
    kk = len(poses)
    n_agents = len(scene.agents)
    types = scene.agent_types
    half = scene.agent_sizes / 2
    nc = np.ones(kk)
    collision_step = np.full(kk, -1)
    hk, hm, hn = _overlap_hits(_time_major(centers), _time_major(ag[:, :N_STATES]), half)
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
    behind = _relative_angle(poses[pk, pt], a_p) > np.deg2rad(BEHIND_DEG)
    cc = corners[pk, pt]
    front = segment_box_overlap(cc[:, 0], cc[:, 3], a_p, half[pn])  # front bumper: FL - FR
    lateral_fault = _in_several_lanes(scene, cc) | off_road[pk, pt]
    fault = ~ego_stopped & (agent_stopped[pn] | (~behind & (front | lateral_fault)))
    value = np.where(static[pn], STATIC_PENALTY, 0.0)
    np.minimum.at(nc, pk[fault], value[fault])
    step = np.full(kk, N_STATES)
    np.minimum.at(step, pk[fault], pt[fault])
    collision_step = np.where(step < N_STATES, step, -1)
    return nc, collision_step


def _time_to_collision(scene, ag, keep, poses, speed, centers, corners, off_road, cos_h, sin_h):
    """TTC (K,): ego boxes moved forward by 0, 0.3, 0.6, 0.9 s at the current speed, agents at the
    matching time; the first hit of each agent in (step, offset) order decides."""
    k = len(poses)
    n_agents = len(scene.agents)
    ttc = np.ones(k)
    if k == 0:
        return ttc
    steps = np.asarray(TTC_STEPS)
    ns = len(steps)
    # Projected box centres, offset-major so that each chunk of the pre-filter is one offset:
    # rows s * 41 + t, columns the K trajectories.
    shift = (steps * DT)[:, None, None]  # (offsets, 1, 1)
    proj_x = (centers[..., 0].T[None] + (cos_h * speed).T[None] * shift).reshape(ns * N_STATES, k)
    proj_y = (centers[..., 1].T[None] + (sin_h * speed).T[None] * shift).reshape(ns * N_STATES, k)
    proj_h = np.broadcast_to(centers[..., 2].T[None], (ns, N_STATES, k)).reshape(ns * N_STATES, k)
    tidx = (steps[:, None] + np.arange(N_STATES)[None]).reshape(-1)  # the agents' step of each row
    agents = tuple(ag[:, tidx, i].T for i in range(3))
    hk, hm, hn = _overlap_hits((proj_x, proj_y, proj_h), agents, scene.agent_sizes / 2)
    ht, hs = hm % N_STATES, hm // N_STATES
    sel = keep[hn] & (speed[hk, ht] >= TTC_MIN_SPEED)
    pk, pn, first = _first_hits(hk[sel], (ht * ns + hs)[sel], hn[sel], n_agents)
    if pk.size == 0:
        return ttc
    pt, ps = first // ns, first % ns
    ego_p = poses[pk, pt]
    ang = _relative_angle(ego_p, ag[pn, pt + steps[ps]])
    ahead = ang < np.deg2rad(AHEAD_DEG)
    behind = ang > np.deg2rad(BEHIND_DEG)
    area = _in_several_lanes(scene, corners[pk, pt]) | off_road[pk, pt] | _in_intersection(scene, ego_p[:, :2])
    zero = ahead | (area & ~behind)
    ttc[pk[zero]] = 0.0
    return ttc
