"""What both training loops of the diffusion head share: the accelerator, every rank's view of a
step (its generators, its slice of the global draw, the mean over the ranks), the lr warm-up and
cosine factor, the progress bar, and the CLI path's scene splits, run folder and ``latest`` link.

Determinism: the batch indices and the noise of step ``s`` come from :func:`_step_rng`, generators
seeded by ``(seed, s)``, the same on every rank; each rank keeps its rows (:func:`_rank_rows`) and
the logged metrics are averaged over the ranks (:func:`_mean_over_ranks`).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import torch

from laviplan.config import dump_config
from laviplan.models.diffusion_inputs import EXPERT_ADVICE, SceneTensors

log = logging.getLogger(__name__)


def _step_rng(seed: int, step: int, salt: int = 0) -> tuple[np.random.Generator, torch.Generator]:
    """Generators for one step, a pure function of (seed, step): the basis of exact resume."""
    rng = np.random.default_rng([seed, step, salt])
    gen = torch.Generator().manual_seed(int(rng.integers(0, 2**62)))
    return rng, gen


def _lr_factor(step: int, warmup: int, total: int, cosine: bool) -> float:
    if warmup and step < warmup:
        return (step + 1) / warmup
    if not cosine:
        return 1.0
    progress = (step - warmup) / max(1, total - warmup)
    return 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


def _start_run(command: str, cfg) -> Path:
    """Rank 0 makes the run folder and writes ``config.yaml``; every rank gets its path."""
    from laviplan.train.launch import is_main_process, prepare_run_dir

    run_dir = prepare_run_dir(command, cfg)
    if is_main_process():
        log.info("run folder %s\n%s", run_dir, dump_config(cfg))
    return run_dir


def _accelerator(mixed_precision: str):
    """An ``accelerate.Accelerator``; without a GPU it runs on the CPU (gloo DDP under a launch)."""
    from accelerate import Accelerator

    from laviplan.train.launch import has_accelerator

    return Accelerator(mixed_precision=mixed_precision, cpu=not has_accelerator())


def _mean_over_ranks(accelerator, values: dict[str, float]) -> dict[str, float]:
    """Each value averaged over the processes (every rank holds the same number of samples, so
    the mean of the per-rank means is the mean over the global batch). Keys are sorted, so every
    rank reduces them in the same order."""
    if accelerator.num_processes == 1 or not values:
        return dict(values)
    keys = sorted(values)
    local = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64, device=accelerator.device)
    return dict(zip(keys, accelerator.reduce(local, reduction="mean").tolist()))


def _rank_rows(accelerator, per_rank: int) -> slice:
    """This rank's rows of a global draw of ``per_rank x num_processes`` items."""
    return slice(accelerator.process_index * per_rank, (accelerator.process_index + 1) * per_rank)


def _progress(total: int, initial: int, desc: str, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, desc=desc, disable=not enabled, dynamic_ncols=True, leave=False)


def _load_split(data_cfg, split: str | None, key: str, raster_size: int, limit: int | None = None):
    from laviplan.models.diffusion_inputs import load_scenes

    if split is None:
        return [], None
    scenes = load_scenes(data_cfg.scenes, split=split, key=key)
    if limit is not None:
        scenes = scenes[:limit]
    # Training and validation rows: the expert's primitive is their label (the advice to follow).
    return scenes, (SceneTensors.from_scenes(scenes, raster_size, advice=EXPERT_ADVICE) if scenes else None)


def _link_latest(run_dir: Path, command: str, cfg) -> None:
    """Rank 0: ``<output_root>/<command>/<name>/latest`` -> this completed run (default layout only)."""
    from laviplan.config import link_latest
    from laviplan.train.launch import is_main_process

    if is_main_process():
        link_latest(run_dir, command, cfg.name, cfg.output_dir, cfg.output_root)
