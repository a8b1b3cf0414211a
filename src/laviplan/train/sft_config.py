"""``laviplan sft`` config: sections model, lora, data, train (+ run fields); maps onto trl.SFTConfig.

Shipped recipes: ``configs/laviplan/*_sft.yaml`` (the file-name suffix ``_sft`` maps here through
``laviplan.config.STAGE_CONFIGS``).
"""

from __future__ import annotations

from pydantic import Field, model_validator

from laviplan.config import StrictModel
from laviplan.train.common import DataSection, LoraSection, ModelSection, TrainSection

__all__ = ["SFTRunConfig", "SFTSection"]


class SFTSection(StrictModel):
    """SFT-specific options."""

    max_length: int | None = Field(
        None,
        gt=0,
        description="truncate sequences to this many tokens (None: never truncate). A prompt longer "
        "than this is an error, so image tokens are never cut",
    )
    completion_only_loss: bool = Field(True, description="loss on completion tokens only (not the prompt)")


class SFTRunConfig(StrictModel):
    """Supervised fine-tuning of a VLM on conversational prompt/completion rows with images."""

    name: str = Field("sft", description="run name: outputs/sft/<timestamp>_<name>/")
    seed: int = Field(0, description="one seed for model init, data order and sampling")
    output_dir: str | None = Field(None, description="explicit run folder (default: outputs/sft/<timestamp>_<name>)")
    output_root: str = Field("outputs", description="root of the default run folders")
    resume: bool = Field(False, description="continue the run in output_dir (or the newest named run) from its last checkpoint")
    model: ModelSection = Field(..., description="the model to fine-tune")
    lora: LoraSection = Field(default_factory=LoraSection, description="LoRA adapter (or full fine-tuning)")
    data: DataSection = Field(..., description="training rows")
    train: TrainSection = Field(default_factory=TrainSection, description="optimisation and logging")
    sft: SFTSection = Field(default_factory=SFTSection, description="SFT-specific options")

    @model_validator(mode="after")
    def _check(self) -> "SFTRunConfig":
        if self.train.max_steps == 0:
            raise ValueError("train.max_steps must be > 0 or -1 (use epochs)")
        return self
