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
def _filter(y, f, out):  # pragma: no cover
    """``out = round(y @ op, 8)`` for one signal y (T,) and a filter ``f`` =
    :func:`laviplan.metrics.pdm.comfort._savgol_operator`'s (op, span, left, right): row j of the
    matrix op (T, T) is nonzero only in columns ``span[j, 0] .. span[j, 1] - 1``; where ``left``
    (T, r) is not empty, op is their product ``left @ right`` of low rank r and is applied so.
    Each sum runs over its terms in order; zeros (of y, or of op outside the spans) are skipped."""
    op, span, left, right = f
    n = y.shape[0]
    rank = left.shape[1]
    for t in range(n):
        out[t] = 0.0
    if rank:
        for r in range(rank):
            acc = 0.0
            for j in range(n):
                acc += y[j] * left[j, r]
            for t in range(n):
                out[t] += acc * right[r, t]
    else:
        for j in range(n):
            yj = y[j]
            if yj == 0.0:
                continue
            start, stop = span[j, 0], span[j, 1]
            if start == 0 and stop == n:  # a dense row: the loop the compiler vectorises best
                for t in range(n):
                    out[t] += yj * op[j, t]
            else:
                for t in range(start, stop):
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
def filter_rows(y, f, out):  # pragma: no cover
    """:func:`_filter` of each row of y (K, T); writes ``out`` (K, T)."""
    for k in range(y.shape[0]):
        _filter(y[k], f, out[k])


@numba.njit(cache=True, nogil=True)
def comfort_signals(ax, ay, heading, lon, filters, lower, upper, out, ok):  # pragma: no cover
    """The six comfort signals of each row (K, T): writes ``out`` (6, K, T), in order the
    longitudinal acceleration (``lon`` by the first filter), the lateral one (``ay``, the same),
    the jerk (``hypot(ax, ay)`` smoothed by the second, differentiated by the third), the
    longitudinal jerk (``lon`` the same), the yaw rate and the yaw acceleration (the heading,
    phase-unwrapped, by the fourth and fifth), and ``ok`` (K,): 1.0 where every signal lies
    strictly between ``lower`` and ``upper`` (6,) at every state, else 0.0. ``filters``: the five
    filters (:func:`_filter`)."""
    acc, smooth, jerk, rate, yaw = filters
    n_rows, n = ax.shape
    unwrapped = np.empty(n)
    work = np.empty(n)
    smoothed = np.empty(n)
    for k in range(n_rows):
        _phase_unwrap(heading[k], unwrapped)
        _filter(lon[k], acc, out[0, k])
        _filter(ay[k], acc, out[1, k])
        for t in range(n):
            work[t] = np.hypot(ax[k, t], ay[k, t])
        _filter(work, smooth, smoothed)
        _filter(smoothed, jerk, out[2, k])
        _filter(lon[k], smooth, smoothed)
        _filter(smoothed, jerk, out[3, k])
        _filter(unwrapped, rate, out[4, k])
        _filter(unwrapped, yaw, out[5, k])
        inside = True
        for i in range(6):
            for t in range(n):
                if not (out[i, k, t] > lower[i] and out[i, k, t] < upper[i]):
                    inside = False
        ok[k] = 1.0 if inside else 0.0
