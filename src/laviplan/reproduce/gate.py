"""The gate: an SFT model enters a comparison only if its answers depend on its input.

Three conditions, all measured on held-out test scenes (:func:`gate_verdict`):

1. **image use**: the answer-token NLL with shuffled images exceeds the NLL with the true images,
   the 95 % bootstrap interval of the mean gap lying above 0 (:mod:`laviplan.eval.image_use`);
2. **distinct answers**: the greedy answers take at least as many distinct classes (LaViPlan: the
   answer trajectory's manoeuvre keep / left / right / stop; the advisor: the primitive) as the
   test set has classes with at least ``support`` (5 %) of the scenes;
3. **accuracy above the majority**: the share of test scenes whose answer's class is the true one
   exceeds the share of the most common true class (what answering one class always would score).

>>> c = class_stats(["a", "b", "a", None], ["a", "b", "b", "b"], support=0.05)
>>> c["n_classes"], c["n_distinct"], c["accuracy"], c["majority_share"]
(2, 2, 0.5, 0.75)
"""

from __future__ import annotations

from collections import Counter
from typing import Any, Sequence

__all__ = ["class_stats", "gate_verdict"]


def class_stats(predicted: Sequence[str | None], truth: Sequence[str], support: float = 0.05) -> dict[str, Any]:
    """Distinct answered classes, supported true classes, accuracy and the majority share."""
    if len(predicted) != len(truth) or not truth:
        raise ValueError(f"class_stats: {len(predicted)} predictions for {len(truth)} true classes")
    n = len(truth)
    counts = Counter(truth)
    supported = sorted(c for c, k in counts.items() if k / n >= support)
    answered = Counter(p for p in predicted if p is not None)
    majority, top = counts.most_common(1)[0]
    return {
        "classes_with_support": supported,
        "n_classes": len(supported),
        "answered": dict(answered.most_common()),
        "n_distinct": len(answered),
        "accuracy": round(sum(p == t for p, t in zip(predicted, truth)) / n, 4),
        "majority_class": majority,
        "majority_share": round(top / n, 4),
        "n": n,
    }


def gate_verdict(image: dict[str, Any], classes: dict[str, Any]) -> dict[str, Any]:
    """``{"passed", "failed": [reasons], "image_use": image, "classes": classes}``."""
    failed = []
    if not image.get("clearly_above_zero"):
        failed.append(f"answer NLL gap {image.get('gap')} (95% CI {image.get('gap_ci95')}) is not clearly above 0")
    if classes["n_distinct"] < classes["n_classes"]:
        failed.append(f"{classes['n_distinct']} distinct answers < {classes['n_classes']} classes with support")
    if not classes["accuracy"] > classes["majority_share"]:
        failed.append(f"accuracy {classes['accuracy']} <= majority share {classes['majority_share']}")
    return {"passed": not failed, "failed": failed, "image_use": image, "classes": classes}
