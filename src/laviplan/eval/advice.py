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

from laviplan.actions import ALL_ACTIONS, Action, Direction, Speed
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


def draw_confusion(matrix, path, title: str = "advice confusion (rows: expert, cols: advisor)") -> None:
    """Write the confusion matrix as a PNG heat map with labelled axes (OpenCV, no matplotlib)."""
    import cv2

    m = np.asarray(matrix, dtype=np.float64)
    short = {"Straight": "Str", "LeftChange": "LChg", "RightChange": "RChg"}
    labels = [short.get(a.direction.token, a.direction.token) + "/" + a.speed.token for a in ALL_ACTIONS]
    cols = labels + ["none"]
    cell, left, top = 28, 130, 150
    h, w = top + cell * m.shape[0] + 10, left + cell * m.shape[1] + 10
    img = np.full((h, w, 3), 255, np.uint8)
    row_sum = m.sum(1, keepdims=True)
    frac = np.divide(m, row_sum, out=np.zeros_like(m), where=row_sum > 0)
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            v = frac[i, j]
            color = (int(255 - 200 * v), int(255 - 120 * v), 255) if j != i else (int(255 - 200 * v), 255, int(255 - 200 * v))
            x0, y0 = left + j * cell, top + i * cell
            cv2.rectangle(img, (x0, y0), (x0 + cell - 1, y0 + cell - 1), color, -1)
            if m[i, j]:
                cv2.putText(img, str(int(m[i, j])), (x0 + 3, y0 + 18), cv2.FONT_HERSHEY_PLAIN, 0.8, (0, 0, 0), 1)
    for i, lab in enumerate(labels):
        cv2.putText(img, lab, (4, top + i * cell + 18), cv2.FONT_HERSHEY_PLAIN, 0.8, (0, 0, 0), 1)
    for j, lab in enumerate(cols):
        # vertical column labels: draw on a strip and rotate
        strip = np.full((cell, top - 30, 3), 255, np.uint8)
        cv2.putText(strip, lab, (2, 18), cv2.FONT_HERSHEY_PLAIN, 0.8, (0, 0, 0), 1)
        rot = cv2.rotate(strip, cv2.ROTATE_90_COUNTERCLOCKWISE)
        img[30:top, left + j * cell : left + (j + 1) * cell] = rot
    cv2.putText(img, title, (4, 18), cv2.FONT_HERSHEY_PLAIN, 1.0, (0, 0, 0), 1)
    cv2.imwrite(str(path), img)


def advise_scenes(model_dir: str, rows: list[dict[str, Any]], gen_cfg: Any = None) -> list[str]:
    """Completions of a saved advisor folder for DAG-style rows (images are opened here)."""
    from PIL import Image

    from laviplan.eval.generate import generate_completions, load_for_generation

    model, processor = load_for_generation(model_dir)
    opened = [dict(r, images=[Image.open(p).convert("RGB") for p in r["images"]]) for r in rows]
    return generate_completions(model, processor, opened, gen_cfg)
