"""The tracker's 40-step recurrence, compiled with numba (one pass per trajectory and step).

Kept apart so that importing :mod:`laviplan.metrics.pdm` does not import numba; the first call
compiles (cached on disk afterwards). The arithmetic is the LQR + bicycle step of
:func:`laviplan.metrics.pdm.simulation.simulate_trajectories`, which prepares every coefficient.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def track(ref, v_ref, kappa, window_weights, lin_weights, v0, a0, steer0, params, out):  # pragma: no cover
    """Roll the tracker forward. ``ref`` (K, n, 3) reference poses; ``v_ref`` (K, n-1) fitted speeds;
    ``kappa`` (K, n-1+10) fitted curvatures padded with the last; ``window_weights`` (10, 6) the
    windowed curvature sums; ``lin_weights`` (7, 5); ``v0, a0, steer0`` (K,); ``params`` the
    scalars ``dt, gain_lon, stop_gain, stop_v, alpha_a, steer_step, yaw_step, r_lat, max_steer``;
    ``out`` (8, K, n): x, y, heading (unwrapped), v, a, steer, cos and sin of the heading."""
    dt, gain_lon, stop_gain, stop_v, alpha_a, steer_step, yaw_step, r_lat, max_steer = params
    two_pi = 2.0 * np.pi
    n_traj, n = ref.shape[0], ref.shape[1]
    nh = window_weights.shape[0]
    sums = np.empty(6)
    lin = np.empty(7)
    z = np.empty(5)
    per = np.empty(5)
    for k in range(n_traj):
        x, y, h, v, a, steer = 0.0, 0.0, 0.0, v0[k], a0[k], steer0[k]
        out[0, k, 0], out[1, k, 0], out[2, k, 0] = x, y, h
        out[3, k, 0], out[4, k, 0], out[5, k, 0] = v, a, steer
        for i in range(n - 1):
            target = v_ref[k, min(i + nh, n - 2)]
            err = target - v
            acc_cmd = gain_lon * err
            stop = target <= stop_v and v <= stop_v
            if stop:
                acc_cmd = stop_gain * err
            hr = ref[k, i, 2]
            ey = np.cos(hr) * (y - ref[k, i, 1]) - np.sin(hr) * (x - ref[k, i, 0])
            eh = h - hr
            eh -= two_pi * np.rint(eh / two_pi)
            for c in range(6):
                acc = 0.0
                for j in range(nh):
                    acc += kappa[k, i + j] * window_weights[j, c]
                sums[c] = acc
            z[0] = v
            z[1] = acc_cmd * dt
            z[2] = v * v
            z[3] = v * z[1]
            z[4] = z[1] * z[1]
            for r in range(7):
                acc = 0.0
                for c in range(5):
                    acc += lin_weights[r, c] * z[c]
                lin[r] = acc
            per[0] = z[0] * -(dt * sums[4])
            per[1] = z[1] * -(dt * sums[5])
            per[2] = z[2] * -(dt * dt * sums[0])
            per[3] = z[3] * -(dt * dt * (sums[1] + sums[2]))
            per[4] = z[4] * -(dt * dt * sums[3])
            x_ey = ey + eh * lin[0] + steer * lin[1] + (per[2] + per[3] + per[4])
            x_eh = eh + steer * lin[2] + (per[0] + per[1])
            x_eh -= two_pi * np.rint(x_eh / two_pi)
            rate = (lin[3] * x_ey + lin[4] * x_eh) / (lin[3] * lin[5] + lin[4] * lin[6] + r_lat)
            if stop:
                rate = 0.0
            v_dt = v * dt
            c_h, s_h = np.cos(h), np.sin(h)
            out[6, k, i], out[7, k, i] = c_h, s_h
            x = x + v_dt * c_h
            y = y + v_dt * s_h
            h = h + yaw_step * v * np.tan(steer)
            a = a + alpha_a * (acc_cmd - a)
            v = v + a * dt
            steer = min(max(steer - steer_step * rate, -max_steer), max_steer)
            out[0, k, i + 1], out[1, k, i + 1], out[2, k, i + 1] = x, y, h
            out[3, k, i + 1], out[4, k, i + 1], out[5, k, i + 1] = v, a, steer
        out[6, k, n - 1], out[7, k, n - 1] = np.cos(h), np.sin(h)


@numba.njit(cache=True, nogil=True)
def solve_curvature(heading_change, speed, dt, mu, initial_penalty, out):  # pragma: no cover
    """The tridiagonal curvature fit of each row (K, m), by the Thomas algorithm (see
    :func:`laviplan.metrics.pdm.simulation._fit_curvature`); writes ``out`` (K, m)."""
    n_traj, m = heading_change.shape
    c = np.empty(m)
    r = np.empty(m)
    for k in range(n_traj):
        for j in range(m):
            g = speed[k, j] * dt
            diag = g * g + 2.0 * mu
            if j == 0:
                diag = diag - mu + initial_penalty
            if j == m - 1:
                diag = diag - mu
            rhs = g * heading_change[k, j]
            if j == 0:
                c[j] = -mu / diag
                r[j] = rhs / diag
            else:
                den = diag + mu * c[j - 1]
                c[j] = -mu / den
                r[j] = (rhs + mu * r[j - 1]) / den
        out[k, m - 1] = r[m - 1]
        for j in range(m - 2, -1, -1):
            out[k, j] = r[j] - c[j] * out[k, j + 1]
