"""Config sections shared by every trainer. Pydantic only: importing this never imports torch.

* :class:`RunSection`: the run fields every training command has (``name``, ``seed``,
  ``output_dir``, ``output_root``, ``resume``), defined once;
* :class:`ModelSection`, :class:`LoraSection`, :class:`DataSection`, :class:`TrainSection`: the
  sections of the trl-based stages (``laviplan sft`` and ``laviplan rft``).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from laviplan.config import StrictModel
from laviplan.data.prompts import PromptConfig

__all__ = ["RunSection", "ModelSection", "LoraSection", "DataSection", "TrainSection"]


class RunSection(StrictModel):
    """Fields of a run: where it is written and whether it continues an earlier one.

    A command's config class derives from this and may give ``name`` its own default. The run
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


class ModelSection(StrictModel):
    """Which model to fine-tune and how to load it."""

    name_or_path: str = Field(..., description="HF hub id or a local save_pretrained folder")
    dtype: Literal["auto", "float32", "bfloat16", "float16"] = Field(
        "auto", description="weights dtype when loading"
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


class LoraSection(StrictModel):
    """LoRA through peft. The default targets are the language model's projections (vision frozen)."""

    enabled: bool = Field(True, description="train a LoRA adapter (false: full fine-tuning)")
    r: int = Field(64, gt=0, description="LoRA rank")
    alpha: int = Field(16, gt=0, description="LoRA alpha")
    dropout: float = Field(0.05, ge=0, lt=1, description="LoRA dropout")
    target_modules: list[str] | str | None = Field(
        None, description="module names or a regex; None: language-model q/k/v/o/gate/up/down projections"
    )
    modules_to_save: list[str] | None = Field(None, description="extra modules trained in full and saved")
    merge_on_save: bool = Field(False, description="also save the adapter merged into the base model")


class DataSection(StrictModel):
    """Where rows come from. ``builder`` picks the task; the rest are its inputs and filters."""

    builder: str = Field(
        "roadwork", description="registry name (roadwork) or 'package.module:function' returning rows"
    )
    annotations: str | list[str] = Field(
        ..., description="annotations file, or a list pooled in order (ROADWork pathways JSON for 'roadwork')"
    )
    images_root: str | None = Field(None, description="folder that image paths are relative to")
    protocol: Literal["official", "pooled"] = Field(
        "official",
        description="official: 'annotations' (the train file) is hashed into SFT/RFT pools and "
        "'val_annotations' (the official val file) is the held-out test set; pooled: the paper's "
        "protocol, annotations + val_annotations pooled and hashed, no held-out test set",
    )
    val_annotations: str | None = Field(
        None, description="official val file: held out as the test set (official) or pooled (pooled)"
    )
    split: Literal["all", "sft", "rft"] = Field(
        "sft",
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
        default_factory=dict, description="builder-specific options, validated strictly by the builder"
    )


class TrainSection(StrictModel):
    """Optimisation and logging; mapped onto trl's config (see :func:`trainer_args`)."""

    epochs: float = Field(1.0, gt=0, description="passes over the data (ignored when max_steps > 0)")
    max_steps: int = Field(-1, description="stop after this many optimizer steps (-1: use epochs)")
    per_device_batch_size: int = Field(4, gt=0, description="rows per device per micro-step")
    gradient_accumulation_steps: int = Field(1, gt=0, description="micro-steps per optimizer step")
    lr: float = Field(1e-5, gt=0, description="peak learning rate")
    weight_decay: float = Field(0.0, ge=0, description="AdamW weight decay")
    warmup_ratio: float = Field(0.0, ge=0, lt=1, description="share of steps with linear warm-up")
    lr_scheduler: str = Field("cosine", description="transformers scheduler name (linear, cosine, constant, ...)")
    max_grad_norm: float = Field(1.0, gt=0, description="gradient clipping")
    optim: str = Field("adamw_torch", description="transformers optimizer name")
    precision: Literal["auto", "fp32", "bf16", "fp16"] = Field(
        "auto", description="mixed precision; auto = bf16 on a CUDA GPU that supports it, else fp32"
    )
    logging_steps: int = Field(10, gt=0, description="log every N optimizer steps")
    save_steps: int = Field(500, gt=0, description="write a checkpoint every N optimizer steps")
    save_total_limit: int | None = Field(2, description="keep at most this many checkpoints")
    report_to: list[Literal["tensorboard", "wandb"]] = Field(
        default_factory=list, description="extra loggers (metrics.jsonl is always written)"
    )
    dataloader_num_workers: int = Field(0, ge=0, description="data loading worker processes")
    progress_bar: bool = Field(True, description="show a tqdm progress bar on rank 0")
