"""The gate: an SFT model enters a comparison only if its answers depend on its input.

Measured on **development scenes**, disjoint from every training pool and from the claims' test
scenes (LaViPlan: the synth-road val scenes after the test scenes; the advisor: synth-bev's
``val`` split). Three criteria (:func:`gate_verdict`):

1. **image use**: the model's *own* greedy completion for a scene (reasoning and answer, so image
   use that the reasoning carries counts) is scored teacher-forced with the scene's image and with
   another scene's image (:mod:`laviplan.eval.image_use`). The mean per-token NLL gap
   (other image - own image) must be at least ``min_gap``: the lower bound of its 95 % bootstrap
   interval lies above ``min_gap``, a minimum effect size, not merely above 0;
2. **every supported class recalled**: every true class with at least ``support`` (5 %) of the dev
   scenes is answered correctly on at least ``min_recall`` (10 %) of its scenes;
3. **accuracy above the majority**: the one-sided 95 % Clopper-Pearson lower bound of the accuracy
   exceeds the share of the most common true class (what answering that class always would score).

The arms trained from the gated model (RFT, DAG, the baselines) are scored on the same dev scenes
by :func:`arm_verdict` (criteria 2 and 3): a claim holds only if its method arm passes them in
every seed it uses. Classes: LaViPlan, the answer trajectory's manoeuvre (keep / left / right /
stop); the advisor, the motion primitive.

>>> c = class_stats(["a", "b", "a", None], ["a", "b", "b", "b"], support=0.05)
>>> c["n_classes"], c["n_distinct"], c["accuracy"], c["majority_share"], c["recall"]
(2, 2, 0.5, 0.75, {'a': 1.0, 'b': 0.3333})
"""

from __future__ import annotations

from collections import Counter
from typing import Any, Sequence

__all__ = ["class_stats", "arm_verdict", "gate_verdict"]


def class_stats(predicted: Sequence[str | None], truth: Sequence[str], support: float = 0.05) -> dict[str, Any]:
    """Supported true classes, their recall, distinct answers, accuracy (with its one-sided 95 %
    lower bound) and the majority share. An unparsed answer (None) is wrong."""
    from laviplan.metrics.inference import binomial_lower_bound

    if len(predicted) != len(truth) or not truth:
        raise ValueError(f"class_stats: {len(predicted)} predictions for {len(truth)} true classes")
    n = len(truth)
    counts = Counter(truth)
    supported = sorted(c for c, k in counts.items() if k / n >= support)
    answered = Counter(p for p in predicted if p is not None)
    majority, top = counts.most_common(1)[0]
    correct = sum(p == t for p, t in zip(predicted, truth))
    hits = Counter(t for p, t in zip(predicted, truth) if p == t)
    return {
        "classes_with_support": supported,
        "n_classes": len(supported),
        "recall": {c: round(hits[c] / counts[c], 4) for c in supported},
        "answered": dict(answered.most_common()),
        "n_distinct": len(answered),
        "accuracy": round(correct / n, 4),
        "accuracy_lower95": round(binomial_lower_bound(correct, n), 4),
        "majority_class": majority,
        "majority_share": round(top / n, 4),
        "n": n,
    }


def arm_verdict(classes: dict[str, Any], min_recall: float = 0.10) -> dict[str, Any]:
    """Criteria 2 and 3 of one arm's :func:`class_stats`: ``{"passed", "failed", "classes"}``."""
    failed = []
    low = {c: r for c, r in classes["recall"].items() if r < min_recall}
    if low:
        failed.append("recall below {:.0%} for supported class(es) {}".format(
            min_recall, ", ".join(f"{c} ({r:.3f})" for c, r in low.items())))
    if not classes["accuracy_lower95"] > classes["majority_share"]:
        failed.append(f"accuracy {classes['accuracy']:.3f} (one-sided 95% lower bound {classes['accuracy_lower95']:.3f}) "
                      f"not above the majority share {classes['majority_share']:.3f}")
    return {"passed": not failed, "failed": failed, "classes": classes}


def gate_verdict(image: dict[str, Any], classes: dict[str, Any], min_gap: float,
                 min_recall: float = 0.10) -> dict[str, Any]:
    """All three criteria for the gated (SFT) model: ``{"passed", "failed": [reasons], "image_use",
    "classes", "min_gap"}``. ``image`` is :func:`laviplan.eval.image_use.image_use`'s result; its
    ``completion`` gap is the criterion."""
    failed = []
    whole = image["completion"]
    lo = whole["gap_ci95"][0]
    if lo is None or not lo > min_gap:
        failed.append(f"own-completion NLL gap {whole['gap']} (95% CI {whole['gap_ci95']}) is not clearly above "
                      f"the minimum effect {min_gap}")
    failed += arm_verdict(classes, min_recall)["failed"]
    return {"passed": not failed, "failed": failed, "image_use": image, "classes": classes, "min_gap": min_gap}
