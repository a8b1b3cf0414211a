"""``laviplan sft`` config: sections model, lora, data, train (+ run fields); maps onto trl.SFTConfig.

Shipped recipes: ``configs/laviplan/*_sft.yaml`` and the advisor's ``configs/advice/*_sip.yaml``.
Pydantic only: validating a recipe never imports torch or transformers.
"""

from __future__ import annotations

from pydantic import Field, model_validator

from laviplan.config import StrictModel
from laviplan.data.prompts import PromptConfig
from laviplan.train.sections import DataSection, LoraSection, ModelSection, RunSection, TrainSection

__all__ = ["SFTRunConfig", "SFTSection", "SFTDataSection", "SFTPromptConfig"]


class SFTPromptConfig(PromptConfig):
    """The prompt SFT trains on. ``instruction`` has no default: the recipes ask different questions
    (the tiny twin a short one, the paper recipes ``laviplan.data.prompts.DEFAULT_INSTRUCTION``), so
    each states its own; the run saves it and ``laviplan rft`` asks the same."""

    instruction: str = Field(
        ...,
        description="user instruction; {width}, {height} and {num_points} are filled in per sample (with "
        "answer_frame=norm1000, DEFAULT_INSTRUCTION is replaced by the 0-1000 wording NORM1000_INSTRUCTION); "
        "the advisor's builders write their own prompts and read none of data.prompt",
    )


class SFTDataSection(DataSection):
    """:class:`DataSection` whose ``prompt`` is stated in full: SFT fixes the question the model learns."""

    prompt: SFTPromptConfig = Field(..., description="prompt and answer format")


class SFTSection(StrictModel):
    """SFT-specific options."""

    max_length: int | None = Field(
        None,
        gt=0,
        description="truncate sequences to this many tokens (None: never truncate). A prompt longer "
        "than this is an error, so image tokens are never cut",
    )
    completion_only_loss: bool = Field(True, description="loss on completion tokens only (not the prompt)")
    lr_multipliers: dict[str, float] = Field(
        default_factory=dict,
        description="regex over parameter names -> factor of train.lr for the parameters it matches (the first "
        "matching regex wins; the rest keep train.lr), e.g. {'visual': 10} for Qwen's vision tower and projector; "
        "full fine-tuning with adamw_torch only",
    )


class SFTRunConfig(RunSection):
    """Supervised fine-tuning of a VLM on conversational prompt/completion rows with images."""

    name: str = Field(..., description="run name: <output_root>/sft/<timestamp>_<name>/")
    model: ModelSection = Field(..., description="the model to fine-tune")
    lora: LoraSection = Field(default_factory=LoraSection, description="LoRA adapter (or full fine-tuning)")
    data: SFTDataSection = Field(..., description="training rows")
    train: TrainSection = Field(..., description="optimisation and logging")
    sft: SFTSection = Field(default_factory=SFTSection, description="SFT-specific options")

    @model_validator(mode="after")
    def _check(self) -> "SFTRunConfig":
        if self.train.max_steps == 0:
            raise ValueError("train.max_steps must be > 0 or -1 (use epochs)")
        if self.model.quantization is not None and not self.lora.enabled:
            raise ValueError("model.quantization (QLoRA) trains an adapter: set lora.enabled=true")
        if self.sft.lr_multipliers and self.lora.enabled:
            raise ValueError("sft.lr_multipliers applies to full fine-tuning (lora.enabled=false)")
        if self.sft.lr_multipliers and self.train.optim != "adamw_torch":
            raise ValueError(f"sft.lr_multipliers needs train.optim=adamw_torch, not {self.train.optim}")
        if any(v <= 0 for v in self.sft.lr_multipliers.values()):
            raise ValueError("sft.lr_multipliers: every factor must be > 0")
        return self
