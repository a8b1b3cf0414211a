"""The laviplan protocol: ADE / FDE in pixels and in % of the resolution on all / Easy / Hard,
the straight baseline, the reasoning metrics, and their table and chart."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from laviplan.config import ConfigError
from laviplan.data.roadwork import RoadworkSample
from laviplan.eval.roadwork.predictions import _check_ids
from laviplan.metrics import HARD_THRESHOLD, ade, ade_pct, fde, fde_pct, is_hard

__all__ = [
    "score_reasoning",
    "score_predictions",
    "score_rows",
    "straight_baseline",
    "format_table",
    "draw_summary",
    "BASELINE_Y_NEAR",
    "BASELINE_Y_FAR",
    "SUBSETS",
]

#: The straight baseline's first and last point, as fractions of the image height.
BASELINE_Y_NEAR = 1.0
BASELINE_Y_FAR = 0.45
SUBSETS = ("all", "easy", "hard")


def score_reasoning(
    samples: Sequence[RoadworkSample],
    completions: dict[str, str],
    hard_threshold: float = HARD_THRESHOLD,
) -> dict[str, Any]:
    """Reasoning metrics of completions (in the image's own pixels), by subset.

    ``consistency``: does the answer's lateral behaviour match the manoeuvre the ``<think>`` text
    states (:func:`laviplan.metrics.text.consistency_rate`: ``rate``, ``scored``, ``stated_rate``,
    ``n``); ``hazard_recall``: share of the ground-truth hazards (description and objects) that the
    reasoning names (:func:`laviplan.metrics.text.hazard_recall_rate`).

    >>> from pathlib import Path
    >>> s = RoadworkSample("a", Path("a.jpg"), 200, 100, np.array([[100.0, 99.0], [60.0, 10.0]]),
    ...                    description="Cones close the right lane; shift left.")
    >>> r = score_reasoning([s], {"a": "<think>cones, shift left</think><answer>[[100, 99], [70, 10]]</answer>"})
    >>> r["all"]["consistency"]["rate"], r["all"]["hazard_recall"]["recall"]
    (1.0, 0.5)
    """
    from laviplan.metrics.text import consistency_rate, hazard_recall_rate

    out: dict[str, Any] = {}
    for name in SUBSETS:
        chosen = [
            s for s in samples
            if s.id in completions
            and (name == "all" or (name == "hard") == bool(is_hard(s.trajectory, s.width, hard_threshold)))
        ]
        texts = [completions[s.id] for s in chosen]
        out[name] = {
            "consistency": consistency_rate(texts, [s.width for s in chosen], [s.height for s in chosen]),
            "hazard_recall": hazard_recall_rate(
                texts, [s.description for s in chosen], [s.objects for s in chosen]
            ),
        }
    return out


def straight_baseline(
    samples: Sequence[RoadworkSample], num_points: int = 20
) -> dict[str, np.ndarray]:
    """The drive-straight-up-the-middle prediction for each sample (see the module docstring)."""
    t = np.linspace(0.0, 1.0, num_points)
    ys = BASELINE_Y_NEAR + t * (BASELINE_Y_FAR - BASELINE_Y_NEAR)
    return {
        s.id: np.stack([np.full(num_points, s.width / 2.0), ys * s.height], axis=1) for s in samples
    }


def score_rows(
    samples: Sequence[RoadworkSample],
    predictions: dict[str, np.ndarray | None],
    hard_threshold: float = HARD_THRESHOLD,
    num_points: int = 20,
) -> list[dict[str, Any]]:
    """One row per sample that has a prediction: id, subset, parsed and its four errors."""
    rows = []
    for s in samples:
        if s.id not in predictions:
            continue
        gt = np.asarray(s.trajectory, dtype=np.float64)
        if gt.shape != (num_points, 2):
            raise ConfigError(
                f"ground truth of {s.id} has {len(gt)} points, expected num_points={num_points}"
            )
        pred = predictions[s.id]
        ok = pred is not None and np.shape(pred) == (num_points, 2)
        row = {
            "id": s.id,
            "subset": "hard" if is_hard(gt, s.width, hard_threshold) else "easy",
            "parsed": bool(ok),
            "ade_px": None,
            "fde_px": None,
            "ade_pct": None,
            "fde_pct": None,
        }
        if ok:
            row.update(
                ade_px=float(ade(pred, gt)),
                fde_px=float(fde(pred, gt)),
                ade_pct=float(ade_pct(pred, gt, s.width, s.height)),
                fde_pct=float(fde_pct(pred, gt, s.width, s.height)),
            )
        rows.append(row)
    return rows


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    parsed = [r for r in rows if r["parsed"]]
    out: dict[str, Any] = {
        "n": len(rows),
        "n_parsed": len(parsed),
        "parse_rate": len(parsed) / len(rows) if rows else None,
    }
    for key in ("ade_px", "fde_px", "ade_pct", "fde_pct"):
        out[key] = float(np.mean([r[key] for r in parsed])) if parsed else None
    return out


def score_predictions(
    samples: Sequence[RoadworkSample],
    predictions: dict[str, np.ndarray | None],
    hard_threshold: float = HARD_THRESHOLD,
    allow_missing: bool = False,
    num_points: int = 20,
) -> dict[str, Any]:
    """``{"all" | "easy" | "hard": {n, n_parsed, parse_rate, ade_px, fde_px, ade_pct, fde_pct}}``.

    Ids not in the dataset are an error; dataset ids without a prediction are an error unless
    ``allow_missing``, in which case they are left out (``n_missing`` says how many). Means are
    over the parsed predictions (None when there are none).
    """
    scored = _check_ids(samples, predictions, allow_missing)
    rows = score_rows(scored, predictions, hard_threshold, num_points)
    out = {
        name: _summary([r for r in rows if name == "all" or r["subset"] == name])
        for name in SUBSETS
    }
    out["n_missing"] = len(samples) - len(scored)
    return out


def _cell(v: Any, fmt: str) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return format(v, fmt)


def format_table(metrics: dict[str, Any], baseline: dict[str, Any] | None = None) -> str:
    """The metrics (and the baseline) as an aligned text table."""
    head = f"{'':<26}{'n':>6}{'parsed':>8}{'ADE px':>9}{'FDE px':>9}{'ADE %':>8}{'FDE %':>8}"
    lines = [head, "-" * len(head)]
    for label, m in [("predictions", metrics)] + (
        [("straight baseline", baseline)] if baseline else []
    ):
        for name in SUBSETS:
            r = m[name]
            rate = _cell(None if r["parse_rate"] is None else 100 * r["parse_rate"], ".1f")
            lines.append(
                f"{label + ' / ' + name:<26}{r['n']:>6}{rate + '%' if rate != '-' else '-':>8}"
                f"{_cell(r['ade_px'], '.2f'):>9}{_cell(r['fde_px'], '.2f'):>9}"
                f"{_cell(r['ade_pct'], '.2f'):>8}{_cell(r['fde_pct'], '.2f'):>8}"
            )
    return "\n".join(lines)


def draw_summary(metrics: dict[str, Any], baseline: dict[str, Any] | None, path: str | os.PathLike) -> Path:
    """ADE % and FDE % of resolution on all / Easy / Hard as grouped bars, the predictions beside
    the straight baseline on the same samples."""
    from laviplan.viz.plots import bars_figure, save_figure

    def cells(m: dict[str, Any]) -> dict[str, float | None]:
        return {f"{k.split('_')[0].upper()} {name}": m[name][k] for k in ("ade_pct", "fde_pct") for name in SUBSETS}

    values = {"predictions": cells(metrics)}
    if baseline is not None:
        values["straight baseline"] = cells(baseline)
    n = metrics["all"]["n"]
    fig = bars_figure(values, f"ROADWork displacement on {n} samples (parse rate "
                      f"{100 * (metrics['all']['parse_rate'] or 0):.1f} %; means over parsed answers)",
                      "% of image resolution")
    return save_figure(fig, path)[0]


def _reasoning_lines(reasoning: dict[str, Any]) -> list[str]:
    c, h = reasoning["all"]["consistency"], reasoning["all"]["hazard_recall"]
    rate = "-" if c["rate"] is None else f"{100 * c['rate']:.1f}%"
    recall = "-" if h["recall"] is None else f"{100 * h['recall']:.1f}%"
    lines = [f"reasoning-action consistency {rate} (of {c['scored']} with a stated manoeuvre and a parsed answer); "
             f"hazard-mention recall {recall} (over {h['scored']} samples)"]
    models = reasoning["models"]
    if "skipped" in models:
        lines.append(models["skipped"])
    else:
        lines.append("reasoning vs description: " + ", ".join(
            f"{k} {v:.3f}" for k, v in models.items() if isinstance(v, float)) + f" (n={models['n']})")
    return lines
