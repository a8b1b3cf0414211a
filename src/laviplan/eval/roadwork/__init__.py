"""Score trajectory predictions against ROADWork ground truth, under each published protocol.

``protocol="laviplan"`` (the default) is LaViPlan's metric: ADE/FDE in pixels and in % of the
resolution, on Easy and Hard (:func:`score_predictions`). ``"official"`` is the dataset code's
best-of-K minADE / minFDE (:func:`official_rows`), ``"onevl"`` OneVL's single-sample pixel ADE /
FDE (:func:`onevl_rows`); ``"all"`` runs the three. Each protocol's definition, its source and the
choices its source leaves open are in those functions' docstrings and in ``data_cards/roadwork.md``.

The package, by concern:

- :mod:`~laviplan.eval.roadwork.predictions`: reading predictions files (:func:`load_prediction_lines`);
- :mod:`~laviplan.eval.roadwork.scores`: the laviplan protocol, the straight baseline, the reasoning
  metrics, the table and the chart;
- :mod:`~laviplan.eval.roadwork.protocols`: the official and onevl protocols, their conditioned rows
  and the generation of the conditioned pass;
- :mod:`~laviplan.eval.roadwork.config`: :class:`EvalRoadworkConfig`;
- :mod:`~laviplan.eval.roadwork.run`: :func:`run_eval_roadwork`, what ``laviplan eval roadwork`` runs.

Predictions are JSONL, one object per line::

    {"id": "...", "completion": "<think>...</think><answer>[[x, y], ...]</answer>"}
    {"id": "...", "trajectory": [[x, y], ...]}

With ``samples = K > 1`` every id has exactly K lines (best-of-K); the single-sample protocols
score the first line of each id. Conditioned predictions (generated with the first
``given_points`` ground-truth points pre-filled, :func:`laviplan.data.prompts.prefill_text`) come
in their own file, ``given_predictions``; a completion there without an ``<answer>`` tag is the
continuation of the pre-fill (:func:`laviplan.answers.join_prefill`). Their rows are labelled
"given k ground-truth points": they are conditioned on the future and are never compared with
an unconditioned row.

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

from laviplan.eval.roadwork.config import PROTOCOLS, EvalRoadworkConfig
from laviplan.eval.roadwork.predictions import (
    PredictionLine,
    load_completions,
    load_prediction_lines,
    load_predictions,
)
from laviplan.eval.roadwork.protocols import (
    format_protocols,
    given_label,
    official_rows,
    official_summary,
    onevl_rows,
    onevl_summary,
)
from laviplan.eval.roadwork.run import run_eval_roadwork
from laviplan.eval.roadwork.scores import (
    BASELINE_Y_FAR,
    BASELINE_Y_NEAR,
    SUBSETS,
    draw_summary,
    format_table,
    score_predictions,
    score_reasoning,
    score_rows,
    straight_baseline,
)

__all__ = [
    "EvalRoadworkConfig",
    "run_eval_roadwork",
    "load_predictions",
    "load_prediction_lines",
    "PredictionLine",
    "load_completions",
    "score_reasoning",
    "score_predictions",
    "score_rows",
    "official_rows",
    "official_summary",
    "onevl_rows",
    "onevl_summary",
    "given_label",
    "straight_baseline",
    "format_table",
    "format_protocols",
    "draw_summary",
    "BASELINE_Y_NEAR",
    "BASELINE_Y_FAR",
    "SUBSETS",
    "PROTOCOLS",
]
