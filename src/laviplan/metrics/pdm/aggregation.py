"""Aggregation: ego progress and the v1.1 / v2 formulas, and v2's human filter.

- v1.1: ``PDMS = NC * DAC * (5 TTC + 5 EP + 2 C) / 12``.
- v2: ``EPDMS = NC * DAC * DDC * TLC * (5 EP + 5 TTC + 2 LK + 2 HC + 2 EC) / 16``; without a
  previous frame (one-stage scoring of a single frame) EC is left out and the weights sum to 14.

EP is the progress of the box centre along the route against the scene's reference. v1.1 masks
it: ``EP = NC DAC p / max(NC DAC p, ref)`` and, when that maximum is <= 5 m, 1 (0 where NC DAC =
0). v2 divides the unmasked progress by the larger masked progress (mask NC DAC DDC TLC), clips
to 1, and gives every proposal 1 when that maximum is <= 5 m.
"""

from __future__ import annotations

import numpy as np

from laviplan.metrics.pdm.constants import PROGRESS_THRESHOLD

__all__ = [
    "V1_KEYS",
    "V2_KEYS",
    "V2_MULTIPLIERS",
    "V2_WEIGHTS",
    "HUMAN_FILTERED",
    "pdms_from_subscores",
    "epdms_from_subscores",
    "ego_progress",
    "apply_human_filter",
]

V1_KEYS = ("nc", "dac", "ttc", "ep", "c", "pdms")
V2_MULTIPLIERS = ("nc", "dac", "ddc", "tlc")
#: v2's weighted metrics and weights; EC is left out where it is NaN (no previous frame).
V2_WEIGHTS = {"ep": 5.0, "ttc": 5.0, "lk": 2.0, "hc": 2.0, "ec": 2.0}
V2_KEYS = V2_MULTIPLIERS + ("ep", "ttc", "lk", "hc", "ec", "epdms")
#: The sub-scores the human filter may set to 1 (every one but EC, which is scored between frames).
HUMAN_FILTERED = V2_MULTIPLIERS + ("ep", "ttc", "lk", "hc")


def pdms_from_subscores(nc, dac, ttc, ep, c):
    """``NC * DAC * (5 TTC + 5 EP + 2 C) / 12``, elementwise.

    >>> float(pdms_from_subscores(0.5, 1.0, 0.0, 1.0, 1.0))
    0.2916666666666667
    """
    return np.asarray(nc) * np.asarray(dac) * (5 * np.asarray(ttc) + 5 * np.asarray(ep) + 2 * np.asarray(c)) / 12


def epdms_from_subscores(nc, dac, ddc, tlc, ep, ttc, lk, hc, ec=np.nan):
    """``NC DAC DDC TLC (5 EP + 5 TTC + 2 LK + 2 HC + 2 EC) / 16``, elementwise; where EC is NaN
    it is left out and the weights sum to 14.

    >>> float(epdms_from_subscores(1, 1, 0.5, 1, ep=1, ttc=0, lk=1, hc=1))   # 0.5 * 9 / 14
    0.32142857142857145
    >>> float(epdms_from_subscores(1, 1, 1, 1, ep=1, ttc=1, lk=1, hc=1, ec=0))   # 14 / 16
    0.875
    """
    ec = np.asarray(ec, dtype=np.float64)
    has_ec = ~np.isnan(ec)
    w = V2_WEIGHTS
    total = w["ep"] * np.asarray(ep) + w["ttc"] * np.asarray(ttc) + w["lk"] * np.asarray(lk) + w["hc"] * np.asarray(hc)
    total = total + w["ec"] * np.where(has_ec, ec, 0.0)
    weight = sum(w.values()) - np.where(has_ec, 0.0, w["ec"])
    multiplier = np.asarray(nc) * np.asarray(dac) * np.asarray(ddc) * np.asarray(tlc)
    return multiplier * total / weight


def ego_progress(progress: np.ndarray, multiplier: np.ndarray, reference: float, reference_multiplier: float,
                 version: str) -> np.ndarray:
    """EP (K,) of K proposals each scored with the reference only (progress in metres, clipped at 0).

    >>> ego_progress(np.array([20.0, 50.0]), np.array([1.0, 0.0]), 40.0, 1.0, "v1.1").tolist()
    [0.5, 0.0]
    >>> ego_progress(np.array([20.0, 50.0]), np.array([1.0, 0.0]), 40.0, 1.0, "v2").tolist()
    [0.5, 1.0]
    """
    if version == "v1.1":
        raw = progress * multiplier
        best = np.maximum(raw, reference * reference_multiplier)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(best > PROGRESS_THRESHOLD, raw / best, np.where(multiplier > 0, 1.0, 0.0))
    best = np.maximum(progress * multiplier, reference * reference_multiplier)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(best > PROGRESS_THRESHOLD, np.clip(progress / best, 0.0, 1.0), 1.0)


def apply_human_filter(scores: dict[str, np.ndarray], human: dict[str, float]) -> dict[str, np.ndarray]:
    """v2's human filter (NAVSIM v2.2, ``navsim/evaluate/pdm_score.py``): wherever a sub-score of
    the logged human trajectory (scored alone, without history) is exactly 0, the agent's is set to
    1; then EPDMS is recomputed. NC or DDC at 0.5 for the human forgive nothing.

    >>> s = {k: np.array([0.0]) for k in HUMAN_FILTERED}
    >>> out = apply_human_filter(s, {k: 0.0 if k == "dac" else 0.5 for k in HUMAN_FILTERED})
    >>> out["dac"].tolist(), out["nc"].tolist()
    ([1.0], [0.0])
    """
    out = dict(scores)
    for key in HUMAN_FILTERED:
        if human[key] == 0.0:
            out[key] = np.ones_like(np.asarray(scores[key], dtype=np.float64))
    out["epdms"] = epdms_from_subscores(*(out[k] for k in V2_MULTIPLIERS), ep=out["ep"], ttc=out["ttc"],
                                        lk=out["lk"], hc=out["hc"], ec=out.get("ec", np.nan))
    return out
