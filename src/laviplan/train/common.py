"""Machinery shared by the trl-based stages (``sft``, ``rft``): written once, used by both.

* :func:`trainer_args`: the arguments every trl config shares, from the config sections of
  :mod:`laviplan.train.sections` (re-exported here);
* the run directory on rank 0 only, shared with the other ranks (:func:`prepare_run`, over
  :func:`laviplan.train.launch.prepare_run_dir`), the resolved config written next to it, one
  seed for everything, and resume detection that refuses a resume request without a checkpoint
  (:func:`find_resume_checkpoint`);
* :class:`JsonlMetricsCallback`: a ``TrainerCallback`` writing namespaced metrics
  (``train/loss``, ``train/rewards/format/mean``) to ``metrics.jsonl``, one line per step, rank 0 only;
* :func:`build_dataset`: the ``data`` section -> a ``datasets.Dataset`` of trl rows, with every
  filter checked (zero rows is a :class:`ConfigError` naming the filter) *before* a model loads;
* :func:`write_model_card` and :func:`save_final`;
* the training-row record (:data:`TRAIN_IDS_FILE`, ``train_ids.json``): ``laviplan sft`` writes
  the ids of every row it trained on (plus those its starting model had trained on) next to the
  weights, and ``laviplan rft`` refuses prompts that overlap them (:func:`check_prompt_overlap`)
  unless ``data.allow_overlap``.

The task-specific part of a stage (which rows, which prompt) is the ``data.builder``: a registry
name (``roadwork``) or a dotted path ``package.module:function`` taking the :class:`DataSection`
and returning a list of rows, so the advisor's QA SFT reuses ``laviplan sft`` unchanged.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import logging
import os
import re
from pathlib import Path
from typing import Any, Callable

from laviplan.config import ConfigError, MetricsLogger, dump_config, write_json_atomic, write_text_atomic
from laviplan.train.launch import has_accelerator, is_main_process, prepare_run_dir
from laviplan.train.sections import DataSection, LoraSection, ModelSection, RunSection, TrainSection

logger = logging.getLogger(__name__)

#: Written next to saved weights (and in the run dir): the data section, so evaluation rebuilds the
#: training prompt and answer frame.
DATA_CARD_FILE = "laviplan_data.json"
#: Written next to saved weights (and in the run dir): the ids of the rows the weights trained on.
TRAIN_IDS_FILE = "train_ids.json"

__all__ = [
    "ModelSection",
    "LoraSection",
    "DataSection",
    "TrainSection",
    "RunSection",
    "prepare_run",
    "find_resume_checkpoint",
    "last_complete_checkpoint",
    "train_resumable",
    "freeze_parameters",
    "seed_everything",
    "JsonlMetricsCallback",
    "namespace_metrics",
    "build_dataset",
    "build_rows",
    "rows_to_dataset",
    "row_ids",
    "TRAIN_IDS_FILE",
    "ids_digest",
    "train_ids_record",
    "read_train_ids",
    "write_train_ids",
    "check_prompt_overlap",
    "register_data_builder",
    "DATA_BUILDERS",
    "peft_config_from",
    "trainer_args",
    "write_model_card",
    "save_final",
    "read_data_section",
    "is_main_process",
    "has_accelerator",
]


# ----------------------------------------------------------------------------- run dir, seed, resume


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch (``transformers.set_seed``)."""
    from transformers import set_seed

    set_seed(seed)


def prepare_run(command: str, cfg: Any) -> Path:
    """Create (rank 0) or find the run directory and share its path with every rank.

    :func:`laviplan.train.launch.prepare_run_dir` (rank 0 makes the folder and writes
    ``config.yaml``; every rank gets its path and checks it resolved the same config), plus, on
    rank 0, the ``data`` section next to it (``laviplan_data.json``: the prompt, for evaluating
    checkpoints of this run). On resume, metrics logged after the last complete checkpoint are
    dropped from ``metrics.jsonl``, since the resumed run logs those steps again.
    """
    run = prepare_run_dir(command, cfg)
    if is_main_process():
        data = getattr(cfg, "data", None)
        if isinstance(data, DataSection):
            write_json_atomic(run / DATA_CARD_FILE, data.model_dump(mode="json"))
        ckpt = last_complete_checkpoint(run) if cfg.resume else None
        if ckpt is not None:
            MetricsLogger.drop_after(run / "metrics.jsonl", int(ckpt.name.split("-")[1]))
    return run


_CKPT = re.compile(r"^checkpoint-(\d+)$")


def last_complete_checkpoint(run_dir: str | os.PathLike) -> Path | None:
    """The newest ``checkpoint-N`` folder that was fully written (has ``trainer_state.json``,
    which the Trainer writes last), so a run killed mid-save resumes from the previous one."""
    run = Path(run_dir)
    if not run.is_dir():
        return None
    found = []
    for p in run.iterdir():
        m = _CKPT.match(p.name)
        if m and p.is_dir() and (p / "trainer_state.json").is_file():
            found.append((int(m.group(1)), p))
    return max(found)[1] if found else None


def find_resume_checkpoint(run_dir: str | os.PathLike, resume: bool) -> Path | None:
    """The checkpoint to resume from, or None for a fresh run.

    ``resume=True`` without a complete checkpoint is a :class:`ConfigError`, never a silent
    restart from scratch.
    """
    if not resume:
        return None
    ckpt = last_complete_checkpoint(run_dir)
    if ckpt is None:
        raise ConfigError(f"resume requested but no checkpoint found in {run_dir}")
    return ckpt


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


def train_resumable(trainer, run_dir: str | os.PathLike, checkpoint: Path | None):
    """``trainer.train()``, resuming ``checkpoint`` when given.

    Ctrl-C (KeyboardInterrupt) propagates, after logging which complete checkpoint the run can
    continue from (``resume=true``). Checkpoints interrupted mid-save lack ``trainer_state.json``
    and are skipped by :func:`last_complete_checkpoint`, so the last complete one stays loadable.
    """
    try:
        return trainer.train(resume_from_checkpoint=str(checkpoint) if checkpoint else None)
    except KeyboardInterrupt:
        last = last_complete_checkpoint(run_dir)
        if last is None:
            logger.error("interrupted before the first checkpoint; nothing to resume in %s", run_dir)
        else:
            logger.error("interrupted; the last complete checkpoint is %s: continue with "
                         "output_dir=%s resume=true", last, run_dir)
        raise


# ----------------------------------------------------------------------------- metrics


_PREFIXES = ("train/", "eval/", "test/")


def namespace_metrics(logs: dict[str, Any]) -> dict[str, Any]:
    """Trainer log keys -> namespaced keys.

    >>> namespace_metrics({"loss": 1.0, "eval_loss": 2.0, "rewards/format/mean": 0.5, "epoch": 1})
    {'train/loss': 1.0, 'eval/loss': 2.0, 'train/rewards/format/mean': 0.5, 'epoch': 1}
    >>> namespace_metrics({"train_runtime": 4.1, "train_loss": 3.0})
    {'train/runtime': 4.1, 'train/loss_mean': 3.0}
    """
    out: dict[str, Any] = {}
    for key, value in logs.items():
        if key in ("epoch", "step"):
            out[key] = value
        elif key.startswith(_PREFIXES):
            out[key] = value
        elif key == "train_loss":  # the Trainer's run-average, not the last step's loss
            out["train/loss_mean"] = value
        elif key.startswith("train_"):
            out["train/" + key[6:]] = value
        elif key.startswith("eval_"):
            out["eval/" + key[5:]] = value
        elif key.startswith("test_"):
            out["test/" + key[5:]] = value
        else:
            out["train/" + key] = value
    return out


def _callback_base():
    from transformers import TrainerCallback

    return TrainerCallback


class JsonlMetricsCallback(_callback_base()):  # type: ignore[misc]
    """Write every Trainer log as a namespaced JSON line to ``path``, one line per step, rank 0 only.

    A second log at the same step (the Trainer's end-of-training summary: ``train/runtime``,
    ``train/loss_mean``, ...) is merged into that step's line instead of adding another, also
    when that line was written before a resume.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._logger: MetricsLogger | None = None
        self._previous: dict[str, Any] | None = None
        self.last: dict[str, Any] = {}

    def on_log(self, args, state, control, logs=None, **kwargs):
        if not state.is_world_process_zero or not logs:
            return
        if self._logger is None:
            self._logger = MetricsLogger(self.path)
            earlier = MetricsLogger.read(self.path) if self.path.is_file() else []
            self._previous = earlier[-1] if earlier else None
        record = {"step": state.global_step, **namespace_metrics(logs)}
        self.last.update(record)
        if self._previous is not None and self._previous["step"] == record["step"]:
            record = {**self._previous, **record}
            MetricsLogger.drop_after(self.path, record["step"] - 1)
        self._logger.log(record)
        self._previous = record


# ----------------------------------------------------------------------------- data


DATA_BUILDERS: dict[str, str] = {
    "roadwork": "laviplan.data.prompts:roadwork_rows",
    "advice_sip": "laviplan.data.advice:sip_rows",
    "advice_dag": "laviplan.data.advice:dag_rows",
}


def register_data_builder(name: str, target: str) -> None:
    """Register a row builder ``name -> 'package.module:function'``."""
    DATA_BUILDERS[name] = target


def _resolve_builder(name: str) -> Callable[..., list[dict[str, Any]]]:
    target = DATA_BUILDERS.get(name, name)
    module, sep, attr = target.partition(":")
    if not sep:
        module, _, attr = target.rpartition(".")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError, ValueError):
        raise ConfigError(
            f"data.builder: unknown builder '{name}' (known: {', '.join(sorted(DATA_BUILDERS))}, "
            "or 'package.module:function')"
        ) from None


def build_rows(data: DataSection, seed: int, with_completion: bool = True) -> list[dict[str, Any]]:
    """The ``data`` section -> trl rows (the builder's output, capped at ``data.max_samples``).

    Raises :class:`ConfigError` naming the file or filter when nothing is left.
    """
    builder = _resolve_builder(data.builder)
    rows = builder(data, seed if data.seed is None else data.seed, with_completion=with_completion)
    if not rows:
        raise ConfigError(f"data.builder '{data.builder}' returned 0 rows from {data.annotations}")
    if data.max_samples is not None:
        rows = rows[: data.max_samples]
    return rows


def row_ids(rows: list[dict[str, Any]]) -> list[str] | None:
    """The sample (or scene) each row comes from: its ``source_id`` if it has one, else its ``id``;
    None when a row has neither (then nothing can be checked for overlap)."""
    out = []
    for r in rows:
        v = r.get("source_id", r.get("id"))
        if v is None:
            return None
        out.append(str(v))
    return out


def rows_to_dataset(rows: list[dict[str, Any]]):
    """trl rows -> ``datasets.Dataset`` (images decode to PIL on access; ``source_id`` dropped)."""
    import datasets

    rows = [{k: v for k, v in r.items() if k != "source_id"} for r in rows]
    ds = datasets.Dataset.from_list(rows)
    if "images" in ds.column_names:
        ds = ds.cast_column("images", datasets.List(datasets.Image()))
    elif "image" in ds.column_names:
        ds = ds.cast_column("image", datasets.Image())
    return ds


def build_dataset(data: DataSection, seed: int, with_completion: bool = True):
    """The ``data`` section -> ``datasets.Dataset`` of trl rows (:func:`build_rows`,
    :func:`rows_to_dataset`)."""
    return rows_to_dataset(build_rows(data, seed, with_completion))


# ----------------------------------------------------------------------------- training-row record


def ids_digest(ids) -> str:
    """sha256 (hex) of the sorted, distinct ids joined by newlines: the set's fingerprint."""
    import hashlib

    return hashlib.sha256("\n".join(sorted(set(ids))).encode("utf-8")).hexdigest()


def train_ids_record(ids: list[str] | None, *, stage: str, data: DataSection,
                     init: dict[str, Any] | None = None, init_path: str | None = None) -> dict[str, Any]:
    """The ``train_ids.json`` content: ``ids`` (sorted, distinct) of this stage's rows united with
    what the starting model had trained on (``init``, its own record), their count and sha256.

    ``ids=None`` (rows without ids) gives ``ids: null``: nothing can be checked downstream."""
    stage_part = None if ids is None else {"n": len(set(ids)), "sha256": ids_digest(ids)}
    union: list[str] | None = None
    if ids is not None:
        inherited = set(init["ids"]) if init and init.get("ids") is not None else set()
        union = sorted(set(ids) | inherited)
    return {
        "n": None if union is None else len(union),
        "sha256": None if union is None else ids_digest(union),
        "stage": stage,
        "this_stage": {**(stage_part or {"n": None, "sha256": None}), "builder": data.builder,
                       "split": data.split, "protocol": data.protocol, "sft_fraction": data.sft_fraction},
        "init": None if not init else {"path": init_path, "n": init.get("n"), "sha256": init.get("sha256")},
        "ids": union,
    }


def read_train_ids(model_dir: str | os.PathLike) -> dict[str, Any] | None:
    """The ``train_ids.json`` record of a saved model (in the folder, or for a ``checkpoint-N``
    folder in its run directory); None when there is none (e.g. a hub model)."""
    for p in (Path(model_dir) / TRAIN_IDS_FILE, Path(model_dir).parent / TRAIN_IDS_FILE):
        if p.is_file():
            try:
                record = json.loads(p.read_text())
            except json.JSONDecodeError as exc:
                raise ConfigError(f"{p}: invalid JSON ({exc.msg})") from None
            if not isinstance(record, dict) or "ids" not in record:
                raise ConfigError(f"{p}: not a training-row record (no 'ids')")
            return record
    return None


def write_train_ids(folder: str | os.PathLike, record: dict[str, Any]) -> Path:
    """``folder/train_ids.json`` (atomic)."""
    return write_json_atomic(Path(folder) / TRAIN_IDS_FILE, record)


def check_prompt_overlap(ids: list[str] | None, model_dir: str, allow: bool) -> dict[str, Any]:
    """Refuse (ConfigError, exit 2 on the CLI) prompt rows the model in ``model_dir`` trained on.

    Returns ``{"checked", "overlap", "n", "init"}``; with ``allow`` an overlap is only a warning.
    Nothing to compare (no record, or rows without ids) is a warning, not an error.
    """
    record = read_train_ids(model_dir)
    if record is None or record.get("ids") is None or ids is None:
        why = "rows have no 'id'" if ids is None else f"{model_dir} has no {TRAIN_IDS_FILE} with ids"
        logger.warning("prompt overlap with the starting model not checked: %s", why)
        return {"checked": False, "overlap": None, "n": None if ids is None else len(ids), "init": record}
    trained = set(record["ids"])
    prompts = set(ids)
    both = sorted(prompts & trained)
    out = {"checked": True, "overlap": len(both), "n": len(prompts), "init": record}
    if both:
        msg = (f"{len(both)} of the {len(prompts)} prompt rows are rows the model in model.name_or_path={model_dir} "
               f"trained on ({TRAIN_IDS_FILE}: {len(trained)} ids), e.g. {', '.join(both[:3])}")
        if not allow:
            raise ConfigError(
                f"data: {msg}; train on disjoint rows (laviplan: SFT with data.split=sft, RFT with data.split=rft "
                "on the same files and data.sft_fraction; advisor: scene_split sip / dag), or set "
                "data.allow_overlap=true"
            )
        logger.warning("data.allow_overlap=true: %s", msg)
    return out


# ----------------------------------------------------------------------------- trainer pieces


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
                 **extra: Any):
    """Build a trl config (``SFTConfig``/``GRPOConfig``) with the fields every stage shares.

    Version differences (``activation_checkpointing`` from transformers 5.23) are handled here
    and nowhere else.
    """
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
        kwargs["gradient_checkpointing_kwargs"] = {"use_reentrant": False}
    if "warmup_ratio" not in names:
        kwargs.pop("warmup_ratio")
    kwargs.update(extra)
    unknown = sorted(k for k in kwargs if k not in names)
    if unknown:
        raise ConfigError(f"{config_cls.__name__} has no field(s) {unknown} in this trl version")
    return config_cls(**kwargs)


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




def read_data_section(model_dir: str | os.PathLike) -> DataSection | None:
    """The ``data`` section a saved model was trained with (its prompt config), if recorded in
    the folder or, for a ``checkpoint-N`` folder, in its run directory."""
    for p in (Path(model_dir) / DATA_CARD_FILE, Path(model_dir).parent / DATA_CARD_FILE):
        if p.is_file():
            return DataSection.model_validate(json.loads(p.read_text()))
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


def write_metrics(run_dir: Path, metrics: dict[str, Any]) -> None:
    """``metrics.json`` and the training curves of ``metrics.jsonl`` (``curves.png``), on rank 0."""
    if is_main_process():
        from laviplan.viz.plots import write_run_curves

        write_json_atomic(run_dir / "metrics.json", metrics)
        write_run_curves(run_dir)
