"""Config sections shared by every trainer. Pydantic only: importing this never imports torch.

* :class:`RunSection`: the run fields every training command has (``name``, ``seed``,
  ``output_dir``, ``output_root``, ``resume``), defined once;
* :class:`ModelSection` (with :class:`ProcessorSection`, the image-token budget, and
  :class:`QuantizationSection`, QLoRA), :class:`LoraSection`, :class:`DataSection`,
  :class:`TrainSection`: the sections of the trl-based stages (``laviplan sft`` and ``laviplan rft``).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from laviplan.config import StrictModel
from laviplan.data.prompts import PromptConfig

__all__ = ["RunSection", "ProcessorSection", "QuantizationSection", "ModelSection", "LoraSection", "DataSection", "TrainSection"]


class RunSection(StrictModel):
    """Fields of a run: where it is written and whether it continues an earlier one.

    A command's config class derives from this and may give ``name`` its own default, or none. The run
    folder is ``<output_root>/<command>/<timestamp>_<name>/`` unless ``output_dir`` is set.
    """

    name: str = Field("run", description="run name: <output_root>/<command>/<timestamp>_<name>/")
    seed: int = Field(0, description="one seed for model init, data order and sampling")
    output_dir: str | None = Field(None, description="explicit run folder (default: <output_root>/<command>/<timestamp>_<name>)")
    output_root: str = Field("outputs", description="root of the default run folders")
    resume: bool = Field(
        False, description="continue the run in output_dir (or the newest run with this name) from its last checkpoint"
    )
    threads: int | None = Field(
        None, ge=1, description="torch CPU threads; null: this process's share of the cores no other process keeps "
        "busy (LAVIPLAN_THREADS or OMP_NUM_THREADS when set); config.yaml records the value used"
    )


class ProcessorSection(StrictModel):
    """The image-token budget, set on the model's image processor when it loads.

    Unset fields keep what the model folder's ``processor_config.json`` says. A training run saves
    the processor with these settings in ``final/``, so ``laviplan eval`` and the next stage read
    images exactly as training did. Qwen2-VL / Qwen2.5-VL resize each image (keeping its aspect
    ratio) to a multiple of 28 px whose area lies in [min_pixels, max_pixels], and every 28 x 28
    block is one image token; their hub folders allow up to 12,845,056 pixels, so a 1920 x 1080
    frame stays at 1092 x 1932 = 2,691 tokens. Llama-3.2-Vision (mllama) cuts an image into at most
    ``max_image_tiles`` tiles of 560 x 560, each 1,601 vision tokens that the text cross-attends to.
    """

    min_pixels: int | None = Field(
        None, gt=0, description="qwen families: smaller images are upscaled to at least this many pixels"
    )
    max_pixels: int | None = Field(
        None, gt=0, description="qwen families: larger images are downscaled to at most this many pixels "
        "(image tokens ~ max_pixels / 784)"
    )
    max_image_tiles: int | None = Field(
        None, ge=1, description="mllama: most tiles per image (the model was trained with at most 4)"
    )

    @model_validator(mode="after")
    def _order(self) -> "ProcessorSection":
        if self.min_pixels is not None and self.max_pixels is not None and self.min_pixels > self.max_pixels:
            raise ValueError(f"min_pixels ({self.min_pixels}) must not exceed max_pixels ({self.max_pixels})")
        return self

    def is_set(self) -> bool:
        return any(v is not None for v in self.model_dump().values())


class QuantizationSection(StrictModel):
    """QLoRA: the base weights load in 4 bit through bitsandbytes (a CUDA GPU only; with LoRA)."""

    bits: Literal[4] = Field(4, description="weight bits (QLoRA: 4)")
    quant_type: Literal["nf4", "fp4"] = Field("nf4", description="4-bit data type (QLoRA: nf4)")
    double_quant: bool = Field(True, description="also quantise the quantisation constants (QLoRA: true)")
    compute_dtype: Literal["bfloat16", "float16", "float32"] = Field(
        "bfloat16", description="dtype of the matrix products on the dequantised weights"
    )


class ModelSection(StrictModel):
    """Which model to fine-tune and how to load it."""

    name_or_path: str = Field(..., description="HF hub id or a local save_pretrained folder")
    dtype: Literal["auto", "float32", "bfloat16", "float16"] = Field(
        "float32", description="weights dtype when loading (auto: the dtype the model folder was saved in)"
    )
    attn_implementation: str | None = Field(
        None, description="attention kernel: sdpa, eager, flash_attention_2 (None: transformers' default)"
    )
    gradient_checkpointing: bool = Field(False, description="recompute activations to save memory")
    trust_remote_code: bool = Field(False, description="run model code from the hub (must be set explicitly)")
    freeze: list[str] = Field(
        default_factory=list,
        description="regexes over parameter names to keep frozen in full fine-tuning, e.g. "
        "['visual\\.(patch_embed|blocks)'] for Qwen2-VL's vision tower",
    )
    processor: ProcessorSection = Field(
        default_factory=ProcessorSection, description="image-token budget (unset: the folder's own settings)"
    )
    quantization: QuantizationSection | None = Field(
        None, description="QLoRA: load the base weights in 4 bit (CUDA and bitsandbytes; needs lora.enabled)"
    )


class LoraSection(StrictModel):
    """LoRA through peft. The default targets are the language model's projections (vision frozen)."""

    enabled: bool = Field(False, description="train a LoRA adapter (false: full fine-tuning)")
    r: int = Field(64, gt=0, description="LoRA rank")
    alpha: int = Field(16, gt=0, description="LoRA alpha")
    dropout: float = Field(0.05, ge=0, lt=1, description="LoRA dropout")
    target_modules: list[str] | str | None = Field(
        None, description="module names or a regex; None: language-model q/k/v/o/gate/up/down projections"
    )
    modules_to_save: list[str] | None = Field(None, description="extra modules trained in full and saved")
    merge_on_save: bool = Field(False, description="also save the adapter merged into the base model")


class DataSection(StrictModel):
    """Where rows come from. ``builder`` picks the task; the rest are its inputs and filters.

    The fields that name the task's inputs (``builder``, ``images_root``, ``val_annotations``,
    ``split``, ``options``) have no default: the ROADWork and the advisor recipes set them
    differently, so every recipe states them (null or ``{}`` where the builder takes none).
    """

    builder: str = Field(
        ..., description="registry name (roadwork, advice_sip, ...) or 'package.module:function' returning rows"
    )
    annotations: str | list[str] = Field(
        ..., description="annotations file, or a list pooled in order (ROADWork pathways JSON for 'roadwork')"
    )
    images_root: str | None = Field(..., description="folder that image paths are relative to (null: none)")
    protocol: Literal["official", "pooled"] = Field(
        "official",
        description="official: 'annotations' (the train file) is hashed into SFT/RFT pools and "
        "'val_annotations' (the official val file) is the held-out test set; pooled: the paper's "
        "protocol, annotations + val_annotations pooled and hashed, no held-out test set",
    )
    val_annotations: str | None = Field(
        ..., description="official val file: held out as the test set (official) or pooled (pooled); null: none"
    )
    split: Literal["all", "sft", "rft"] = Field(
        ...,
        description="sft: the SFT pool (ids with sha256 unit < sft_fraction; the same for every seed "
        "and ratio); rft: the rft_easy_hard set drawn from the RFT pool; all: both pools",
    )
    sft_fraction: float = Field(0.8, gt=0, lt=1, description="share of ids (by hash) in the SFT pool")
    rft_easy_hard: tuple[int, int] = Field(
        (6, 4), description="easy:hard ratio of the rft set, drawn from the RFT pool only (the paper's best: 6:4; "
        "ablation 10:0, 0:10)"
    )
    allow_overlap: bool = Field(
        False, description="rft: run even if prompts are rows the starting model trained on (its train_ids.json)"
    )
    subset: Literal["all", "easy", "hard"] = Field("all", description="keep only easy or hard samples")
    max_samples: int | None = Field(None, gt=0, description="keep at most this many rows (after the filters)")
    on_bad_record: Literal["fail", "skip"] = Field("fail", description="a malformed annotation: stop or skip it")
    prompt: PromptConfig = Field(default_factory=PromptConfig, description="prompt and answer format")
    seed: int | None = Field(
        None, description="which RFT-pool rows fill the ratio (None: the run's seed); never moves a row between pools"
    )
    options: dict[str, Any] = Field(
        ..., description="builder-specific options, validated strictly by the builder ({}: none)"
    )
    visits: str | None = Field(
        None,
        description="an RL run folder (its visited.jsonl) or that file: the rows become the prompts that run "
        "visited, in its order and multiplicity (a row matches by source_id, else id), and SFT samples them in "
        "that order: the equal-budget supervised control of that RL arm",
    )


class TrainSection(StrictModel):
    """Optimisation and logging; mapped onto trl's config (see :func:`trainer_args`).

    The run's length and batch (``epochs``, ``max_steps``, ``per_device_batch_size``,
    ``save_steps``) have no default: the tiny recipes set them per task, so every recipe states them.
    """

    epochs: float = Field(..., gt=0, description="passes over the data (ignored when max_steps > 0)")
    max_steps: int = Field(..., description="stop after this many optimizer steps (-1: use epochs)")
    per_device_batch_size: int = Field(..., gt=0, description="rows per device per micro-step")
    gradient_accumulation_steps: int = Field(1, gt=0, description="micro-steps per optimizer step")
    lr: float = Field(2e-3, gt=0, description="peak learning rate")
    weight_decay: float = Field(0.0, ge=0, description="AdamW weight decay")
    warmup_ratio: float = Field(0.03, ge=0, lt=1, description="share of steps with linear warm-up")
    lr_scheduler: str = Field("cosine", description="transformers scheduler name (linear, cosine, constant, ...)")
    max_grad_norm: float = Field(1.0, gt=0, description="gradient clipping")
    optim: str = Field("adamw_torch", description="transformers optimizer name")
    precision: Literal["auto", "fp32", "bf16", "fp16"] = Field(
        "fp32", description="mixed precision; auto = bf16 on a CUDA GPU that supports it, else fp32"
    )
    logging_steps: int = Field(10, gt=0, description="log every N optimizer steps")
    save_steps: int = Field(..., gt=0, description="write a checkpoint every N optimizer steps")
    save_total_limit: int | None = Field(1, description="keep at most this many checkpoints")
    report_to: list[Literal["tensorboard", "wandb"]] = Field(
        default_factory=list, description="extra loggers (metrics.jsonl is always written)"
    )
    dataloader_num_workers: int = Field(0, ge=0, description="data loading worker processes")
    progress_bar: bool = Field(True, description="show a tqdm progress bar on rank 0")
