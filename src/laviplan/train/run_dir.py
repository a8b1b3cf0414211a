"""A training run's folder from start to finish, for the trl-based stages (``sft``, ``rft``).

* :func:`prepare_run`: the run directory on rank 0 only, shared with the other ranks (over
  :func:`laviplan.train.launch.prepare_run_dir`), the resolved config written next to it;
* :func:`seed_everything`: one seed for everything;
* checkpoints and resume: :func:`last_complete_checkpoint`, :func:`find_resume_checkpoint` (a
  resume request without a checkpoint is refused), :func:`train_resumable` (Ctrl-C says where to
  continue from);
* metrics: :class:`JsonlMetricsCallback` writes namespaced metrics (``train/loss``,
  ``train/rewards/format/mean``) to ``metrics.jsonl``, one line per step, rank 0 only;
  :func:`write_metrics` writes ``metrics.json`` and the curves at the end.
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path
from typing import Any

from laviplan.config import ConfigError, MetricsLogger, write_json_atomic
from laviplan.train.launch import is_main_process, prepare_run_dir
from laviplan.train.sections import DataSection

logger = logging.getLogger(__name__)

#: Written next to saved weights (and in the run dir): the data section, so evaluation rebuilds the
#: training prompt and answer frame.
DATA_CARD_FILE = "laviplan_data.json"

__all__ = [
    "DATA_CARD_FILE",
    "prepare_run",
    "seed_everything",
    "last_complete_checkpoint",
    "find_resume_checkpoint",
    "train_resumable",
    "namespace_metrics",
    "JsonlMetricsCallback",
    "write_metrics",
]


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


def write_metrics(run_dir: Path, metrics: dict[str, Any]) -> None:
    """``metrics.json`` and the training curves of ``metrics.jsonl`` (``curves.png``), on rank 0."""
    if is_main_process():
        from laviplan.viz.plots import write_run_curves

        write_json_atomic(run_dir / "metrics.json", metrics)
        write_run_curves(run_dir)
