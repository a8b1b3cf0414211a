"""Epsilon-MSE pretraining of the diffusion trajectory head on expert trajectories
(:func:`epsilon_mse_pretrain`), its fixed-noise val loss (:func:`eval_eps_mse`), early stopping
at the val plateau (:class:`EarlyStopping`) and the CLI entry point
(:func:`run_diffusion_pretrain`).
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from laviplan.config import ConfigError, MetricsLogger, write_json_atomic
from laviplan.models.diffusion import NO_ADVICE, DiffusionPlanner
from laviplan.models.diffusion_inputs import SceneTensors
from laviplan.threads import with_run_threads
from laviplan.train.diffusion.checkpoint import _resume, save_checkpoint
from laviplan.train.diffusion.loop import (
    _accelerator,
    _link_latest,
    _load_split,
    _lr_factor,
    _mean_over_ranks,
    _progress,
    _rank_rows,
    _start_run,
    _step_rng,
)
from laviplan.train.diffusion_config import DiffusionPretrainConfig
from laviplan.viz.plots import write_run_curves

log = logging.getLogger(__name__)


@torch.no_grad()
def eval_eps_mse(model: DiffusionPlanner, data: SceneTensors, seed: int, batch_size: int = 256, repeats: int = 1) -> float:
    """Epsilon-MSE on ``data`` with fixed noise (comparable across steps): ``repeats`` draws of a
    timestep and noise per trajectory."""
    was = model.training
    model.eval()
    gen = torch.Generator().manual_seed(seed)
    total, n = 0.0, 0
    device = next(model.parameters()).device
    rows = np.arange(len(data) * repeats) % max(len(data), 1)
    for start in range(0, len(rows), batch_size):
        idx = rows[start : start + batch_size]
        loss, _ = model(data.batch(idx, device), generator=gen)
        total += float(loss) * len(idx)
        n += len(idx)
    model.train(was)
    return total / max(n, 1)


class EarlyStopping:
    """Patience on a loss: ``update(step, loss)`` is True when the run should stop.

    A loss counts as an improvement when it is below ``best * (1 - min_improvement)``; after
    ``patience`` evaluations without one, the loss has reached its plateau. With ``max_decays``
    > 0 the first ``max_decays`` plateaus do not stop the run: each one counts a decay (the caller
    multiplies its lr by a factor per decay) and patience starts again; the plateau after the last
    decay stops it.

    >>> es = EarlyStopping(patience=2, min_improvement=0.1)
    >>> [es.update(s, x) for s, x in [(1, 1.0), (2, 0.85), (3, 0.84), (4, 0.80)]], es.best_step
    ([False, False, False, True], 2)
    >>> es = EarlyStopping(patience=1, min_improvement=0.1, max_decays=1)
    >>> [es.update(s, x) for s, x in [(1, 1.0), (2, 0.95), (3, 0.5), (4, 0.49)]], es.decays, es.best_step
    ([False, False, False, True], 1, 3)
    """

    def __init__(self, patience: int | None, min_improvement: float, state: dict[str, Any] | None = None,
                 max_decays: int = 0):
        self.patience, self.min_improvement, self.max_decays = patience, min_improvement, max_decays
        state = state or {}
        self.best = float(state.get("best_loss", math.inf))
        self.best_step = int(state.get("best_step", 0))
        self.bad = int(state.get("bad_evals", 0))
        self.decays = int(state.get("lr_decays", 0))

    def update(self, step: int, loss: float) -> bool:
        if loss < self.best * (1 - self.min_improvement) or not math.isfinite(self.best):
            self.best, self.best_step, self.bad = loss, step, 0
        else:
            self.bad += 1
            if self.plateau and self.decays < self.max_decays:
                self.decays, self.bad = self.decays + 1, 0
        return self.plateau

    @property
    def plateau(self) -> bool:
        """True once ``patience`` evaluations in a row brought no improvement (after the last decay)."""
        return self.patience is not None and self.bad >= self.patience

    def state(self) -> dict[str, Any]:
        return {"best_loss": self.best, "best_step": self.best_step, "bad_evals": self.bad, "lr_decays": self.decays}


def epsilon_mse_pretrain(
    cfg: DiffusionPretrainConfig, train: SceneTensors, val: SceneTensors | None, run_dir: Path
) -> dict[str, Any]:
    """Epsilon-MSE pretraining on ``train`` (expert trajectories, expert primitive as advice).

    Data parallel: ``train.batch_size`` is per process. At each step every rank draws the same
    global batch of ``batch_size x processes`` scenes, advice-dropout flags, timesteps and noise
    from ``_step_rng(seed, step)`` and trains on its slice (rank r: rows ``r*b .. (r+1)*b``).
    DDP averages the gradients, so W processes x batch b take the same step as 1 process x batch
    W*b from the same seed: the same logged losses and the same parameters up to float rounding
    (tested: 2 CPU processes vs 1). Logged losses are averaged over the ranks; rank 0 alone
    evaluates, logs and writes checkpoints.

    Early stopping (``train.patience``): the val loss (``eval_repeats`` fixed noise draws per val
    trajectory) is compared at every evaluation; the best step's head is kept in ``<run>/best``
    and becomes ``<run>/model`` when the run stops, at its plateau or after ``train.steps``.
    ``metrics.json`` records ``best_step``, ``best_val_loss``, ``stopped_step`` and ``plateau``
    (whether patience ran out, i.e. the loss stopped improving, rather than the step budget).
    ``train.lr_schedule='plateau'`` holds the lr after warm-up and multiplies it by ``lr_decay`` at
    each of the first ``max_decays`` plateaus (``lr_decays`` in ``metrics.json``): the run stops at
    a plateau reached with an annealed lr, not at one of a still-high lr or at the cosine's end.
    """
    t = cfg.train
    accelerator = _accelerator(t.mixed_precision)
    torch.manual_seed(cfg.seed)
    model = DiffusionPlanner(cfg.model)
    model.traj_norm.fit(train.trajectory)
    model.ego_norm.fit(train.ego)
    opt = torch.optim.AdamW(model.parameters(), lr=t.lr, weight_decay=t.weight_decay)
    start, state = _resume(accelerator, run_dir, model, opt)
    model, opt = accelerator.prepare(model, opt)
    core: DiffusionPlanner = accelerator.unwrap_model(model)
    main = accelerator.is_main_process
    metrics = MetricsLogger(run_dir / "metrics.jsonl", enabled=main)
    bar = _progress(t.steps, start, "diffusion pretrain", main)
    world_batch = t.batch_size * accelerator.num_processes
    mine = _rank_rows(accelerator, t.batch_size)
    stopper = EarlyStopping(t.patience, t.min_improvement, state,
                            max_decays=t.max_decays if t.lr_schedule == "plateau" else 0)
    has_val = val is not None and len(val) > 0
    result: dict[str, Any] = {}
    model.train()
    t0, window = time.perf_counter(), []
    done = start
    for step in range(start, t.steps if not stopper.plateau else start):  # a resumed stopped run stays stopped
        rng, gen = _step_rng(cfg.seed, step)
        idx = rng.choice(len(train), size=world_batch, replace=len(train) < world_batch)
        for g in opt.param_groups:
            g["lr"] = t.lr * _lr_factor(step, t.warmup_steps, t.steps, cosine=t.lr_schedule == "cosine") * (
                t.lr_decay**stopper.decays)
        batch = train.batch(idx[mine], accelerator.device)
        if t.advice_dropout > 0:
            drop = torch.from_numpy(rng.random(world_batch)[mine] < t.advice_dropout).to(accelerator.device)
            batch["advice"] = torch.where(drop, torch.full_like(batch["advice"], NO_ADVICE), batch["advice"])
        steps_t, noise = core.training_noise(world_batch, gen)
        batch["t"], batch["noise"] = steps_t[mine], noise[mine]
        loss, info = model(batch)
        accelerator.backward(loss)
        grad_norm = accelerator.clip_grad_norm_(model.parameters(), t.grad_clip)
        opt.step()
        opt.zero_grad(set_to_none=True)
        window.append(info["loss"])
        done = step + 1
        bar.update(1)
        bar.set_postfix(loss=f"{info['loss']:.4f}")
        rec: dict[str, Any] = {}
        if done % t.log_every == 0 or done == t.steps:
            mean_loss = _mean_over_ranks(accelerator, {"loss": float(np.mean(window))})["loss"]
            rec.update({"train/loss": mean_loss, "train/grad_norm": float(grad_norm),
                        "train/lr": opt.param_groups[0]["lr"], "time_s": round(time.perf_counter() - t0, 2)})
            result["train/loss"] = mean_loss
            window = []
        stop = False
        if has_val and (done % t.eval_every == 0 or done == t.steps):
            # every rank evaluates (the same numbers), so every rank takes the same stop decision
            rec["eval/loss"] = result["eval/loss"] = eval_eps_mse(core, val, cfg.seed, repeats=t.eval_repeats)
            decays = stopper.decays
            stop = stopper.update(done, rec["eval/loss"])
            if stopper.decays > decays:
                log.info("val loss plateau at step %d: lr x%g (decay %d of %d)", done, t.lr_decay, stopper.decays,
                         t.max_decays)
            if main and stopper.best_step == done and t.patience is not None:
                core.save_pretrained(run_dir / "best")
        if main and rec:  # one line per step
            metrics.log({"step": done, **rec})
        if main and (done % t.save_every == 0 or done == t.steps or stop):
            save_checkpoint(run_dir, done, core, opt, t.keep_checkpoints, stopper.state())
        if stop:
            log.info("val loss plateau: no %.0f%% gain in %d evaluations; best step %d (%.4f)",
                     100 * t.min_improvement, t.patience, stopper.best_step, stopper.best)
            break
    bar.close()
    if main:
        keep_best = t.patience is not None and (run_dir / "best").is_dir()
        (DiffusionPlanner.from_pretrained(run_dir / "best") if keep_best else core).save_pretrained(run_dir / "model")
        if has_val:
            result.update(best_step=stopper.best_step, best_val_loss=stopper.best)
        result.update(steps=t.steps, stopped_step=done, plateau=stopper.plateau, lr_schedule=t.lr_schedule,
                      lr_decays=stopper.decays, model_dir=str(run_dir / "model"))
        write_json_atomic(run_dir / "metrics.json", result)
        write_run_curves(run_dir)
    accelerator.wait_for_everyone()  # no rank returns before the final model is on disk
    return result


@with_run_threads
def run_diffusion_pretrain(cfg: DiffusionPretrainConfig) -> dict[str, Any]:
    """``laviplan diffusion pretrain``: launch check -> scenes -> run folder -> :func:`epsilon_mse_pretrain`."""
    from laviplan.train.launch import check_launch

    check_launch(sharded=False)
    _, train = _load_split(cfg.data, cfg.data.train_split, "data.train_split", cfg.model.raster_size, cfg.data.max_scenes)
    if train is None:
        raise ConfigError(f"data.train_split: no scenes with split '{cfg.data.train_split}' in {cfg.data.scenes}")
    _, val = _load_split(cfg.data, cfg.data.val_split, "data.val_split", cfg.model.raster_size)
    run_dir = _start_run("diffusion-pretrain", cfg)
    log.info("pretraining on %d scenes (%d val)", len(train), len(val) if val is not None else 0)
    result = epsilon_mse_pretrain(cfg, train, val, run_dir)
    result["run_dir"] = str(run_dir)
    _link_latest(run_dir, "diffusion-pretrain", cfg)
    return result
