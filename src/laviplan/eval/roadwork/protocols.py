"""The other published protocols: the ROADWork dataset code's best-of-K minADE / minFDE
(``official``) and OneVL's single-sample pixel ADE / FDE (``onevl``), each with an unconditioned row
and a conditioned row "given k ground-truth points", and the generation of that conditioned pass."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from laviplan.config import ConfigError
from laviplan.data.roadwork import RoadworkSample
from laviplan.eval.generate import GenerationConfig
from laviplan.eval.roadwork.config import EvalRoadworkConfig
from laviplan.eval.roadwork.predictions import PredictionLine
from laviplan.eval.roadwork.scores import _cell, straight_baseline
from laviplan.metrics.displacement import min_ade_fde

__all__ = [
    "given_label",
    "official_rows",
    "official_summary",
    "onevl_rows",
    "onevl_summary",
    "protocol_block",
    "format_protocols",
]


def given_label(k: int) -> str:
    """The label of a conditioned row: ``"given 5 ground-truth points"``."""
    return f"given {k} ground-truth point{'s' if k != 1 else ''}"


def _check_gt(s: RoadworkSample, num_points: int) -> np.ndarray:
    gt = np.asarray(s.trajectory, dtype=np.float64)
    if gt.shape != (num_points, 2):
        raise ConfigError(f"ground truth of {s.id} has {len(gt)} points, expected num_points={num_points}")
    return gt


def official_rows(
    samples: Sequence[RoadworkSample],
    lines: dict[str, list[PredictionLine]],
    observed: int = 5,
    resize: tuple[int, int] | None = None,
    num_points: int = 20,
) -> list[dict[str, Any]]:
    """The ROADWork dataset code's protocol, one row per sample that has predictions: best-of-K
    minADE / minFDE over the points after the first ``observed``.

    Source: anuragxel/roadwork-dataset, ``misc/pathways/test.py``, ``evaluate_workzone`` (a
    Y-Net evaluation): ``gt_future = trajectory[:, :, obs_len:]``; per sample the ADE is the mean
    L2 over those points and the FDE the L2 of the last one (of the goal sample), each minimised
    over the K = ``num_goals * num_traj`` samples on its own (``.min(dim=0)``), then averaged over
    the set. Its points are those of ``utils/dataloader.py`` (``WorkzoneTrajectoryDataset``:
    ``total_len=20``, each ``x`` scaled by ``resizeW / origW`` and ``y`` by ``resizeH / origH``),
    and ``evaluate_workzone`` does not divide by the resize: errors are in resized-image pixels.

    Choices the source leaves open, and this function's:

    * ``obs_len`` and ``resizeW/H``, ``origW/H`` come from ``config/workzone.yaml``, not in the
      public repository. ``observed`` defaults to 5 (OneVL's 5 + 15); ``resize=None`` scores in
      the original image's pixels, ``resize=(W', H')`` in a W' x H' frame (each image's own size
      stands for ``origW/H``).
    * Y-Net reads the observed points as input. For a VLM, "history given" is a run with those
      points pre-filled (a conditioned row, labelled :func:`given_label`); "no history" scores
      points ``observed + 1 .. num_points`` of the model's own answer.
    * A sample's unparsed lines are not candidates; a sample with no parsed line has no minimum
      (``scored`` false) and is left out of the means (``n_scored`` says how many are in).
    * With test-time sampling trick (TTST) Y-Net's first goal is its softargmax (mode) sample;
      with ``--model`` the first line is the greedy answer and lines 2..K are sampled.
    """
    rows = []
    for s in samples:
        if s.id not in lines:
            continue
        gt = _check_gt(s, num_points)
        cands = [(i, ln.points) for i, ln in enumerate(lines[s.id])
                 if ln.points is not None and np.shape(ln.points) == (num_points, 2)]
        row: dict[str, Any] = {"id": s.id, "k": len(lines[s.id]), "parsed_lines": len(cands), "scored": bool(cands),
                               "min_ade_px": None, "min_fde_px": None, "best_ade_line": None, "best_fde_line": None}
        if cands:
            scale = (1.0, 1.0) if resize is None else (resize[0] / s.width, resize[1] / s.height)
            stack = np.stack([c[1][observed:] for c in cands])
            a, ia, f, jf = min_ade_fde(stack, gt[observed:], scale)
            row.update(min_ade_px=a, min_fde_px=f, best_ade_line=cands[ia][0] + 1, best_fde_line=cands[jf][0] + 1)
        rows.append(row)
    return rows


def official_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """``{n, n_scored, line_parse_rate, min_ade_px, min_fde_px}`` of :func:`official_rows`; means
    over the scored samples."""
    scored = [r for r in rows if r["scored"]]
    lines = sum(r["k"] for r in rows)
    return {
        "n": len(rows),
        "n_scored": len(scored),
        "line_parse_rate": sum(r["parsed_lines"] for r in rows) / lines if lines else None,
        "min_ade_px": float(np.mean([r["min_ade_px"] for r in scored])) if scored else None,
        "min_fde_px": float(np.mean([r["min_fde_px"] for r in scored])) if scored else None,
    }


def onevl_rows(
    samples: Sequence[RoadworkSample],
    lines: dict[str, list[PredictionLine]],
    given: int = 5,
    num_points: int = 20,
) -> list[dict[str, Any]]:
    """OneVL's protocol, one row per sample that has a prediction: single-sample pixel ADE / FDE
    of the answer's points after the first ``given`` against the last ``num_points - given``
    ground-truth points; unparsed answers skipped, and also scored penalised.

    Source: xiaomi-research/onevl, ``eval_results.py roadwork`` (``cmd_roadwork``,
    ``parse_output_waypoints``, ``ade_fde_gt_tail``, ``denorm_xy_norm1000``) and
    ``scripts/infer_roadwork.sh`` (``PREFIX_K=5``; ``infer_onevl.py`` writes the first K
    ground-truth points after ``<answer>`` and stores only the continuation as ``output_text``).
    Its rules: the answer's ``[x, y]`` pairs are read leniently
    (:func:`laviplan.answers.read_points`); coordinates are 0-1000 and mapped to pixels by
    ``x / 1000 * W``, ``y / 1000 * H`` of each image; the last ``tail_points = 15`` ground-truth
    points are scored against the first ``n = min(15, M)`` generated points (ADE: mean L2, FDE:
    the L2 of the n-th); an answer with no pair is skipped (counted, not penalised).

    Choices the source leaves open, and this function's:

    * The one row OneVL runs on ROADWork is pre-filled (``PREFIX_K=5``, a conditioned row,
      labelled :func:`given_label`). Without a pre-fill its ``ade_fde_gt_tail`` would compare the
      model's points 1-15 with ground-truth points 6-20; here the unconditioned row drops the
      model's first ``given`` points too, so point i is always compared with point i.
    * OneVL's test file stores the ground truth as integers in 0-1000; here the ground truth is the
      annotation's own pixels (the difference is at most half a 0-1000 unit per axis). A model that
      answers in 0-1000 (``answer_frame=norm1000``) is mapped back exactly as OneVL does.
    * OneVL reads pairs anywhere before ``</answer>``; here only inside the answer (after
      ``<answer>``), so bracketed numbers in written reasoning are not points.
    * ``n_short`` counts answers scored on fewer than ``num_points - given`` points (OneVL scores a
      short answer on the points it has; an answer with more points is cut to 15).
    * Penalised (``*_penalised``): a skipped answer scores as the straight baseline
      (:func:`straight_baseline`), as the penalised LaViPlan rows of ``laviplan reproduce`` do (an unparsed answer = the straight path).
    """
    tail = num_points - given
    if tail <= 0:
        raise ConfigError(f"given_points={given} leaves no point to score of num_points={num_points}")
    baseline = straight_baseline(samples, num_points)
    rows = []
    for s in samples:
        if s.id not in lines:
            continue
        gt = _check_gt(s, num_points)[-tail:]
        pred = lines[s.id][0].pairs[given:]
        n = min(tail, len(pred))
        row: dict[str, Any] = {"id": s.id, "scored": n > 0, "points_scored": n, "ade_px": None, "fde_px": None}
        base_err = np.linalg.norm(baseline[s.id][given:] - gt, axis=1)
        if n:
            err = np.linalg.norm(pred[:n] - gt[:n], axis=1)
            row.update(ade_px=float(err.mean()), fde_px=float(err[-1]))
        row["ade_px_penalised"] = row["ade_px"] if n else float(base_err.mean())
        row["fde_px_penalised"] = row["fde_px"] if n else float(base_err[-1])
        rows.append(row)
    return rows


def onevl_summary(rows: list[dict[str, Any]], tail: int) -> dict[str, Any]:
    """``{n, n_scored, skipped, n_short, ade_px, fde_px, ade_px_penalised, fde_px_penalised}`` of
    :func:`onevl_rows`: means over the scored answers, and penalised over all."""
    scored = [r for r in rows if r["scored"]]

    def mean(key: str, of: list[dict[str, Any]]) -> float | None:
        return float(np.mean([r[key] for r in of])) if of else None

    return {
        "n": len(rows),
        "n_scored": len(scored),
        "skipped": len(rows) - len(scored),
        "n_short": sum(0 < r["points_scored"] < tail for r in rows),
        "ade_px": mean("ade_px", scored),
        "fde_px": mean("fde_px", scored),
        "ade_px_penalised": mean("ade_px_penalised", rows),
        "fde_px_penalised": mean("fde_px_penalised", rows),
    }


def _prefills(samples: Sequence[RoadworkSample], k: int, prompt: Any) -> dict[str, str]:
    """The pre-fill of each sample (no reasoning): what a continuation-only completion continues."""
    from laviplan.data.prompts import prefill_text, to_answer_frame

    cfg = prompt.model_copy(update={"given_points": k, "think": False})
    return {s.id: prefill_text(to_answer_frame(s.trajectory, s.width, s.height, prompt), cfg) for s in samples}


def protocol_block(
    name: str, cfg: EvalRoadworkConfig, scored: Sequence[RoadworkSample], lines: dict[str, list[PredictionLine]],
    given_lines: dict[str, list[PredictionLine]] | None,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """``metrics.json``'s ``protocols.<name>`` block (``official`` or ``onevl``) and its per-sample
    rows (each with its ``row``): the protocol's source and definition, then its ``unconditioned``
    row (``lines``) and its conditioned ``given_ground_truth`` row (``given_lines``; ``not_run``
    when None), each labelled."""
    return (_official if name == "official" else _onevl)(cfg, scored, lines, given_lines)


def _two_rows(head: dict[str, Any], labels: tuple[str, str], compare_with: str, score, lines, given_lines):
    """``head`` and the two labelled rows of a protocol block; ``score(lines) -> (rows, summary)``."""
    out = dict(head)
    per: list[dict[str, Any]] = []
    for key, label, src in (("unconditioned", labels[0], lines), ("given_ground_truth", labels[1], given_lines)):
        entry: dict[str, Any] = {"label": label, "conditioned": key != "unconditioned"}
        if entry["conditioned"]:
            entry["compare_with"] = compare_with
        if src is None:
            entry["not_run"] = "no --given-predictions (or --model) for the conditioned row"
        else:
            rows, summary = score(src)
            entry.update(summary)
            per += [{"row": key, **r} for r in rows]
        out[key] = entry
    return out, per


def _official(cfg: EvalRoadworkConfig, scored, lines, given_lines) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    k, n = cfg.given_points, cfg.num_points
    frame = ("original image pixels" if cfg.official_resize is None
             else f"pixels of the image resized to {cfg.official_resize[0]} x {cfg.official_resize[1]}")
    head: dict[str, Any] = {
        "source": "anuragxel/roadwork-dataset misc/pathways/test.py evaluate_workzone; utils/dataloader.py",
        "definition": f"best of K = {cfg.samples} lines per id: mean over samples of min_k ADE and (on its own) "
                      f"min_k FDE over points {k + 1}-{n}; unparsed lines are not candidates",
        "k": cfg.samples, "observed_points": k, "scored_points": f"{k + 1}-{n}", "frame": frame,
    }

    def score(src):
        rows = official_rows(scored, src, k, cfg.official_resize, n)
        return rows, official_summary(rows)

    labels = (f"no history: points {k + 1}-{n} of the model's own {n}", f"{given_label(k)} (history given)")
    return _two_rows(head, labels, f"rows {given_label(k)} only; never an unconditioned row", score, lines, given_lines)


def _onevl(cfg: EvalRoadworkConfig, scored, lines, given_lines) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    k, n = cfg.given_points, cfg.num_points
    head: dict[str, Any] = {
        "source": "xiaomi-research/onevl eval_results.py roadwork (ade_fde_gt_tail); scripts/infer_roadwork.sh (PREFIX_K=5)",
        "definition": f"first line per id; its answer's [x, y] pairs after the first {k} against ground-truth points "
                      f"{k + 1}-{n} (min({n - k}, M) scored), original pixels; an answer without pairs is skipped",
        "scored_points": f"{k + 1}-{n}", "frame": "original image pixels (answers in 0-1000 mapped by x/1000*W, y/1000*H)",
        "penalised": "a skipped answer scores as the straight baseline (x = W/2, y from H to 0.45 H)",
    }

    def score(src):
        rows = onevl_rows(scored, src, k, n)
        return rows, onevl_summary(rows, n - k)

    labels = (f"no pre-fill: points {k + 1}-{n} of the model's own {n}",
              f"{given_label(k)} (pre-filled, OneVL's PREFIX_K={k})")
    compare_with = (f"rows {given_label(k)} only (OneVL's published ROADWork table is one); "
                    "never an unconditioned row")
    return _two_rows(head, labels, compare_with, score, lines, given_lines)


def format_protocols(protocols: dict[str, Any]) -> str:
    """The official / onevl rows as an aligned text table, each row with its label."""
    head = f"{'':<70}{'n':>6}{'scored':>8}{'ADE px':>9}{'FDE px':>9}"
    lines = [head, "-" * len(head)]
    for name, p in protocols.items():
        for key in ("unconditioned", "given_ground_truth"):
            e = p[key]
            label = f"{name} / {e['label']}"
            if "not_run" in e:
                lines.append(f"{label:<70}  (not run: {e['not_run']})")
                continue
            ade_key, fde_key = ("min_ade_px", "min_fde_px") if name == "official" else ("ade_px", "fde_px")
            lines.append(f"{label:<70}{e['n']:>6}{e['n_scored']:>8}{_cell(e[ade_key], '.2f'):>9}{_cell(e[fde_key], '.2f'):>9}")
            if name == "onevl":
                lines.append(f"{'   skipped ' + str(e['skipped']) + ', short ' + str(e['n_short']) + '; penalised:':<70}"
                             f"{'':>14}{_cell(e['ade_px_penalised'], '.2f'):>9}{_cell(e['fde_px_penalised'], '.2f'):>9}")
        if name == "official":
            lines.append(f"   (official: minADE / minFDE, best of K = {p['k']}; {p['frame']})")
    return "\n".join(lines)


def _sampled(gen: GenerationConfig) -> GenerationConfig:
    """Lines 2..K of best-of-K: sampled at the run's temperature / top-p, from the next seed."""
    return gen.model_copy(update={"do_sample": True, "seed": gen.seed + 1})


def _generate_given(
    loaded: tuple[Any, Any], samples: list[RoadworkSample], groups: list[list[dict[str, Any]]], prompt: Any,
    cfg: EvalRoadworkConfig,
) -> list[list[dict[str, Any]]]:
    """The conditioned lines: for each unconditioned line, the same prompt with the assistant turn
    pre-filled (:func:`laviplan.data.prompts.prefill_text`): that line's own reasoning (when the
    model reasons; it was written without the ground truth), ``<answer>`` and the first
    ``given_points`` ground-truth points; the model writes the rest. Line 1 is decoded as
    ``generation`` says, lines 2..K sampled. Each line holds the whole completion (pre-fill joined)."""
    import datasets

    from laviplan.answers import think_text
    from laviplan.data.prompts import sample_to_row
    from laviplan.eval.generate import generate_completions, prediction_line

    gprompt = prompt.model_copy(update={"given_points": cfg.given_points})
    rows = [[sample_to_row(s, gprompt, with_completion=False,
                           reasoning=think_text(line.get("text", "")) if prompt.think else None) for line in group]
            for s, group in zip(samples, groups)]

    def generate(batch: list[dict[str, Any]], gen: GenerationConfig) -> list[str]:
        if not batch:
            return []
        ds = datasets.Dataset.from_list(batch).cast_column("images", datasets.List(datasets.Image()))
        return generate_completions(model, processor, ds, gen)

    model, processor = loaded
    first = generate([r[0] for r in rows], cfg.generation)
    rest = iter(generate([x for r in rows for x in r[1:]], _sampled(cfg.generation)))
    out = []
    for s, r, text0 in zip(samples, rows, first):
        group = []
        for j, row in enumerate(r):
            full = row["prompt"][-1]["content"][0]["text"] + (text0 if j == 0 else next(rest))
            group.append(prediction_line(s, full, prompt))
        out.append(group)
    return out
