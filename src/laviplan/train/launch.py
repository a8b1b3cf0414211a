"""How a training command runs under ``accelerate launch``: checked at start, shared by every rank.

Every training command (``sft``, ``rft``, ``diffusion pretrain``, ``diffusion rft``) calls
:func:`check_launch` first and :func:`prepare_run_dir` before it writes anything:

* :func:`prepare_run_dir`: rank 0 alone creates (or, with ``resume``, finds) the run directory and
  writes ``config.yaml``; the path is broadcast, so every rank writes into one folder. Each rank
  also receives rank 0's resolved config and compares it with its own: a rank that resolved a
  different config (another working directory, another file) stops with a :class:`ConfigError`.
* :func:`check_launch`: under a DeepSpeed launch, the keys of the launcher config's
  ``deepspeed_config`` section (accelerate passes their names to each process) and of a DeepSpeed
  JSON file are checked against the known keys, so a misspelt key fails before a model loads
  (accelerate itself drops unknown keys of that section without a word). An FSDP launch on a
  machine without an accelerator is refused: accelerate 1.16 only enables FSDP for GPU-like
  devices and otherwise runs the launch as plain CPU DDP (``MULTI_CPU``), without sharding.
  The diffusion loops refuse DeepSpeed and FSDP launches altogether (DDP only).
* :func:`validate_accelerate_config`: the same checks on a launcher YAML file (and its DeepSpeed
  JSON), plus its ``fsdp_config`` section, for tests and for checking a file before a launch.

Multi-process CPU runs use accelerate's own gloo DDP (``configs/accelerate/cpu_2proc.yaml``);
nothing here reimplements distributed machinery.
"""

from __future__ import annotations

import difflib
import json
import os
from pathlib import Path
from typing import Any, Iterable

from laviplan.config import ConfigError, dump_config, make_run_dir, write_text_atomic

__all__ = [
    "ACCELERATE_DEEPSPEED_KEYS",
    "ACCELERATE_FSDP_KEYS",
    "DEEPSPEED_JSON_KEYS",
    "DEEPSPEED_ZERO_KEYS",
    "check_launch",
    "has_accelerator",
    "is_main_process",
    "prepare_run_dir",
    "validate_accelerate_config",
    "validate_deepspeed_json",
]

#: Keys of the ``deepspeed_config`` section of an accelerate launcher YAML (accelerate 1.16's
#: ``accelerate launch`` DeepSpeed options). accelerate copies them onto its launch arguments and
#: silently drops any other name.
ACCELERATE_DEEPSPEED_KEYS = frozenset({
    "deepspeed_config_file", "zero_stage", "offload_optimizer_device", "offload_param_device",
    "offload_optimizer_nvme_path", "offload_param_nvme_path", "gradient_accumulation_steps",
    "gradient_clipping", "zero3_init_flag", "zero3_save_16bit_model", "deepspeed_hostfile",
    "deepspeed_exclusion_filter", "deepspeed_inclusion_filter", "deepspeed_multinode_launcher",
    "deepspeed_moe_layer_cls_names",
})

#: Keys of the ``fsdp_config`` section of an accelerate launcher YAML (accelerate 1.16).
ACCELERATE_FSDP_KEYS = frozenset({
    "fsdp_version", "fsdp_offload_params", "fsdp_min_num_params", "fsdp_sharding_strategy",
    "fsdp_reshard_after_forward", "fsdp_auto_wrap_policy", "fsdp_transformer_layer_cls_to_wrap",
    "fsdp_backward_prefetch", "fsdp_state_dict_type", "fsdp_forward_prefetch", "fsdp_use_orig_params",
    "fsdp_cpu_ram_efficient_loading", "fsdp_sync_module_states", "fsdp_activation_checkpointing",
    "fsdp_activation_checkpointing_offload",
})

#: Top-level keys of a DeepSpeed JSON config (DeepSpeed reads these and ignores any other name).
DEEPSPEED_JSON_KEYS = frozenset({
    "train_batch_size", "train_micro_batch_size_per_gpu", "gradient_accumulation_steps", "optimizer",
    "scheduler", "zero_optimization", "zero_allow_untested_optimizer", "zero_force_ds_cpu_optimizer",
    "fp16", "bf16", "bfloat16", "amp", "torch_autocast", "gradient_clipping", "prescale_gradients",
    "gradient_predivide_factor", "communication_data_type", "seq_parallel_comm_data_type",
    "sparse_gradients", "disable_allgather", "steps_per_print", "wall_clock_breakdown",
    "memory_breakdown", "dump_state", "flops_profiler", "activation_checkpointing", "sparse_attention",
    "aio", "tensorboard", "wandb", "csv_monitor", "comet", "elasticity", "autotuning",
    "compression_training", "data_efficiency", "curriculum_learning", "checkpoint", "data_types",
    "dataloader_drop_last", "eigenvalue", "progressive_layer_drop", "pipeline", "hybrid_engine",
    "nebula", "weight_quantization", "quantize_training", "compile", "tensor_parallel", "timers",
    "vocabulary_size", "use_data_before_expert_parallelism", "graph_harvesting", "zenflow",
})

#: Keys of DeepSpeed's ``zero_optimization`` block (field names and their ``stage3_`` aliases).
DEEPSPEED_ZERO_KEYS = frozenset({
    "stage", "contiguous_gradients", "reduce_scatter", "reduce_bucket_size",
    "use_multi_rank_bucket_allreduce", "allgather_partitions", "allgather_bucket_size", "overlap_comm",
    "compute_grad_norm", "load_from_fp32_weights", "elastic_checkpoint", "offload_param",
    "offload_optimizer", "zenflow", "sub_group_size", "cpu_offload_param", "cpu_offload_use_pin_memory",
    "cpu_offload", "prefetch_bucket_size", "stage3_prefetch_bucket_size", "adaptive_prefetch_bucket_size",
    "stage3_adaptive_prefetch_bucket_size", "adaptive_prefetch_min_size",
    "stage3_adaptive_prefetch_min_size", "adaptive_prefetch_max_size", "stage3_adaptive_prefetch_max_size",
    "param_persistence_threshold", "stage3_param_persistence_threshold", "model_persistence_threshold",
    "stage3_model_persistence_threshold", "max_live_parameters", "stage3_max_live_parameters",
    "max_reuse_distance", "stage3_max_reuse_distance", "gather_16bit_weights_on_model_save",
    "stage3_gather_16bit_weights_on_model_save", "stage3_gather_fp16_weights_on_model_save",
    "module_granularity_threshold", "stage3_module_granularity_threshold",
    "use_all_reduce_for_fetch_params", "stage3_use_all_reduce_for_fetch_params", "allgather_sequential",
    "stage3_allgather_sequential", "ignore_unused_parameters", "legacy_stage1", "round_robin_gradients",
    "parameter_alignment", "zero_hpz_partition_size", "zero_quantized_weights",
    "zero_quantized_nontrainable_weights", "zero_quantized_gradients", "memory_efficient_linear",
    "pipeline_loading_checkpoint", "override_module_apply", "log_trace_cache_warnings",
    "enable_sanity_checks", "save_muon_momentum_buffer_in_memory", "leaf_module", "mics_shard_size",
    "mics_hierarchical_params_gather",
})


# ----------------------------------------------------------------------------- ranks and devices


def is_main_process() -> bool:
    """True on rank 0 (or without a distributed launch)."""
    return int(os.environ.get("RANK", os.environ.get("LOCAL_RANK", "0"))) == 0


def has_accelerator() -> bool:
    """True when torch sees a CUDA (or other accelerator) device. Without one, runs use the CPU
    explicitly, which is what makes a multi-process CPU launch a real gloo DDP run."""
    import torch

    acc = getattr(torch, "accelerator", None)
    if acc is not None and hasattr(acc, "is_available"):
        return bool(acc.is_available())
    return torch.cuda.is_available()


# ----------------------------------------------------------------------------- run directory


def prepare_run_dir(command: str, cfg: Any) -> Path:
    """Create (rank 0) or find the run directory; every rank gets the same path.

    Rank 0 writes ``config.yaml`` (the resolved config). ``cfg`` needs ``name``, ``output_dir``,
    ``output_root`` and ``resume``. Under ``accelerate launch`` rank 0's path and resolved config
    are broadcast: every rank uses that one folder, and a rank whose own resolved config differs
    raises a :class:`ConfigError` (all ranks stop, none trains on another config).
    """
    from accelerate import PartialState
    from accelerate.utils import broadcast_object_list, gather_object

    state = PartialState(cpu=not has_accelerator())
    text = dump_config(cfg)
    holder: list[Any] = [None, text]
    if state.is_main_process:
        try:
            holder[0] = str(make_run_dir(command, cfg.name, cfg.output_dir, cfg.resume, cfg.output_root))
        except ConfigError as exc:
            holder[0] = exc
    if state.num_processes > 1:
        broadcast_object_list(holder, from_process=0)
    if isinstance(holder[0], ConfigError):
        raise holder[0]
    differs = [holder[1] != text]
    if state.num_processes > 1:  # every rank learns which ranks differ, so all of them stop together
        differs = gather_object(differs)
    if any(differs):
        ranks = [r for r, d in enumerate(differs) if d]
        raise ConfigError(
            f"rank(s) {ranks} resolved a different config than rank 0: launch every process from the same "
            "working directory with the same config file and overrides"
        )
    run = Path(holder[0])
    if state.is_main_process:
        write_text_atomic(run / "config.yaml", text)
    return run


# ----------------------------------------------------------------------------- launcher configs


def _unknown(keys: Iterable[str], known: frozenset[str], where: str) -> None:
    for key in keys:
        if key not in known:
            hint = difflib.get_close_matches(key, sorted(known), n=1)
            suggestion = f" (did you mean '{hint[0]}'?)" if hint else ""
            raise ConfigError(f"{where}: unknown key '{key}'{suggestion}")


def validate_deepspeed_json(path: str | os.PathLike) -> dict[str, Any]:
    """Check the top-level and ``zero_optimization`` keys of a DeepSpeed JSON config."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"deepspeed_config_file not found: {p}")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{p}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: top level must be an object")
    _unknown(data, DEEPSPEED_JSON_KEYS, str(p))
    zero = data.get("zero_optimization")
    if isinstance(zero, dict):
        _unknown(zero, DEEPSPEED_ZERO_KEYS, f"{p}: zero_optimization")
    return data


def validate_accelerate_config(path: str | os.PathLike) -> dict[str, Any]:
    """Check an accelerate launcher YAML: the keys of its ``deepspeed_config`` and ``fsdp_config``
    sections (and of the DeepSpeed JSON it names). Top-level keys are checked by accelerate itself."""
    import yaml

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"accelerate config not found: {p}")
    data = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: top level must be a mapping")
    for section, known in (("deepspeed_config", ACCELERATE_DEEPSPEED_KEYS), ("fsdp_config", ACCELERATE_FSDP_KEYS)):
        block = data.get(section) or {}
        if not isinstance(block, dict):
            raise ConfigError(f"{p}: {section} must be a mapping")
        _unknown(block, known, f"{p}: {section}")
    ds_file = (data.get("deepspeed_config") or {}).get("deepspeed_config_file")
    if ds_file:
        validate_deepspeed_json(ds_file if Path(ds_file).is_absolute() else Path.cwd() / ds_file)
    return data


def check_launch(sharded: bool = True) -> None:
    """Refuse a launch that would not run as configured, before any model loads.

    ``sharded=False`` (the diffusion loops, whose head is a few million parameters and whose
    checkpoints hold plain tensors) refuses DeepSpeed and FSDP launches outright: single process
    or DDP only.

    * DeepSpeed launch (``ACCELERATE_USE_DEEPSPEED=true``): every key of the launcher YAML's
      ``deepspeed_config`` section (accelerate passes their names in ``ACCELERATE_CONFIG_DS_FIELDS``)
      must be known, and so must the keys of the DeepSpeed JSON (``ACCELERATE_DEEPSPEED_CONFIG_FILE``).
    * FSDP launch (``ACCELERATE_USE_FSDP=true``) without an accelerator: refused, since accelerate
      1.16 would run it as unsharded CPU DDP.
    """
    env = os.environ
    deepspeed = env.get("ACCELERATE_USE_DEEPSPEED", "false").lower() == "true"
    fsdp = env.get("ACCELERATE_USE_FSDP", "false").lower() == "true"
    if not sharded and (deepspeed or fsdp):
        raise ConfigError(
            f"this command trains with plain DDP: launch it with one process, multi_gpu_ddp.yaml or "
            f"cpu_2proc.yaml, not {'DeepSpeed' if deepspeed else 'FSDP'}"
        )
    if deepspeed:
        fields = [f.strip() for f in env.get("ACCELERATE_CONFIG_DS_FIELDS", "").split(",") if f.strip()]
        _unknown(fields, ACCELERATE_DEEPSPEED_KEYS | {"mixed_precision"}, "accelerate config deepspeed_config")
        ds_file = env.get("ACCELERATE_DEEPSPEED_CONFIG_FILE")
        if ds_file:
            validate_deepspeed_json(ds_file)
    if fsdp and not has_accelerator():
        raise ConfigError(
            "FSDP launch without a GPU: accelerate 1.16 enables FSDP only on GPU-like devices and would run "
            "this as unsharded CPU DDP; on the CPU use configs/accelerate/cpu_2proc.yaml"
        )
