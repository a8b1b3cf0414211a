"""The pieces every trl stage (``sft``, ``rft``) builds its trainer from, written once: freezing
(:func:`freeze_parameters`), the LoRA config (:func:`peft_config_from`), the trl config's shared
fields (:func:`trainer_args`, the one home of version shims), saving (:func:`save_final`) and the
model card (:func:`write_model_card`), and reading back a saved model's data section
(:func:`read_data_section`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import re
from pathlib import Path
from typing import Any

from laviplan.config import ConfigError, dump_config, write_json_atomic, write_text_atomic
from laviplan.train.launch import has_accelerator
from laviplan.train.provenance import write_train_ids
from laviplan.train.run_dir import DATA_CARD_FILE
from laviplan.train.sections import DataSection, LoraSection, ModelSection, TrainSection

logger = logging.getLogger(__name__)

__all__ = ["freeze_parameters", "peft_config_from", "trainer_args", "grouped_optimizer", "write_model_card",
           "read_data_section", "save_final"]


def freeze_parameters(model, model_section: ModelSection, lora: LoraSection) -> int:
    """Apply ``model.freeze``: ``requires_grad=False`` on every parameter whose name matches one of
    its regexes (``re.search``); returns how many parameters were frozen. A pattern that matches
    nothing, a bad regex, or freezing under LoRA (where only the adapter trains) is a
    :class:`ConfigError` naming the key (a typo must not silently train everything)."""
    patterns = model_section.freeze
    if patterns and lora.enabled:
        raise ConfigError("model.freeze applies to full fine-tuning; with LoRA only the adapter trains")
    named = dict(model.named_parameters())
    frozen = 0
    for pattern in patterns:
        try:
            rx = re.compile(pattern)
        except re.error as exc:
            raise ConfigError(f"model.freeze: bad regex {pattern!r}: {exc}") from None
        hits = [p for name, p in named.items() if rx.search(name)]
        if not hits:
            raise ConfigError(f"model.freeze: {pattern!r} matches no parameter "
                              f"(names look like {next(iter(named), '')!r})")
        for p in hits:
            if p.requires_grad:
                p.requires_grad_(False)
                frozen += p.numel()
    if patterns:
        logger.info("froze %d parameters matching %s", frozen, patterns)
    return frozen


def grouped_optimizer(model, lr_multipliers: dict[str, float], train: TrainSection):
    """``torch.optim.AdamW`` (the Trainer's ``adamw_torch``: betas 0.9 / 0.999, eps 1e-8) whose
    parameter groups run at ``train.lr`` times the factor of the first regex of ``lr_multipliers``
    matching their name (``re.search``), the rest at ``train.lr``; None when ``lr_multipliers`` is
    empty. ``train.weight_decay`` applies to matrices only (not to biases and norm weights). Passed to the trainer as ``optimizers=(optimizer, None)``, so the Trainer's scheduler
    (warm-up, cosine) scales every group alike. A regex that matches no trainable parameter is a
    :class:`ConfigError` naming it."""
    if not lr_multipliers:
        return None
    import torch

    rules = [(re.compile(pattern), pattern, factor) for pattern, factor in lr_multipliers.items()]
    groups: dict[tuple[float, bool], list] = {}
    used = set()
    for name, param in model.named_parameters():
        if not param.requires_grad:
            continue
        pattern, factor = next(((p, f) for rx, p, f in rules if rx.search(name)), (None, 1.0))
        used.add(pattern)
        groups.setdefault((factor, param.ndim >= 2), []).append(param)
    unused = [p for _, p, _ in rules if p not in used]
    if unused:
        raise ConfigError(f"sft.lr_multipliers: {unused} match no trainable parameter")
    params = [{"params": ps, "lr": train.lr * factor, "weight_decay": train.weight_decay if decay else 0.0}
              for (factor, decay), ps in groups.items()]
    logger.info("optimizer groups (lr factor, decay): %s", {k: sum(p.numel() for p in ps) for k, ps in groups.items()})
    return torch.optim.AdamW(params, lr=train.lr, betas=(0.9, 0.999), eps=1e-8)


def peft_config_from(lora: LoraSection, model_type: str = ""):
    """A ``peft.LoraConfig`` from the ``lora`` section (None when LoRA is off)."""
    if not lora.enabled:
        return None
    from laviplan.models.vlm import lora_config

    return lora_config(lora.r, lora.alpha, lora.dropout, lora.target_modules, lora.modules_to_save, model_type)


def _precision_flags(precision: str) -> dict[str, bool]:
    import torch

    if precision == "auto":
        cuda_bf16 = torch.cuda.is_available() and torch.cuda.is_bf16_supported()
        precision = "bf16" if cuda_bf16 else "fp32"
    return {"bf16": precision == "bf16", "fp16": precision == "fp16"}


def trainer_args(config_cls: type, run_dir: Path, train: TrainSection, model: ModelSection, seed: int,
                 passthrough: dict[str, Any] | None = None, passthrough_key: str = "grpo.extra", **extra: Any):
    """Build a trl config (``SFTConfig``/``GRPOConfig``) with the fields every stage shares.

    ``extra`` are the stage's own typed fields; ``passthrough`` are a user's untyped trl fields
    (``grpo.extra``): a name the trl config does not have, or one that laviplan already sets from
    another key, is a :class:`ConfigError` naming ``<passthrough_key>.<name>``. The trl config's own
    ``ValueError`` (e.g. an inconsistent vLLM setting) becomes a one-line :class:`ConfigError`.
    Version differences (``activation_checkpointing`` from transformers 5.23) are handled here
    and nowhere else.
    """
    import difflib

    names = {f.name for f in dataclasses.fields(config_cls)}
    kwargs: dict[str, Any] = dict(
        output_dir=str(run_dir),
        num_train_epochs=train.epochs,
        max_steps=train.max_steps,
        per_device_train_batch_size=train.per_device_batch_size,
        gradient_accumulation_steps=train.gradient_accumulation_steps,
        learning_rate=train.lr,
        weight_decay=train.weight_decay,
        warmup_ratio=train.warmup_ratio,
        lr_scheduler_type=train.lr_scheduler,
        max_grad_norm=train.max_grad_norm,
        optim=train.optim,
        logging_steps=train.logging_steps,
        save_strategy="steps",
        save_steps=train.save_steps,
        save_total_limit=train.save_total_limit,
        report_to=list(train.report_to) or "none",
        dataloader_num_workers=train.dataloader_num_workers,
        disable_tqdm=not train.progress_bar,
        seed=seed,
        data_seed=seed,
        remove_unused_columns=False,
        use_cpu=not has_accelerator(),
        **_precision_flags(train.precision),
    )
    key = "activation_checkpointing" if "activation_checkpointing" in names else "gradient_checkpointing"
    kwargs[key] = model.gradient_checkpointing
    if model.gradient_checkpointing:
        kwargs[f"{key}_kwargs"] = {"use_reentrant": False}
    if "warmup_ratio" not in names:
        kwargs.pop("warmup_ratio")
    kwargs.update(extra)
    unknown = sorted(k for k in kwargs if k not in names)
    if unknown:
        raise ConfigError(f"{config_cls.__name__} has no field(s) {unknown} in this trl version")
    for name, value in (passthrough or {}).items():
        if name not in names:
            import trl

            hint = difflib.get_close_matches(name, sorted(names), n=1)
            raise ConfigError(f"{passthrough_key}.{name}: trl {trl.__version__}'s {config_cls.__name__} has no field "
                              f"'{name}'" + (f" (did you mean '{hint[0]}'?)" if hint else ""))
        if name in kwargs:
            raise ConfigError(f"{passthrough_key}.{name}: laviplan sets {config_cls.__name__}.{name} from its own "
                              "config keys; set it there")
        kwargs[name] = value
    try:
        return config_cls(**kwargs)
    except (ValueError, TypeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{config_cls.__name__} refused the settings: {first}") from None


def write_model_card(folder: Path, *, stage: str, base_model: str, data: DataSection, cfg: Any,
                     metrics: dict[str, Any], adapter: bool) -> Path:
    """A short README.md: base model, data, resolved config, final metrics."""
    shown = {k: v for k, v in metrics.items() if isinstance(v, (int, float, str))}
    text = (
        f"---\nlibrary_name: {'peft' if adapter else 'transformers'}\nbase_model: {base_model}\n"
        f"tags: [laviplan, {stage}]\n---\n\n"
        f"# laviplan {stage}: {getattr(cfg, 'name', '')}\n\n"
        f"- base model: `{base_model}`\n"
        f"- weights: {'LoRA adapter' if adapter else 'full model'}\n"
        f"- data: `{data.builder}` from `{data.annotations}` (protocol {data.protocol}, split {data.split}, "
        f"subset {data.subset}; row ids in `train_ids.json`)\n"
        f"- command: `laviplan {stage} --config config.yaml`\n\n"
        f"## Final metrics\n\n```json\n{json.dumps(shown, indent=2)}\n```\n\n"
        f"## Config\n\n```yaml\n{dump_config(cfg)}```\n"
    )
    return write_text_atomic(folder / "README.md", text)




#: Data fields without a default now, at the values a folder saved before they were recorded took.
_SAVED_DATA_DEFAULTS = {"builder": "roadwork", "images_root": None, "val_annotations": None, "split": "sft",
                        "options": {}}


def read_data_section(model_dir: str | os.PathLike) -> DataSection | None:
    """The ``data`` section a saved model was trained with (its prompt config), if recorded in
    the folder or, for a ``checkpoint-N`` folder, in its run directory. A field the file lacks
    (written before it existed) takes the value it then defaulted to."""
    for p in (Path(model_dir) / DATA_CARD_FILE, Path(model_dir).parent / DATA_CARD_FILE):
        if p.is_file():
            return DataSection.model_validate({**_SAVED_DATA_DEFAULTS, **json.loads(p.read_text())})
    return None


def save_final(trainer, processor, run_dir: Path, lora: LoraSection, data: DataSection | None = None,
               train_ids: dict[str, Any] | None = None) -> Path:
    """Save the adapter (or full model) + processor to ``run_dir/final``; with
    ``lora.merge_on_save`` also ``run_dir/final_merged``. The ``data`` section (prompt and answer
    frame) goes to ``laviplan_data.json``, so evaluation rebuilds the training prompt, and the
    training-row record (``train_ids``) to ``train_ids.json``, so the next stage can check its rows
    against it. Rank 0 writes; the other ranks wait."""
    final = run_dir / "final"
    trainer.save_model(str(final))
    if trainer.is_world_process_zero():
        folders = [final]
        processor.save_pretrained(str(final))
        if lora.enabled and lora.merge_on_save:
            merged = trainer.model.merge_and_unload()
            merged.save_pretrained(str(run_dir / "final_merged"))
            processor.save_pretrained(str(run_dir / "final_merged"))
            folders.append(run_dir / "final_merged")
        for folder in folders:
            if data is not None:
                write_json_atomic(folder / DATA_CARD_FILE, data.model_dump(mode="json"))
            if train_ids is not None:
                write_train_ids(folder, train_ids)
    trainer.accelerator.wait_for_everyone()
    return final
