"""Reading predictions files: one JSONL line per prediction, read strictly and leniently, with
the dataset ids checked and a non-pixel answer frame mapped back to pixels."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from laviplan.answers import parse_trajectory, read_points
from laviplan.config import ConfigError
from laviplan.data.roadwork import RoadworkSample

__all__ = ["PredictionLine", "load_prediction_lines", "load_predictions", "load_completions"]

_MAX_LISTED = 10


def _trajectory_field(value: Any) -> np.ndarray | None:
    """A ``trajectory`` field as (N, 2) floats, or None when it is not a list of finite pairs."""
    if not isinstance(value, list) or not value:
        return None
    pts = []
    for pt in value:
        if isinstance(pt, dict):
            pt = [pt.get("x"), pt.get("y")]
        if not isinstance(pt, (list, tuple)) or len(pt) != 2:
            return None
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in pt):
            return None
        pts.append((float(pt[0]), float(pt[1])))
    arr = np.asarray(pts, dtype=np.float64)
    return arr if np.isfinite(arr).all() else None


@dataclass(frozen=True)
class PredictionLine:
    """One line of a predictions file, read two ways.

    ``points``: the strict reading (:func:`laviplan.answers.parse_trajectory` of a completion, or a
    valid ``trajectory`` field), None when it does not parse; what the laviplan and official
    protocols score. ``pairs``: the lenient reading (:func:`laviplan.answers.read_points`: every
    ``[x, y]`` pair of the answer, ``(M, 2)``, M may be 0); what the onevl protocol scores.
    ``completion``: the completion text (pre-fill joined), None for a ``trajectory`` line.
    """

    points: np.ndarray | None
    pairs: np.ndarray
    completion: str | None = None


def load_prediction_lines(
    path: str | os.PathLike, samples_per_id: int = 1, prefills: dict[str, str] | None = None
) -> dict[str, list[PredictionLine]]:
    """Read a predictions JSONL file: ``id -> [PredictionLine, ...]``, in file order.

    With ``samples_per_id = 1`` a repeated id is an error; with K > 1 every id must have exactly K
    lines. ``prefills`` (``id -> pre-filled text``): a completion without its own ``<answer>`` tag
    continues that id's pre-fill. File errors (invalid JSON, a line that is not an object, a
    missing ``id``, neither or both of ``completion`` / ``trajectory``, a wrong line count) raise
    :class:`~laviplan.config.ConfigError` naming the file and the line or id. Model output that
    does not parse is not an error.
    """
    from laviplan.answers import completion_text, join_prefill

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"predictions file not found: {p}")
    out: dict[str, list[PredictionLine]] = {}
    first_line: dict[str, int] = {}
    with open(p, encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, 1):
            if not line.strip():
                continue
            where = f"{p}:{lineno}"
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ConfigError(
                    f"{where}: invalid JSON ({exc.msg} at column {exc.colno})"
                ) from None
            if not isinstance(obj, dict):
                raise ConfigError(
                    f"{where}: expected an object with 'id', got {type(obj).__name__}"
                )
            rid = obj.get("id")
            if rid is None or isinstance(rid, (dict, list, bool)):
                raise ConfigError(f"{where}: missing or invalid 'id'")
            rid = str(rid)
            has_c, has_t = "completion" in obj, "trajectory" in obj
            if has_c == has_t:
                raise ConfigError(
                    f"{where}: id {rid}: give exactly one of 'completion' or 'trajectory'"
                )
            if rid in out and samples_per_id == 1:
                raise ConfigError(f"{where}: id {rid} repeated (first on line {first_line[rid]})")
            if len(out.get(rid, ())) >= samples_per_id:
                raise ConfigError(f"{where}: id {rid} has more than --samples {samples_per_id} lines "
                                  f"(first on line {first_line[rid]})")
            first_line.setdefault(rid, lineno)
            if has_c:
                text = join_prefill((prefills or {}).get(rid), completion_text(obj["completion"]))
                entry = PredictionLine(parse_trajectory(text), read_points(text), text)
            else:
                pts = _trajectory_field(obj["trajectory"])
                entry = PredictionLine(pts, np.zeros((0, 2)) if pts is None else pts)
            out.setdefault(rid, []).append(entry)
    short = [f"{rid} ({len(v)})" for rid, v in out.items() if len(v) != samples_per_id]
    if short:
        raise ConfigError(f"{p}: {len(short)} id(s) have fewer than --samples {samples_per_id} lines: "
                          f"{_listed(short)}")
    return out


def load_predictions(path: str | os.PathLike) -> dict[str, np.ndarray | None]:
    """Read a predictions JSONL file: ``id -> (N, 2) array``, or None when it does not parse.

    File errors (invalid JSON, a line that is not an object, a missing ``id``, neither or both of
    ``completion`` / ``trajectory``, a repeated id) raise :class:`~laviplan.config.ConfigError`
    naming the file and the line number. Model output that does not parse is not an error.
    """
    return {rid: lines[0].points for rid, lines in load_prediction_lines(path).items()}


def load_completions(path: str | os.PathLike) -> dict[str, str]:
    """``id -> completion text`` for the ids whose first line in a predictions JSONL carries a
    ``completion`` (call :func:`load_predictions` first: it validates the file)."""
    out: dict[str, str] = {}
    seen: set[str] = set()
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            if line.strip():
                obj = json.loads(line)
                rid = str(obj["id"])
                if rid not in seen and isinstance(obj.get("completion"), str):
                    out[rid] = obj["completion"]
                seen.add(rid)
    return out


def _listed(ids: list[str]) -> str:
    more = f" (+{len(ids) - _MAX_LISTED} more)" if len(ids) > _MAX_LISTED else ""
    return ", ".join(ids[:_MAX_LISTED]) + more


def _check_ids(samples, predictions, allow_missing: bool) -> list[RoadworkSample]:
    known = {s.id for s in samples}
    unknown = [i for i in predictions if i not in known]
    if unknown:
        raise ConfigError(f"{len(unknown)} prediction id(s) not in the dataset: {_listed(unknown)}")
    missing = [s.id for s in samples if s.id not in predictions]
    if missing and not allow_missing:
        raise ConfigError(
            f"{len(missing)} dataset id(s) have no prediction: {_listed(missing)} "
            "(pass --allow-missing to score the others)"
        )
    return [s for s in samples if s.id in predictions]


def _in_pixels(lines: dict[str, list[PredictionLine]], samples: Sequence[RoadworkSample], prompt: Any):
    """Completion lines read in a non-original answer frame, mapped to original pixels (trajectory
    lines are pixels already)."""
    if prompt.answer_frame == "original":
        return lines
    from laviplan.data.prompts import from_answer_frame

    size = {s.id: (s.width, s.height) for s in samples}

    def px(pts):
        return pts if pts is None or rid not in size else from_answer_frame(pts, *size[rid], prompt)

    out = {}
    for rid, group in lines.items():
        out[rid] = [ln if ln.completion is None else PredictionLine(px(ln.points), px(ln.pairs), ln.completion)
                    for ln in group]
    return out
