"""Intervals for a training trend measured on fixed scenes. Pure numpy/scipy.

A run evaluates the same scenes with the same noise every few steps, so each scene has its own
curve ``y_s(step)``. :func:`slope_ci95` fits one least-squares line per scene and reports the mean
slope with a Student-t 95 % interval over the scenes: the interval of the average scene's trend,
which a comparison of two single steps (each of other scenes) cannot give. :func:`mean_ci95` is
the same interval for a mean over scenes at one step.

>>> mean_ci95([1.0, 2.0, 3.0])
(2.0, [-0.4841, 4.4841])
>>> round(slope_ci95([0, 10, 20], [[0.0, 0.0], [1.0, 2.0], [2.0, 4.0]])["slope"], 4)  # scenes: +0.1, +0.2
0.15
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

__all__ = ["mean_ci95", "slope_ci95"]


def _t_half_width(values: np.ndarray) -> float:
    from scipy.stats import t as student_t

    n = values.size
    if n < 2:
        return float("nan")
    return float(student_t.ppf(0.975, n - 1) * values.std(ddof=1) / np.sqrt(n))


def mean_ci95(values: Sequence[float]) -> tuple[float, list[float]]:
    """The mean of ``values`` and its Student-t 95 % interval ``[lo, hi]`` (NaN for one value)."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if v.size == 0:
        raise ValueError("mean_ci95 needs at least one value")
    m, h = float(v.mean()), _t_half_width(v)
    return round(m, 6), [round(m - h, 4), round(m + h, 4)]


def slope_ci95(steps: Sequence[float], values: Sequence[Sequence[float]]) -> dict[str, Any]:
    """Per-step slope of a quantity tracked on fixed scenes: ``values[k][s]`` is scene s at
    ``steps[k]``. One least-squares slope per scene; returns ``{"slope", "ci95", "scenes",
    "points", "first_step", "last_step"}`` (the mean slope and its t interval over scenes)."""
    x = np.asarray(steps, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    if y.ndim != 2 or y.shape[0] != x.size:
        raise ValueError(f"values must be (points, scenes) with {x.size} points, got shape {y.shape}")
    if x.size < 2 or np.ptp(x) == 0:
        raise ValueError("a slope needs at least two distinct steps")
    xc = x - x.mean()
    per_scene = xc @ (y - y.mean(0)) / (xc @ xc)
    m, h = float(per_scene.mean()), _t_half_width(per_scene)
    return {"slope": m, "ci95": [m - h, m + h], "scenes": int(y.shape[1]), "points": int(x.size),
            "first_step": float(x[0]), "last_step": float(x[-1])}
