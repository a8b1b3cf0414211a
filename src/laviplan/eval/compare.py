"""Comparisons on common ground: several models' ADE/FDE on the samples that *all* of them parsed.

A model's own mean is over the answers it parsed, so two models that parse different samples are
averaged over different scenes (a model that parses only the easy ones looks better).
:func:`compare_on_common_ground` scores every model on the intersection of the parsed samples,
per subset (all / easy / hard), and keeps each model's own parse rate (over every sample) beside
it; :func:`format_comparison_table` prints that table and says on how many samples it stands.

>>> import numpy as np
>>> from pathlib import Path
>>> from laviplan.data.roadwork import RoadworkSample
>>> gt = [RoadworkSample(i, Path("x.jpg"), 100, 100, np.array([[50.0, 99.0], [50.0, 10.0]])) for i in "abc"]
>>> off = lambda dx: np.array([[50.0 + dx, 99.0], [50.0 + dx, 10.0]])
>>> res = compare_on_common_ground(gt, {"A": {"a": off(1), "b": off(1), "c": None},
...                                     "B": {"a": off(3), "b": None, "c": off(0)}}, num_points=2)
>>> res["n_common"], res["models"]["A"]["all"]["ade_px"], res["models"]["B"]["all"]["ade_px"]
(1, 1.0, 3.0)
>>> round(res["models"]["B"]["all"]["parse_rate"], 3)
0.667
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from laviplan.metrics import HARD_THRESHOLD

__all__ = ["compare_on_common_ground", "format_comparison_table"]

_KEYS = ("ade_px", "fde_px", "ade_pct", "fde_pct")


def compare_on_common_ground(
    samples: Sequence[Any],
    predictions: Mapping[str, Mapping[str, Any]],
    hard_threshold: float = HARD_THRESHOLD,
    num_points: int = 20,
) -> dict[str, Any]:
    """Score each model of ``predictions`` (``name -> {id -> (N, 2) points or None}``) on the
    samples every model parsed.

    A sample a model has no prediction for counts as unparsed for that model. Returns::

        {"n": samples scored, "n_common": samples all models parsed,
         "common": {"all" | "easy" | "hard": count}, "common_ids": [...],
         "models": {name: {"all" | "easy" | "hard": {"n", "ade_px", "fde_px", "ade_pct", "fde_pct",
                                                     "parse_rate", "n_parsed", "n_total"}}}}

    where ``n`` and the errors are on the common samples of that subset (None when there are
    none) and ``parse_rate`` / ``n_parsed`` / ``n_total`` are the model's own, over every sample
    of the subset.
    """
    from laviplan.eval.roadwork import score_rows

    if not predictions:
        raise ValueError("no models to compare")
    rows: dict[str, dict[str, dict[str, Any]]] = {}
    for name, preds in predictions.items():
        full = {s.id: preds.get(s.id) for s in samples}
        rows[name] = {r["id"]: r for r in score_rows(samples, full, hard_threshold, num_points)}
    ids = [s.id for s in samples]
    subset_of = {i: next(iter(rows.values()))[i]["subset"] for i in ids}
    common = [i for i in ids if all(rows[n][i]["parsed"] for n in rows)]
    in_sub = lambda sub, xs: [i for i in xs if sub == "all" or subset_of[i] == sub]  # noqa: E731
    out: dict[str, Any] = {
        "n": len(ids),
        "n_common": len(common),
        "common": {sub: len(in_sub(sub, common)) for sub in ("all", "easy", "hard")},
        "common_ids": common,
        "models": {},
    }
    for name, by_id in rows.items():
        block = {}
        for sub in ("all", "easy", "hard"):
            chosen = [by_id[i] for i in in_sub(sub, common)]
            total = in_sub(sub, ids)
            parsed = sum(by_id[i]["parsed"] for i in total)
            block[sub] = {
                "n": len(chosen),
                **{k: float(np.mean([r[k] for r in chosen])) if chosen else None for k in _KEYS},
                "parse_rate": parsed / len(total) if total else None,
                "n_parsed": parsed,
                "n_total": len(total),
            }
        out["models"][name] = block
    return out


def _f(v: float | None, pct: bool = False) -> str:
    return "-" if v is None else (f"{100 * v:.1f}%" if pct else f"{v:.2f}")


def format_comparison_table(
    result: Mapping[str, Any],
    labels: Mapping[str, str] | None = None,
    extra: Mapping[str, Mapping[str, str]] | None = None,
) -> str:
    """Markdown: ADE% / FDE% Easy / Hard on the common samples, each model's parse rate beside
    them, optional ``extra`` columns (``name -> {column: text}``), and a line saying how many
    samples the errors stand on."""
    labels = labels or {n: n for n in result["models"]}
    cols = list(next(iter(extra.values())).keys()) if extra else []
    head = ["Method", "ADE% Easy", "ADE% Hard", "FDE% Easy", "FDE% Hard", "parse rate (all / easy / hard)", *cols]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, label in labels.items():
        m = result["models"][name]
        rates = " / ".join(_f(m[sub]["parse_rate"], True) for sub in ("all", "easy", "hard"))
        cells = [label, _f(m["easy"]["ade_pct"]), _f(m["hard"]["ade_pct"]), _f(m["easy"]["fde_pct"]),
                 _f(m["hard"]["fde_pct"]), rates, *[(extra or {}).get(name, {}).get(c, "-") for c in cols]]
        lines.append("| " + " | ".join(cells) + " |")
    c = result["common"]
    lines += ["", f"ADE/FDE: means over the {result['n_common']} of {result['n']} samples that every model above "
              f"parsed ({c['easy']} easy, {c['hard']} hard), the same samples for every row; parse rate: each "
              "model's own, over all samples."]
    return "\n".join(lines)
