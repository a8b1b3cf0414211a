"""Score trajectory predictions against ROADWork ground truth: ADE/FDE in pixels and in %.

Predictions are JSONL, one object per line::

    {"id": "...", "completion": "<think>...</think><answer>[[x, y], ...]</answer>"}
    {"id": "...", "trajectory": [[x, y], ...]}

A completion is parsed by :func:`laviplan.answers.parse_trajectory`; errors are computed by
:mod:`laviplan.metrics` (``ade``, ``fde``, ``ade_pct``, ``fde_pct``, ``is_hard``). A prediction
that does not parse, or has a point count other than ``num_points``, counts as unparsed: it
lowers ``parse_rate`` and is left out of the error means.

The constant baseline ``baseline_straight`` drives straight up the middle: ``x = W / 2`` and ``y``
from ``1.0 * H`` (the bottom edge, where a forward camera's path starts) to ``0.45 * H`` (just
under a level camera's horizon), equally spaced; the same normalised path for every image.

>>> import numpy as np
>>> from pathlib import Path
>>> from laviplan.data.roadwork import RoadworkSample
>>> gt = RoadworkSample("a", Path("a.jpg"), 100, 100, np.array([[50.0, 100.0], [50.0, 0.0]]))
>>> m = score_predictions([gt], {"a": np.array([[53.0, 96.0], [50.0, 0.0]])}, num_points=2)
>>> m["all"]["ade_px"], m["all"]["fde_px"], m["easy"]["n"], m["hard"]["n"]
(2.5, 0.0, 1, 0)
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Literal, Sequence

import numpy as np
from pydantic import Field, model_validator

from laviplan.answers import parse_trajectory
from laviplan.config import ConfigError, StrictModel
from laviplan.data.roadwork import RoadworkSample
from laviplan.eval.generate import GenerationConfig
from laviplan.metrics import HARD_THRESHOLD, ade, ade_pct, fde, fde_pct, is_hard

__all__ = [
    "EvalRoadworkConfig",
    "run_eval_roadwork",
    "load_predictions",
    "load_completions",
    "score_reasoning",
    "score_predictions",
    "score_rows",
    "straight_baseline",
    "format_table",
    "BASELINE_Y_NEAR",
    "BASELINE_Y_FAR",
    "SUBSETS",
]

#: The straight baseline's first and last point, as fractions of the image height.
BASELINE_Y_NEAR = 1.0
BASELINE_Y_FAR = 0.45
SUBSETS = ("all", "easy", "hard")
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


def load_predictions(path: str | os.PathLike) -> dict[str, np.ndarray | None]:
    """Read a predictions JSONL file: ``id -> (N, 2) array``, or None when it does not parse.

    File errors (invalid JSON, a line that is not an object, a missing ``id``, neither or both of
    ``completion`` / ``trajectory``, a repeated id) raise :class:`~laviplan.config.ConfigError`
    naming the file and the line number. Model output that does not parse is not an error.
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"predictions file not found: {p}")
    out: dict[str, np.ndarray | None] = {}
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
            if rid in out:
                raise ConfigError(f"{where}: id {rid} repeated (first on line {first_line[rid]})")
            first_line[rid] = lineno
            out[rid] = (
                parse_trajectory(obj["completion"])
                if has_c
                else _trajectory_field(obj["trajectory"])
            )
    return out


def load_completions(path: str | os.PathLike) -> dict[str, str]:
    """``id -> completion text`` for the lines of a predictions JSONL that carry a ``completion``
    (call :func:`load_predictions` first: it validates the file)."""
    out: dict[str, str] = {}
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            if line.strip():
                obj = json.loads(line)
                if isinstance(obj.get("completion"), str):
                    out[str(obj["id"])] = obj["completion"]
    return out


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


# --------------------------------------------------------------------------- the `eval roadwork` run


class EvalRoadworkConfig(StrictModel):
    """``laviplan eval roadwork``: what to score, against which annotations, and where to write."""

    data: str = Field(description="ROADWork annotations JSON (official trajectories_*_equidistant.json format)")
    images_root: str | None = Field(None, description="folder the records' image paths are relative to")
    predictions: str | None = Field(None, description="predictions JSONL (id + completion or trajectory)")
    model: str | None = Field(None, description="saved model folder: generate predictions.jsonl, then score it")
    generation: GenerationConfig = Field(default_factory=GenerationConfig, description="--model: decoding")
    max_samples: int | None = Field(None, gt=0, description="--model: evaluate the first N samples only")
    overlays: int = Field(12, ge=0, description="--model: draw this many predictions as PNG")
    output: str | None = Field(None, description="run folder (default: outputs/eval_roadwork/<stamp>_<name>/)")
    num_points: int = Field(20, gt=0, description="points per path; other counts are unparsed")
    hard_threshold: float = Field(HARD_THRESHOLD, gt=0, description="Hard iff std(x / W) of the ground truth exceeds this")
    allow_missing: bool = Field(False, description="score the predicted ids only, instead of failing on missing ones")
    on_bad_record: Literal["fail", "skip"] = Field("fail", description="a malformed dataset record: stop or skip it")
    bertscore_model: str | None = Field(None, description="local HF encoder folder: BERTScore of the reasoning")
    nli_model: str | None = Field(None, description="local HF NLI folder: does the description entail the reasoning")

    @model_validator(mode="after")
    def _one_source(self) -> "EvalRoadworkConfig":
        if (self.predictions is None) == (self.model is None):
            raise ValueError("give exactly one of --predictions FILE or --model DIR")
        return self


def _generate_predictions(cfg: EvalRoadworkConfig, samples: list[RoadworkSample]) -> tuple[Path, Path]:
    """``--model``: batched generation with the model's training prompt -> ``<run>/predictions.jsonl``."""
    from laviplan.config import make_run_dir, write_text_atomic
    from laviplan.eval.generate import predict_roadwork
    from laviplan.models.vlm import resolve_model_path

    resolve_model_path(cfg.model)
    model = Path(cfg.model)
    run = Path(cfg.output) if cfg.output else make_run_dir("eval_roadwork", f"{model.parent.name}_{model.name}")
    run.mkdir(parents=True, exist_ok=True)
    lines = predict_roadwork(str(model), samples, cfg.generation)
    path = write_text_atomic(run / "predictions.jsonl", "".join(json.dumps(r) + "\n" for r in lines))
    return run, path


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


def run_eval_roadwork(cfg: EvalRoadworkConfig) -> tuple[dict[str, Any], Path, str]:
    """Score predictions (a file, or generated by ``cfg.model``) against the annotations.

    Returns ``(metrics, run_dir, report)``. Writes ``metrics.json`` (all / easy / hard, the straight
    baseline on the same samples, and with completions the reasoning metrics), ``per_sample.jsonl``
    and ``config.yaml`` atomically; with ``model``, also ``predictions.jsonl`` and PNG overlays.
    """
    from laviplan.config import dump_config, make_run_dir, write_json_atomic, write_text_atomic
    from laviplan.data.roadwork import load_roadwork

    samples = load_roadwork(cfg.data, images_root=cfg.images_root, num_points=cfg.num_points,
                            on_bad_record=cfg.on_bad_record)
    run: Path | None = Path(cfg.output) if cfg.output else None
    predictions = Path(cfg.predictions) if cfg.predictions else None
    if cfg.model is not None:
        samples = samples[: cfg.max_samples] if cfg.max_samples else samples
        run, predictions = _generate_predictions(cfg, samples)
    preds = load_predictions(predictions)
    metrics = score_predictions(samples, preds, cfg.hard_threshold, cfg.allow_missing, cfg.num_points)
    scored = [s for s in samples if s.id in preds]
    baseline = score_predictions(scored, straight_baseline(scored, cfg.num_points), cfg.hard_threshold, False,
                                 cfg.num_points)
    baseline.pop("n_missing")
    baseline["definition"] = (f"x = W/2; y from {BASELINE_Y_NEAR} H to {BASELINE_Y_FAR} H, "
                              f"{cfg.num_points} equally spaced points")
    completions = load_completions(predictions)
    reasoning = score_reasoning(scored, completions, cfg.hard_threshold) if completions else None
    if reasoning is not None:
        from laviplan.eval.text_models import reasoning_model_metrics

        reasoning["models"] = reasoning_model_metrics(scored, completions, cfg.bertscore_model, cfg.nli_model)
    result = {**metrics, "reasoning": reasoning, "baseline_straight": baseline, "data": cfg.data,
              "predictions": str(predictions), "num_points": cfg.num_points, "hard_threshold": cfg.hard_threshold}
    if run is None:
        run = make_run_dir("eval_roadwork", predictions.stem)
    run.mkdir(parents=True, exist_ok=True)
    write_text_atomic(run / "config.yaml", dump_config(cfg))
    rows = score_rows(scored, preds, cfg.hard_threshold, cfg.num_points)
    write_text_atomic(run / "per_sample.jsonl", "".join(json.dumps(r) + "\n" for r in rows))
    write_json_atomic(run / "metrics.json", result)
    draw_summary(metrics, baseline, run / "summary.png")
    if cfg.model is not None and cfg.overlays:
        from laviplan.viz.roadwork import render_grids

        cols = min(4, cfg.overlays)
        render_grids(scored, run / "overlays", preds, cols=cols, rows=-(-cfg.overlays // cols), max_images=cfg.overlays)
    lines = [format_table(metrics, baseline)]
    if reasoning is not None:
        lines += _reasoning_lines(reasoning)
    if metrics["n_missing"]:
        lines.append(f"({metrics['n_missing']} dataset ids without a prediction were left out)")
    lines.append(f"wrote {run / 'metrics.json'}")
    return result, run, "\n".join(lines)
