"""Advice accuracy: how often the advisor's primitive matches the expert's.

Metrics over the scenes scored: ``all_match`` (direction AND speed), ``direction_acc``,
``speed_acc``, ``parse_rate``, and per-class precision / recall / support for the 20 primitives,
the 5 directions and the 4 speeds. An unparseable prediction counts as wrong everywhere and as
predicted class "none" in the confusion matrix.

>>> from laviplan.actions import parse_action
>>> m = score_advice({"a": "<Left, Acc>", "b": "<Left, Keep>", "c": "junk"},
...                  {k: parse_action("<Left, Acc>") for k in "abc"})
>>> round(m["all_match"], 3), round(m["direction_acc"], 3), round(m["speed_acc"], 3), round(m["parse_rate"], 3)
(0.333, 0.667, 0.333, 0.667)
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from laviplan.actions import ALL_ACTIONS, Action, Direction, Speed, format_action
from laviplan.answers import read_action

__all__ = ["score_advice", "confusion_matrix", "draw_confusion"]


def _per_class(pred: list[Any], gold: list[Any], classes: list[Any]) -> dict[str, dict[str, float]]:
    out = {}
    for c in classes:
        tp = sum(p == c and g == c for p, g in zip(pred, gold))
        n_pred = sum(p == c for p in pred)
        n_gold = sum(g == c for g in gold)
        key = c.token if hasattr(c, "token") else str(c)
        out[key] = {
            "precision": tp / n_pred if n_pred else 0.0,
            "recall": tp / n_gold if n_gold else 0.0,
            "support": n_gold,
        }
    return out


def confusion_matrix(pred: list[Action | None], gold: list[Action]) -> np.ndarray:
    """(20, 21) counts: rows are expert primitives, columns predictions (last column: unparsed)."""
    m = np.zeros((len(ALL_ACTIONS), len(ALL_ACTIONS) + 1), dtype=np.int64)
    for p, g in zip(pred, gold):
        m[g.index, p.index if p is not None else len(ALL_ACTIONS)] += 1
    return m


def score_advice(predictions: Mapping[str, Any], targets: Mapping[str, Action]) -> dict[str, Any]:
    """Score ``token -> completion or primitive text`` against ``token -> expert Action``.

    Every target token needs a prediction and every prediction a target; otherwise a ValueError
    names the tokens.
    """
    missing = sorted(set(targets) - set(predictions))
    extra = sorted(set(predictions) - set(targets))
    if missing:
        raise ValueError(f"no prediction for {len(missing)} scene(s): {', '.join(missing[:5])}")
    if extra:
        raise ValueError(f"prediction(s) for unknown scene token(s): {', '.join(extra[:5])}")
    tokens = sorted(targets)
    gold = [targets[t] for t in tokens]
    pred = [read_action(predictions[t]) for t in tokens]
    n = len(tokens)
    if n == 0:
        raise ValueError("no scenes to score")
    return {
        "n": n,
        "parse_rate": sum(p is not None for p in pred) / n,
        "all_match": sum(p == g for p, g in zip(pred, gold)) / n,
        "direction_acc": sum(p is not None and p.direction == g.direction for p, g in zip(pred, gold)) / n,
        "speed_acc": sum(p is not None and p.speed == g.speed for p, g in zip(pred, gold)) / n,
        "per_primitive": _per_class(pred, gold, list(ALL_ACTIONS)),
        "per_direction": _per_class([p and p.direction for p in pred], [g.direction for g in gold], list(Direction)),
        "per_speed": _per_class([p and p.speed for p in pred], [g.speed for g in gold], list(Speed)),
        "confusion": confusion_matrix(pred, gold).tolist(),
    }


def draw_confusion(matrix, path, title: str = "advice confusion") -> None:
    """Write the (20, 21) confusion matrix (:func:`confusion_matrix`) as a PNG: counts and
    row-normalised shares, rows the expert's primitive, columns the advisor's ("none" = unparsed)."""
    from laviplan.viz.plots import confusion_figure, save_figure

    labels = [format_action(a) for a in ALL_ACTIONS]
    fig = confusion_figure(matrix, labels, labels + ["none (unparsed)"], title,
                           row_axis="expert primitive", col_axis="advisor's primitive")
    save_figure(fig, path)


def advise_scenes(model_dir: str, rows: list[dict[str, Any]], gen_cfg: Any = None) -> list[str]:
    """Completions of a saved advisor folder for DAG-style rows (images are opened here)."""
    from PIL import Image

    from laviplan.eval.generate import generate_completions, load_for_generation

    model, processor = load_for_generation(model_dir)
    opened = [dict(r, images=[Image.open(p).convert("RGB") for p in r["images"]]) for r in rows]
    return generate_completions(model, processor, opened, gen_cfg)
