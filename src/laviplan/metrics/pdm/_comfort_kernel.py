"""The comfort signals, compiled with numba: phase unwrapping, Savitzky-Golay filters applied as
matrices and rounded to 8 decimals (as :mod:`laviplan.metrics.pdm.comfort` describes them).

Kept apart (as :mod:`~laviplan.metrics.pdm._tracker_kernel`) so that importing
:mod:`laviplan.metrics.pdm` does not import numba. Each filter output is summed over the inputs in
order, so a trajectory's signals do not depend on the others in the batch (numpy's ``@`` sums in an
order of its own, which varies with the shape of the batch: the last bit may differ); the
rounding is numpy's (``rint(x * 1e8) / 1e8``). No BLAS call, so no BLAS threads either.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, inline="always")
def _filter(y, op, out):  # pragma: no cover
    """``out = round(y @ op, 8)`` for one signal y (T,) and a filter matrix ``op`` (T, T) (each
    output summed over the inputs in order; inputs at 0 add nothing and are skipped)."""
    n = y.shape[0]
    for t in range(n):
        out[t] = 0.0
    for j in range(n):
        yj = y[j]
        if yj != 0.0:
            for t in range(n):
                out[t] += yj * op[j, t]
    for t in range(n):
        out[t] = np.rint(out[t] * 1e8) / 1e8


@numba.njit(cache=True, nogil=True, inline="always")
def _phase_unwrap(h, out):  # pragma: no cover
    """Headings h (T,) made continuous: each step's jump moved by the multiple of 2 pi nearest to it
    (the multiples summed left to right); writes ``out`` (T,)."""
    two_pi = 2.0 * np.pi
    adjust = 0.0
    out[0] = h[0] - two_pi * adjust
    for t in range(1, h.shape[0]):
        step = np.rint((h[t] - h[t - 1]) / two_pi)
        adjust = step if t == 1 else adjust + step
        out[t] = h[t] - two_pi * adjust


@numba.njit(cache=True, nogil=True)
def phase_unwrap_rows(h, out):  # pragma: no cover
    """:func:`_phase_unwrap` of each row of h (K, T); writes ``out`` (K, T)."""
    for k in range(h.shape[0]):
        _phase_unwrap(h[k], out[k])


@numba.njit(cache=True, nogil=True)
def filter_rows(y, op, out):  # pragma: no cover
    """:func:`_filter` of each row of y (K, T); writes ``out`` (K, T)."""
    for k in range(y.shape[0]):
        _filter(y[k], op, out[k])


@numba.njit(cache=True, nogil=True)
def comfort_signals(ax, ay, heading, lon, op_acc, op_smooth, op_jerk, op_yaw_rate, op_yaw_acc, out):  # pragma: no cover
    """The six comfort signals of each row (K, T): writes ``out`` (6, K, T), in order the
    longitudinal acceleration (``lon`` filtered by ``op_acc``), the lateral one (``ay``), the jerk
    (``hypot(ax, ay)`` smoothed, then differentiated), the longitudinal jerk (``lon`` the same),
    the yaw rate and the yaw acceleration (the heading, phase-unwrapped, differentiated)."""
    n_rows, n = ax.shape
    unwrapped = np.empty(n)
    work = np.empty(n)
    smooth = np.empty(n)
    for k in range(n_rows):
        _phase_unwrap(heading[k], unwrapped)
        _filter(lon[k], op_acc, out[0, k])
        _filter(ay[k], op_acc, out[1, k])
        for t in range(n):
            work[t] = np.hypot(ax[k, t], ay[k, t])
        _filter(work, op_smooth, smooth)
        _filter(smooth, op_jerk, out[2, k])
        _filter(lon[k], op_smooth, smooth)
        _filter(smooth, op_jerk, out[3, k])
        _filter(unwrapped, op_yaw_rate, out[4, k])
        _filter(unwrapped, op_yaw_acc, out[5, k])
