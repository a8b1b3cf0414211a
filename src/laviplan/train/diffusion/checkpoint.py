"""Checkpoints of the diffusion loops: ``<run>/checkpoints/checkpoint-<step>/`` written atomically
(model folder, AdamW state as safetensors, step and the loop's own state as JSON: no pickles),
the newest complete one, and resume from it (metrics logged after it are dropped, so a killed run
continues exactly as the uninterrupted one would). Also :func:`resolve_model_dir`, the model
folder of a run folder.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import torch

from laviplan.config import ConfigError, MetricsLogger
from laviplan.models.diffusion import DiffusionPlanner

log = logging.getLogger(__name__)


def resolve_model_dir(path: str | os.PathLike) -> Path:
    """A ``save_pretrained`` folder: ``path`` itself, or ``path/model`` for a run folder."""
    p = Path(path)
    if (p / "config.json").is_file():
        return p
    if (p / "model" / "config.json").is_file():
        return p / "model"
    raise ConfigError(f"'{p}' is neither a diffusion planner folder (config.json) nor a run folder with model/")


def _optimizer_to_safetensors(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    sd = opt.state_dict()
    tensors, scalars = {}, {}
    for idx, state in sd["state"].items():
        for key, val in state.items():
            if torch.is_tensor(val):
                tensors[f"{idx}.{key}"] = val.detach().cpu().contiguous()
            else:
                scalars[f"{idx}.{key}"] = val
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def _optimizer_from_safetensors(tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> dict[str, Any]:
    state: dict[int, dict[str, Any]] = {}
    for name, val in list(tensors.items()) + list(meta["scalars"].items()):
        idx, _, key = name.partition(".")
        state.setdefault(int(idx), {})[key] = val
    return {"state": state, "param_groups": meta["param_groups"]}


def save_checkpoint(run_dir: Path, step: int, model: DiffusionPlanner, opt: torch.optim.Optimizer, keep: int,
                    state: dict[str, Any] | None = None) -> Path:
    """``<run>/checkpoints/checkpoint-<step>/``: model folder, AdamW state (safetensors), step and the
    loop's own ``state`` (JSON: early stopping, the trust region's lr scale). Atomic."""
    from safetensors.torch import save_file

    root = Path(run_dir) / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"checkpoint-{step}"
    tmp = Path(tempfile.mkdtemp(prefix=f".checkpoint-{step}.", dir=root))
    try:
        model.save_pretrained(tmp / "model")
        tensors, meta = _optimizer_to_safetensors(opt)
        save_file(tensors, str(tmp / "optimizer.safetensors"))
        (tmp / "optimizer.json").write_text(json.dumps(meta), encoding="utf-8")
        (tmp / "trainer_state.json").write_text(json.dumps({**(state or {}), "step": step}), encoding="utf-8")
        shutil.rmtree(final, ignore_errors=True)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    for old in sorted(root.glob("checkpoint-*"), key=lambda p: int(p.name.split("-")[1]))[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def latest_checkpoint(run_dir: Path) -> Path | None:
    root = Path(run_dir) / "checkpoints"
    done = [p for p in root.glob("checkpoint-*") if (p / "trainer_state.json").is_file()] if root.exists() else []
    return max(done, key=lambda p: int(p.name.split("-")[1])) if done else None


def load_checkpoint(ckpt: Path, model: DiffusionPlanner, opt: torch.optim.Optimizer) -> int:
    """Restore model weights and optimizer state in place; returns the step to continue from
    (the loop's own state: :func:`checkpoint_state`)."""
    from safetensors.torch import load_file

    loaded = DiffusionPlanner.from_pretrained(ckpt / "model")
    model.load_state_dict(loaded.state_dict())
    meta = json.loads((ckpt / "optimizer.json").read_text(encoding="utf-8"))
    opt.load_state_dict(_optimizer_from_safetensors(load_file(str(ckpt / "optimizer.safetensors")), meta))
    return int(checkpoint_state(ckpt)["step"])


def checkpoint_state(ckpt: Path) -> dict[str, Any]:
    """``trainer_state.json`` of a checkpoint: ``step`` and the state the loop saved with it."""
    return json.loads((Path(ckpt) / "trainer_state.json").read_text(encoding="utf-8"))


def _resume(accelerator, run_dir: Path, model, opt) -> tuple[int, dict[str, Any]]:
    """Load the newest complete checkpoint of ``run_dir`` into ``model``/``opt``: its step (0 for
    a fresh run) and the loop state saved with it.

    Rank 0 picks the checkpoint and every rank loads that same one. Metrics logged after it (by a
    run killed later) are dropped from ``metrics.jsonl`` (and ``track.jsonl``): the resumed run
    logs those steps again.
    """
    from accelerate.utils import broadcast_object_list

    found = latest_checkpoint(run_dir)
    holder = [str(found) if found is not None else None]
    if accelerator.num_processes > 1:
        broadcast_object_list(holder, from_process=0)
    start = 0 if holder[0] is None else load_checkpoint(Path(holder[0]), model, opt)
    if accelerator.is_main_process:  # a fresh start (step 0) keeps nothing
        for name in ("metrics.jsonl", "track.jsonl"):
            MetricsLogger.drop_after(Path(run_dir) / name, start if start else -1)
    if start:
        log.info("resumed from %s (step %d)", holder[0], start)
    return start, (checkpoint_state(Path(holder[0])) if start else {})
