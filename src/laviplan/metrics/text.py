"""Reasoning metrics: reasoning-action consistency and hazard-mention recall. Pure python + numpy.

LaViPlan's diagnosis is *vision-language-action misalignment*: the reasoning names the hazard
("the right lane is blocked by cones, shift left") while the trajectory drives through it. This
module makes that measurable without any model.

Manoeuvre stated in the reasoning (:func:`parse_maneuver`)
----------------------------------------------------------
The reasoning is the ``<think>`` block, or the text before ``<answer>`` when there is no think block
(:func:`laviplan.answers.think_text`).
It is lower-cased and scanned with three rule sets, each match skipped when one of the three
words before it (in the same clause) is a negation (``not``, ``no``, ``never``, ``don't``,
``avoid``, ``without``, ...):

* **lateral**: a motion verb (shift, steer, move, merge, change, veer, swerve, nudge, bear, turn,
  go, head, pass, drift, edge, keep, stay, drive, pull, lean) followed within three words by
  ``left`` or ``right`` ("shift slightly to the left", "move into the right lane"). A hazard
  description such as "the right lane is closed" has no motion verb before the direction, so it
  does not count.
* **stop**: stop, halt, brake, slow (down), decelerate, yield, wait, "reduce speed".
* **keep**: keep / stay / remain / maintain / continue / follow / proceed / go / drive followed
  within three words by lane, straight, course, path, ahead or forward; or "straight ahead".

The label is, in priority order: the *last* lateral match (the reasoning's conclusion comes
last), else ``"stop"``, else ``"keep"``, else None (nothing stated).

Lateral behaviour of the trajectory (:func:`trajectory_maneuver`)
-----------------------------------------------------------------
Image-plane points, pixels, origin top-left. The start is the end point nearer the camera (the
larger ``y``), so either point order works. With ``dx = x_end - x_start``:

* ``"stop"`` if the path's arc length is below ``stop_length_pct`` (default 10) % of the image
  height (ROADWork paths are equidistant in space, so a real stop is rare there);
* ``"left"`` if ``dx <= -lateral_pct`` % of the width, ``"right"`` if ``dx >= +lateral_pct`` %
  (default 5 %); else ``"keep"``.

The image-plane offset is a proxy: on a curving road, lane keeping also moves sideways in the
image. Both thresholds are arguments everywhere they are used.

Consistency (:func:`is_consistent`): ``left`` / ``right`` need the same trajectory label; ``keep``
and ``stop`` are consistent with a ``keep`` or ``stop`` trajectory (neither states a lateral move).
Because a curve moves a lane-keeping path sideways in the image, a road curve that the reasoning
names ("the road curves right", "follow the bend to the left"; :func:`parse_curve`) also allows a
trajectory label in that direction.

Hazard-mention recall (:func:`hazard_recall`)
---------------------------------------------
Ground-truth hazards are the canonical hazard classes (:data:`HAZARD_LEXICON`) of the ROADWork
``objects`` categories plus those named in the ground-truth ``description``; the recall is the share
of them that the reasoning names. None when the ground truth names no hazard.

>>> text = "<think>The right lane is closed by cones; shift slightly to the left.</think><answer>[]</answer>"
>>> parse_maneuver(text)
'left'
>>> trajectory_maneuver([[100, 190], [80, 100], [60, 10]], width=200, height=200)
'left'
>>> maneuver_consistency(text, [[100, 190], [80, 100], [60, 10]], width=200, height=200)
True
>>> sorted(hazard_mentions("Two workers next to orange cones and a barricade."))
['barrier', 'cone', 'worker']
>>> hazard_recall(text, objects=[{"category_id": "Cone"}, {"category_id": "Worker"}])
0.5
"""

from __future__ import annotations

import re
from typing import Any, Iterable, Sequence

import numpy as np

from laviplan.answers import completion_text, parse_trajectory, think_text

__all__ = [
    "MANEUVERS",
    "HAZARD_LEXICON",
    "DEFAULT_LATERAL_PCT",
    "DEFAULT_STOP_LENGTH_PCT",
    "parse_maneuver",
    "parse_curve",
    "trajectory_maneuver",
    "is_consistent",
    "maneuver_consistency",
    "consistency_rate",
    "hazard_mentions",
    "ground_truth_hazards",
    "hazard_recall",
    "hazard_recall_rate",
]

#: The manoeuvre labels, shared by the reasoning parser and the trajectory classifier.
MANEUVERS = ("keep", "left", "right", "stop")
#: |x_end - x_start| at or above this % of the image width is a lateral move.
DEFAULT_LATERAL_PCT = 5.0
#: A path shorter than this % of the image height (arc length) counts as a stop.
DEFAULT_STOP_LENGTH_PCT = 10.0

_NEGATIONS = {"not", "no", "never", "don't", "dont", "doesn't", "cannot", "can't", "avoid", "without", "nor"}
_WORD = r"[a-z']+"
_GAP = rf"(?:\W+{_WORD}){{0,3}}?\W+"  # up to three words in between
_LATERAL_VERB = (
    r"(?:shift|steer|mov|merg|chang|veer|swerv|nudg|bear|turn|go|head|pass|drift|edg|keep|stay|"
    r"driv|pull|lean)(?:e|es|ed|s|ing|ting)?"
)
_LATERAL = re.compile(rf"\b(?P<verb>{_LATERAL_VERB}){_GAP}(?P<dir>left|right)\b")
_STOP = re.compile(
    r"\b(?P<verb>stop(?:s|ping|ped)?|halt(?:s|ing)?|brak(?:e|es|ing)|slow(?:s|ing)?|"
    r"decelerat(?:e|es|ing)|yield(?:s|ing)?|wait(?:s|ing)?|reduc(?:e|ing) (?:the )?speed)\b"
)
_KEEP = re.compile(
    r"\b(?P<verb>(?:keep|stay|remain|maintain|continu|follow|proceed|go|driv)(?:e|es|s|ing)?)"
    rf"{_GAP}(?:lane|straight|course|path|ahead|forward)\b|\b(?P<verb2>straight) ahead\b"
)
_CURVE = re.compile(rf"\b(?P<verb>curv(?:e|es|ed|ing)|bend(?:s|ing)?){_GAP}(?P<dir>left|right)\b")
def _negated(text: str, start: int) -> bool:
    clause = re.split(r"[.;,:!?]", text[max(0, start - 40) : start])[-1]  # negation stops at punctuation
    before = re.findall(_WORD, clause)[-3:]
    return any(w in _NEGATIONS or w.endswith("n't") for w in before)


def _matches(pattern: re.Pattern, text: str) -> list[re.Match]:
    out = []
    for m in pattern.finditer(text):
        verb_start = m.start("verb") if m.group("verb") else m.start()
        if not _negated(text, verb_start):
            out.append(m)
    return out


def parse_maneuver(completion: Any) -> str | None:
    """The manoeuvre the reasoning states: ``"keep"``, ``"left"``, ``"right"``, ``"stop"`` or None.

    Rules and priorities are in the module docstring.

    >>> parse_maneuver("<think>Cones block the right lane, so merge into the left lane.</think>")
    'left'
    >>> parse_maneuver("<think>Do not steer right. Keep the lane and slow down.</think>")
    'stop'
    >>> parse_maneuver("<think>Road clear, continue straight ahead.</think>")
    'keep'
    >>> parse_maneuver("<think>The left lane is closed.</think>") is None
    True
    """
    text = think_text(completion).lower()
    if not text:
        return None
    lateral = _matches(_LATERAL, text)
    if lateral:
        return lateral[-1].group("dir")
    if _matches(_STOP, text):
        return "stop"
    if _matches(_KEEP, text):
        return "keep"
    return None


def parse_curve(completion: Any) -> str | None:
    """The direction of a road curve the reasoning names (``"left"`` / ``"right"``), or None.

    >>> parse_curve("<think>The road curves right; keep our lane and follow the curve right.</think>")
    'right'
    """
    found = _matches(_CURVE, think_text(completion).lower())
    return found[-1].group("dir") if found else None


def trajectory_maneuver(
    trajectory: Any,
    width: float,
    height: float,
    lateral_pct: float = DEFAULT_LATERAL_PCT,
    stop_length_pct: float = DEFAULT_STOP_LENGTH_PCT,
) -> str | None:
    """The lateral behaviour of an image-plane trajectory: keep / left / right / stop (or None).

    None for an unusable trajectory (fewer than 2 finite points) or image size.

    >>> trajectory_maneuver([[100, 190], [103, 100], [104, 10]], width=200, height=200)
    'keep'
    >>> trajectory_maneuver([[140, 10], [120, 100], [100, 190]], width=200, height=200)  # far-to-near
    'right'
    >>> trajectory_maneuver([[100, 190], [100, 185]], width=200, height=200)
    'stop'
    """
    try:
        pts = np.asarray(trajectory, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if pts.ndim != 2 or pts.shape[0] < 2 or pts.shape[1] != 2 or not np.isfinite(pts).all():
        return None
    if not (width and height and width > 0 and height > 0):
        return None
    if pts[0, 1] < pts[-1, 1]:  # ordered far-to-near: start at the point nearer the camera
        pts = pts[::-1]
    length = float(np.sqrt((np.diff(pts, axis=0) ** 2).sum(-1)).sum())
    if 100.0 * length / height < stop_length_pct:
        return "stop"
    dx_pct = 100.0 * (pts[-1, 0] - pts[0, 0]) / width
    if dx_pct <= -lateral_pct:
        return "left"
    if dx_pct >= lateral_pct:
        return "right"
    return "keep"


def is_consistent(stated: str, driven: str, curve: str | None = None) -> bool:
    """Whether a stated manoeuvre agrees with the trajectory's (see the module docstring).

    >>> is_consistent("stop", "keep"), is_consistent("keep", "right"), is_consistent("left", "left")
    (True, False, True)
    >>> is_consistent("keep", "right", curve="right")
    True
    """
    if curve is not None and driven == curve:
        return True
    if stated in ("left", "right"):
        return driven == stated
    return driven in ("keep", "stop")


def maneuver_consistency(
    completion: Any,
    trajectory: Any,
    width: float,
    height: float,
    lateral_pct: float = DEFAULT_LATERAL_PCT,
    stop_length_pct: float = DEFAULT_STOP_LENGTH_PCT,
) -> bool | None:
    """Whether the completion's reasoning agrees with ``trajectory`` (its own predicted path).

    None when the reasoning states no manoeuvre or the trajectory is unusable.
    """
    stated = parse_maneuver(completion)
    driven = trajectory_maneuver(trajectory, width, height, lateral_pct, stop_length_pct)
    if stated is None or driven is None:
        return None
    return is_consistent(stated, driven, parse_curve(completion))


def consistency_rate(
    completions: Sequence[Any],
    widths: Sequence[float] | float,
    heights: Sequence[float] | float,
    lateral_pct: float = DEFAULT_LATERAL_PCT,
    stop_length_pct: float = DEFAULT_STOP_LENGTH_PCT,
) -> dict[str, float | int | None]:
    """Reasoning-action consistency over a set of completions (each against its own answer).

    Returns ``rate`` (consistent / scored; None if nothing could be scored), ``scored`` (both a
    stated manoeuvre and a parseable trajectory), ``stated_rate`` (share stating a manoeuvre), ``n``.

    >>> c = ["<think>shift left</think><answer>[[100, 190], [60, 10]]</answer>",
    ...      "<think>keep the lane</think><answer>[[100, 190], [160, 10]]</answer>",
    ...      "<think>nothing</think><answer>[[100, 190], [100, 10]]</answer>"]
    >>> consistency_rate(c, 200, 200)
    {'rate': 0.5, 'scored': 2, 'stated_rate': 0.6667, 'n': 3}
    """
    n = len(completions)
    ws = widths if isinstance(widths, (list, tuple, np.ndarray)) else [widths] * n
    hs = heights if isinstance(heights, (list, tuple, np.ndarray)) else [heights] * n
    scored = consistent = stated_n = 0
    for c, w, h in zip(completions, ws, hs):
        stated = parse_maneuver(c)
        stated_n += stated is not None
        traj = parse_trajectory(c)
        if stated is None or traj is None:
            continue
        driven = trajectory_maneuver(traj, w, h, lateral_pct, stop_length_pct)
        if driven is None:
            continue
        scored += 1
        consistent += is_consistent(stated, driven, parse_curve(c))
    return {
        "rate": round(consistent / scored, 4) if scored else None,
        "scored": scored,
        "stated_rate": round(stated_n / n, 4) if n else None,
        "n": n,
    }


# --------------------------------------------------------------------------- hazards

#: Canonical hazard class -> regular expression of its mentions (lower-case text). The ROADWork
#: object categories (Cone, Drum, Barrier, Barricade, Fence, Vertical Panel, Tubular Marker,
#: Arrow Board, TTC Message Board, signs, Worker, Police Officer, Work Vehicle, Police Vehicle, Work
#: Equipment, ...) map onto these by the same patterns, so "Work Vehicle" and "truck" both count as
#: ``vehicle``.
HAZARD_LEXICON: dict[str, str] = {
    "cone": r"\b(?:traffic )?cones?\b|\bpylons?\b",
    "drum": r"\bdrums?\b|\bbarrels?\b",
    "barrier": r"\bbarriers?\b|\bbarricades?\b|\bjersey\b",
    "fence": r"\bfenc(?:e|es|ing)\b",
    "marker": r"\btubular markers?\b|\bvertical panels?\b|\bdelineators?\b|\bbollards?\b|\bposts?\b",
    "sign": r"\bsigns?\b|\bsignage\b|\barrow ?boards?\b|\bmessage boards?\b|\bboards?\b",
    "worker": r"\bworkers?\b|\bflaggers?\b|\bcrews?\b|\bpolice officers?\b|\bofficers?\b|\bpedestrians?\b|\bpeople\b|\bpersons?\b",
    "vehicle": r"\bvehicles?\b|\btrucks?\b|\bcars?\b|\bexcavators?\b|\bequipment\b|\bmachinery\b",
    "closure": r"\bclos(?:e|es|ed|ing|ure|ures)\b|\bblock(?:ed|s|ing)?\b|\bdetours?\b",
}
_HAZARD_RE = {name: re.compile(pat) for name, pat in HAZARD_LEXICON.items()}


def hazard_mentions(text: Any) -> set[str]:
    """The canonical hazard classes named in ``text`` (see :data:`HAZARD_LEXICON`).

    >>> sorted(hazard_mentions("Work Vehicle"))
    ['vehicle']
    """
    t = (text if isinstance(text, str) else completion_text(text)).lower()
    return {name for name, pat in _HAZARD_RE.items() if pat.search(t)}


def ground_truth_hazards(description: str | None = None, objects: Iterable[Any] | None = None) -> set[str]:
    """Hazard classes of a ground-truth record: its object categories plus its description's.

    ``objects`` are ROADWork objects (``{"category_id": "Cone", ...}``) or plain category strings.
    A description of ``"No Description"`` counts as none.

    >>> sorted(ground_truth_hazards("Lane closed ahead", [{"category_id": "Drum"}, "Cone"]))
    ['closure', 'cone', 'drum']
    """
    found: set[str] = set()
    if isinstance(description, str) and description.strip().lower() not in ("", "no description"):
        found |= hazard_mentions(description)
    for obj in objects or []:
        cat = obj.get("category_id", obj.get("category")) if isinstance(obj, dict) else obj
        if cat is not None:
            found |= hazard_mentions(str(cat).replace("_", " "))
    return found


def hazard_recall(completion: Any, description: str | None = None, objects: Iterable[Any] | None = None) -> float | None:
    """Share of the ground-truth hazard classes that the reasoning names; None if there are none.

    >>> hazard_recall("<think>cones on the right</think>", "Road work with cones and a worker")
    0.5
    """
    gt = ground_truth_hazards(description, objects)
    if not gt:
        return None
    said = hazard_mentions(think_text(completion))
    return len(gt & said) / len(gt)


def hazard_recall_rate(
    completions: Sequence[Any],
    descriptions: Sequence[str | None] | None = None,
    objects: Sequence[Iterable[Any] | None] | None = None,
) -> dict[str, float | int | None]:
    """Micro-averaged hazard-mention recall (hits / ground-truth hazards) over a set of completions.

    Also returns the per-record mean (``macro``) and ``scored`` (records with ground-truth hazards).

    >>> hazard_recall_rate(["<think>cones</think>", "<think>nothing</think>"],
    ...                    ["cones and a drum", "a worker"])
    {'recall': 0.3333, 'macro': 0.25, 'scored': 2}
    """
    n = len(completions)
    descriptions = descriptions if descriptions is not None else [None] * n
    objects = objects if objects is not None else [None] * n
    hits = total = 0
    per: list[float] = []
    for c, d, o in zip(completions, descriptions, objects):
        gt = ground_truth_hazards(d, o)
        if not gt:
            continue
        got = len(gt & hazard_mentions(think_text(c)))
        hits += got
        total += len(gt)
        per.append(got / len(gt))
    return {
        "recall": round(hits / total, 4) if total else None,
        "macro": round(float(np.mean(per)), 4) if per else None,
        "scored": len(per),
    }
