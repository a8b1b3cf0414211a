"""``laviplan rft`` config: GRPO with verifiable rewards on top of an SFT model.

Sections: ``model`` (the SFT output: policy initialisation *and* frozen reference), ``lora`` (a new
adapter on top, or full weights), ``data`` (prompt-only rows; the task lives in ``data.builder``),
``rewards`` (registry names or dotted paths, with weights), ``monitor`` (what "well formatted"
means), ``train`` (optimiser and logging, shared with ``sft``) and ``grpo`` (everything GRPO-specific,
mapped one-to-one onto ``trl.GRPOConfig``).

The same config drives every GRPO stage: LaViPlan's RFT (``format`` + ``planning`` on ROADWork
rows) and the advisor's DAG (another ``data.builder`` and the alignment reward). Shipped recipes:
``configs/laviplan/*_rft.yaml`` and ``configs/advice/*_dag.yaml``. Pydantic only: validating a
recipe never imports torch or transformers.

Batch sizes follow trl: ``train.per_device_batch_size`` counts *completions* per device and
micro-step, so it holds ``per_device_batch_size / grpo.num_generations`` prompts. The generation
batch (``per_device_batch_size x gradient_accumulation_steps x processes``) must be a multiple of
the group size.

vLLM (GPU machines only, ``pip install vllm``): ``grpo.vllm.enabled: true`` with
``grpo.vllm.mode: colocate`` runs vLLM inside the training processes and shares their GPUs
(``gpu_memory_utilization`` caps its share, ``tensor_parallel_size`` shards it); ``mode: server``
talks to a separate ``trl vllm-serve --model <the SFT folder>`` started beforehand on other GPUs
(``server_base_url``, or ``server_host`` + ``server_port``). On the CPU leave it off: generation
then uses ``model.generate``.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from laviplan.answers import TAGS
from laviplan.config import StrictModel
from laviplan.rewards.config import RewardSpec
from laviplan.train.sections import DataSection, LoraSection, ModelSection, RunSection, TrainSection

__all__ = ["VLLMSection", "GRPOSection", "MonitorSection", "RFTTrainSection", "RFTConfig"]


class VLLMSection(StrictModel):
    """vLLM generation through trl (GPU only). Maps onto GRPOConfig's ``vllm_*`` fields."""

    enabled: bool = Field(False, description="generate with vLLM instead of model.generate (needs a GPU and vllm)")
    mode: Literal["colocate", "server"] = Field(
        "colocate", description="colocate: vLLM inside the training processes; server: a separate `trl vllm-serve`"
    )
    server_base_url: str | None = Field(None, description="server mode: e.g. http://host:8000 (overrides host/port)")
    server_host: str = Field("0.0.0.0", description="server mode: host of the vLLM server")
    server_port: int = Field(8000, description="server mode: port of the vLLM server")
    server_timeout: float = Field(240.0, gt=0, description="server mode: seconds to wait for the server")
    gpu_memory_utilization: float = Field(0.3, gt=0, le=1, description="colocate mode: GPU memory share for vLLM")
    tensor_parallel_size: int = Field(1, gt=0, description="colocate mode: GPUs per vLLM engine")
    max_model_length: int | None = Field(None, gt=0, description="vLLM context (>= longest prompt + max completion)")
    enable_sleep_mode: bool = Field(False, description="colocate mode: offload vLLM weights during the optimiser step")

    def trl_kwargs(self) -> dict[str, Any]:
        if not self.enabled:
            return {"use_vllm": False}
        return {
            "use_vllm": True,
            "vllm_mode": self.mode,
            "vllm_server_base_url": self.server_base_url,
            "vllm_server_host": self.server_host,
            "vllm_server_port": self.server_port,
            "vllm_server_timeout": self.server_timeout,
            "vllm_gpu_memory_utilization": self.gpu_memory_utilization,
            "vllm_tensor_parallel_size": self.tensor_parallel_size,
            "vllm_max_model_length": self.max_model_length,
            "vllm_enable_sleep_mode": self.enable_sleep_mode,
        }


class GRPOSection(StrictModel):
    """GRPO settings (trl.GRPOConfig names where they exist). Defaults are the tiny recipes' (the
    paper's value, where it differs, in the description); the group size, ``top_p`` and the completion
    length have none: the tiny recipes set them per task, so every recipe states them."""

    num_generations: int = Field(..., ge=2, description="group size G: completions sampled per prompt (paper: 8)")
    beta: float = Field(
        0.04, ge=0, description="KL coefficient to the frozen SFT reference (LaViPlan: > 0; 0 loads no reference)"
    )
    loss_type: Literal["grpo", "dr_grpo", "dapo", "bnpo", "cispo", "sapo", "luspo", "vespo"] = Field(
        "grpo", description="trl loss; grpo = the plain per-sequence-normalised GRPO objective (the paper's)"
    )
    scale_rewards: Literal["group", "batch", "none"] = Field(
        "group", description="advantage scaling: by the std within each group (GRPO), the batch std, or none"
    )
    temperature: float = Field(1.0, gt=0, description="sampling temperature (paper: 1.2)")
    top_p: float = Field(..., gt=0, le=1, description="nucleus sampling (paper: 0.95)")
    top_k: int = Field(0, ge=0, description="top-k sampling (0: off)")
    repetition_penalty: float = Field(1.0, gt=0, description="repetition penalty (paper: 1.2)")
    max_completion_length: int = Field(..., gt=0, description="most tokens per completion (paper: 1024)")
    num_iterations: int = Field(1, ge=1, description="optimisation passes over each generated batch (mu)")
    epsilon: float = Field(0.2, gt=0, description="PPO clip range (lower; also upper unless epsilon_high)")
    epsilon_high: float | None = Field(None, gt=0, description="upper clip range (DAPO clip-higher); None = epsilon")
    mask_truncated_completions: bool = Field(False, description="leave truncated completions out of the loss")
    multi_objective_aggregation: Literal["sum_then_normalize", "normalize_then_sum"] = Field(
        "sum_then_normalize",
        description="several rewards: sum the weighted rewards, then normalise the total within each group "
        "(GRPO), or normalise each reward within its group first and then sum them weighted (GDPO; the VLM "
        "counterpart of the diffusion head's per-component advantages)",
    )
    importance_sampling_level: Literal["token", "sequence"] = Field(
        "token", description="importance ratio per token (GRPO) or one per completion, the mean log-ratio over "
        "its tokens (GSPO; pair it with loss_type grpo)"
    )
    steps_per_generation: int | None = Field(
        4, ge=1, description="micro-steps served by one generation batch (None: gradient_accumulation_steps)"
    )
    disable_dropout: bool = Field(True, description="no dropout in policy and reference (KL is exact at step 0)")
    log_completions: bool = Field(False, description="print a table of sample completions at each log")
    vllm: VLLMSection = Field(default_factory=VLLMSection, description="vLLM generation (GPU only)")
    extra: dict[str, Any] = Field(
        default_factory=dict,
        description="any other trl.GRPOConfig field, passed as is (a name GRPOConfig lacks is an error before "
        "anything loads; `laviplan check` finds it)",
    )

    @model_validator(mode="after")
    def _extra_is_not_typed(self) -> "GRPOSection":
        typed = {**{k: k for k in type(self).model_fields if k not in ("extra", "vllm")},
                 **{f"vllm_{k}" if k != "enabled" else "use_vllm": f"vllm.{k}" for k in VLLMSection.model_fields}}
        for name in self.extra:
            if name in typed:
                raise ValueError(f"extra.{name} is the typed field grpo.{typed[name]}: set that instead")
        return self

    def trl_kwargs(self) -> dict[str, Any]:
        """The GRPOConfig keyword arguments of the typed fields (``extra`` is passed separately)."""
        kw = self.model_dump(exclude={"vllm", "extra"})
        kw.update(self.vllm.trl_kwargs())
        if kw["steps_per_generation"] is None:
            kw.pop("steps_per_generation")
        return kw


class MonitorSection(StrictModel):
    """What the per-step logs count as a well-formatted completion (``well_formed`` has no default:
    each task has its own format reward, e.g. format for LaViPlan, advice_format for the advisor)."""

    well_formed: RewardSpec | None = Field(
        ..., description="a reward whose value > 0 means well formatted (logged as completions/well_formed; "
        "null: not logged)",
    )
    tags: list[str] = Field(
        default_factory=lambda: list(TAGS),
        description="markup the rewards read; checked at start to survive trl's decoding of completions "
        "(skip_special_tokens=True drops special tokens)",
    )


class RFTTrainSection(TrainSection):
    """The ``train`` section of ``sft`` with GRPO defaults: a constant learning rate without warm-up,
    a log line every step, and ``per_device_batch_size`` counted in completions (a multiple of the
    group). ``lr`` has no default, as the run's length and batch: the tiny recipes set them per task."""

    epochs: float = Field(1.0, gt=0, description="passes over the data (ignored when max_steps > 0)")
    lr: float = Field(..., gt=0, description="peak learning rate (GRPO: small; the policy starts from SFT)")
    warmup_ratio: float = Field(0.0, ge=0, lt=1, description="share of steps with linear warm-up")
    lr_scheduler: str = Field("constant", description="transformers scheduler name (constant, linear, cosine, ...)")
    logging_steps: int = Field(1, gt=0, description="log every N optimizer steps")
    per_device_batch_size: int = Field(
        ..., gt=0, description="completions per device per micro-step (= prompts x grpo.num_generations)"
    )


class RFTConfig(RunSection):
    """GRPO fine-tuning of an SFT model with verifiable rewards and a KL penalty to it."""

    name: str = Field(..., description="run name: <output_root>/rft/<timestamp>_<name>/")
    model: ModelSection = Field(
        ..., description="the SFT output folder: the policy starts from it and the frozen reference is it"
    )
    lora: LoraSection = Field(
        default_factory=LoraSection,
        description="a new LoRA adapter on top of the SFT weights (enabled) or full weights (disabled)",
    )
    data: DataSection = Field(..., description="prompt rows (data.split: rft for LaViPlan's RFT part)")
    rewards: list[RewardSpec] = Field(
        ..., description="rewards and weights (LaViPlan: format + planning; the advisor: advice_format + "
        "binary_alignment)"
    )
    monitor: MonitorSection = Field(..., description="per-step logging options")
    train: RFTTrainSection = Field(..., description="optimisation and logging")
    grpo: GRPOSection = Field(..., description="GRPO settings")

    @model_validator(mode="after")
    def _check(self) -> "RFTConfig":
        if not self.rewards:
            raise ValueError("rewards: at least one reward is required")
        if self.train.max_steps == 0:
            raise ValueError("train.max_steps must be > 0 or -1 (use epochs)")
        if self.model.quantization is not None and not self.lora.enabled:
            raise ValueError("model.quantization (QLoRA) trains an adapter: set lora.enabled=true")
        g = self.grpo.num_generations
        per_gen = self.train.per_device_batch_size * (
            self.grpo.steps_per_generation or self.train.gradient_accumulation_steps
        )
        if per_gen % g:
            raise ValueError(
                f"train.per_device_batch_size x steps per generation ({per_gen}) must be a multiple of "
                f"grpo.num_generations ({g})"
            )
        return self
