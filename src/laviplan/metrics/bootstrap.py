"""Paired bootstrap over scenes within seeds: a claim's difference and its 95 % interval.

A claim compares a baseline arm ``a`` with a method ``b`` on the same scenes of each seed. Each
seed contributes its paired per-scene values ``(a_i, b_i)``; the statistic is the mean over all
pairs of all seeds (``a``, ``b`` and ``diff = b - a``). One bootstrap draw resamples, within each
seed independently, that seed's scenes with replacement (the seed's pair count is kept), and
recomputes the pooled mean difference; the interval is the 2.5 and 97.5 percentiles of
``n_boot`` draws. ``holds`` is true iff the whole interval lies on the better side of 0 (below for
``better = "lower"``, above for ``"higher"``) and has a width: identical differences (one pair, or
a constant shift) give a zero-width interval, which says nothing about the spread and never holds.

This interval treats the trained models as fixed: it answers "these trained models, on scenes like
these", not "the training procedure" (for that, :mod:`laviplan.metrics.inference`).

>>> c = paired_bootstrap({0: ([3.0, 4.0, 3.0], [1.0, 1.0, 2.0])}, better="lower", n_boot=100)
>>> c["a"], c["b"], c["diff"], c["n"], c["holds"]
(3.3333, 1.3333, -2.0, 3, True)
>>> paired_bootstrap({0: ([1.0], [0.0])}, better="lower")["holds"]  # one pair: zero width
False
"""

from __future__ import annotations

from typing import Any, Literal, Mapping, Sequence

import numpy as np

__all__ = ["paired_bootstrap"]


def paired_bootstrap(
    pairs: Mapping[Any, tuple[Sequence[float], Sequence[float]]],
    better: Literal["lower", "higher"],
    n_boot: int = 10_000,
    seed: int = 0,
) -> dict[str, Any]:
    """The claim dict ``{"better", "a", "b", "diff", "ci95", "n", "holds", "per_seed"}``.

    ``pairs`` maps each seed to its ``(a values, b values)`` (equal lengths, same scene order).
    Seeds with no pair are left out; with no pair at all, the numbers are None and ``holds`` is
    False.
    """
    if better not in ("lower", "higher"):
        raise ValueError(f"better must be 'lower' or 'higher', got {better!r}")
    diffs, per_seed, a_all, b_all = [], {}, [], []
    for s, (a, b) in pairs.items():
        a, b = np.asarray(a, float), np.asarray(b, float)
        if a.shape != b.shape:
            raise ValueError(f"seed {s}: {a.size} baseline values but {b.size} method values")
        if not (np.isfinite(a).all() and np.isfinite(b).all()):
            raise ValueError(f"seed {s}: non-finite values in a paired claim")
        if a.size == 0:
            continue
        diffs.append(b - a)
        a_all.append(a)
        b_all.append(b)
        per_seed[str(s)] = {"a": round(float(a.mean()), 4), "b": round(float(b.mean()), 4),
                            "diff": round(float((b - a).mean()), 4), "n": int(a.size)}
    if not diffs:
        return {"better": better, "a": None, "b": None, "diff": None, "ci95": [None, None], "n": 0,
                "holds": False, "per_seed": per_seed}
    rng = np.random.default_rng(seed)
    total = sum(d.size for d in diffs)
    sums = np.zeros(n_boot)
    for d in diffs:
        sums += d[rng.integers(0, d.size, size=(n_boot, d.size))].sum(1)
    lo, hi = (float(x) for x in np.percentile(sums / total, [2.5, 97.5]))
    diff = float(np.concatenate(diffs).mean())
    holds = (hi < 0 if better == "lower" else lo > 0) and hi > lo
    return {"better": better, "a": round(float(np.concatenate(a_all).mean()), 4),
            "b": round(float(np.concatenate(b_all).mean()), 4), "diff": round(diff, 4),
            "ci95": [round(lo, 4), round(hi, 4)], "n": int(total), "holds": bool(holds), "per_seed": per_seed}
