"""The settings of ``laviplan eval roadwork``, and the protocols it scores."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from laviplan.config import StrictModel
from laviplan.eval.generate import GenerationConfig
from laviplan.metrics import HARD_THRESHOLD

__all__ = ["EvalRoadworkConfig", "PROTOCOLS"]

#: The protocols ``protocol="all"`` runs, in order.
PROTOCOLS = ("laviplan", "official", "onevl")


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
    protocol: Literal["laviplan", "official", "onevl", "all"] = Field(
        "laviplan", description="laviplan (ADE/FDE px and %, Easy/Hard), official (best-of-K minADE/minFDE), "
        "onevl (single-sample px ADE/FDE of points 6-20), or all three"
    )
    samples: int = Field(1, gt=0, description="K: lines per id in the predictions (best-of-K); --model samples K "
                         "(line 1 decoded as generation says, lines 2..K sampled)")
    given_points: int = Field(5, gt=0, description="official / onevl: ground-truth points the conditioned rows are "
                              "given (pre-filled), and the points before the scored ones")
    given_predictions: str | None = Field(
        None, description="--predictions: JSONL of predictions generated with the first given_points ground-truth "
        "points pre-filled (K lines per id); scored as the conditioned rows 'given k ground-truth points'"
    )
    official_resize: tuple[int, int] | None = Field(
        None, description="official: score in a W x H resized frame (the dataset code's resizeW x resizeH); "
        "default: each image's original pixels"
    )
    completion_frame: Literal["original", "norm1000"] = Field(
        "original", description="--predictions: the frame of completions' coordinates (norm1000: 0-1000 per "
        "axis of each image, OneVL's convention); trajectory lines are always original pixels"
    )

    @model_validator(mode="after")
    def _one_source(self) -> "EvalRoadworkConfig":
        if (self.predictions is None) == (self.model is None):
            raise ValueError("give exactly one of --predictions FILE or --model DIR")
        if self.given_predictions is not None and self.model is not None:
            raise ValueError("--given-predictions goes with --predictions; --model generates the conditioned rows itself")
        if self.given_predictions is not None and self.protocol == "laviplan":
            raise ValueError("--given-predictions: the laviplan protocol has no conditioned rows "
                             "(use --protocol official, onevl or all)")
        if self.protocol != "laviplan" and self.given_points >= self.num_points:
            raise ValueError(f"--given-points {self.given_points} leaves no point to score of --num-points {self.num_points}")
        return self

    @property
    def protocols(self) -> tuple[str, ...]:
        """The protocols this run scores, in :data:`PROTOCOLS` order."""
        return PROTOCOLS if self.protocol == "all" else (self.protocol,)
