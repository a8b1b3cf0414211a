"""GRPO of the diffusion trajectory head over its denoising chains.

GRPO (:func:`diffusion_grpo`, in the style of DDPO / DPPO / ReCogDrive's DiffGRPO): per step,
``scenes_per_step`` scenes x ``G`` stochastic DDIM chains (eta > 0) from the policy; rewards on
the final x0; advantages ``(r - mean) / (std + eps)`` within each scene's group; a PPO-clip (or
REINFORCE) loss per denoising step on the Gaussian step log-probs, plus the exact per-step KL to
the frozen reference
``|mu_theta - mu_ref|^2 / (2 sigma^2)`` and an optional behaviour-cloning epsilon-MSE on expert
trajectories (RL of diffusion planners games progress otherwise), with pretraining's advice
dropout (``train.bc_advice_dropout``). The rewards score exactly the trajectory a chain ends
in: with ``sampler.stochastic_last_step`` (the default of this config and of the DwA recipes) its
last denoising step is a policy step like the others, sampled with ``sigma_min``; without it (the
PDMS recipes) that step is the model's deterministic predicted x0 (see
:mod:`laviplan.models.diffusion`), which the policy gradient and the KL do not reach. A NaN
/ inf trajectory scores every component's floor and is counted
(``train/nonfinite``), never raises. ``train.policy_gradient: false`` is the equal-budget control
(``reference_same_steps``): the same number of updates and BC batches from the same reference,
without the policy-gradient and KL terms, so a GRPO gain can be told apart from the extra
supervised training it gets. The BC batch, timesteps, noise and advice dropout of a step come from
their own generator (salt 1), apart from the chains' noise, so both arms draw them identically;
with ``train.lr_replay`` the control takes the GRPO arm's per-step lr (``lr.json``), trust region
included, so the two follow one lr schedule.

Also here: the group advantages (total, per component, truncated against the log), the lr replay
file of a GRPO run (``lr.json``) and the CLI entry point (:func:`run_diffusion_rft`).
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from laviplan.config import ConfigError, MetricsLogger, write_json_atomic
from laviplan.models.diffusion import NO_ADVICE, DiffusionPlanner
from laviplan.models.diffusion_inputs import SceneTensors
from laviplan.rewards.diffusion import RewardFn, SceneRewarder
from laviplan.threads import with_run_threads
from laviplan.train.diffusion.checkpoint import _resume, resolve_model_dir, save_checkpoint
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
from laviplan.train.diffusion.tracking import FixedSceneTracker, evaluate_rewards, track_trend
from laviplan.train.diffusion_config import DiffusionRFTConfig
from laviplan.train.monitoring import report_reward_health
from laviplan.viz.plots import write_run_curves

#: The per-step lr of a GRPO run, written at its end (``{"lr": [lr of step 0, 1, ...]}``).
LR_FILE = "lr.json"


def read_lr_replay(path: str | os.PathLike, steps: int) -> list[float]:
    """The first ``steps`` per-step lrs of a GRPO run folder (its ``lr.json``) or of that file,
    for ``train.lr_replay``; a missing, truncated or short file is a ConfigError naming it."""
    f = _replay_file(path)
    if not f.is_file():
        raise ConfigError(f"train.lr_replay: {f} not found (a finished GRPO run folder writes {LR_FILE})")
    try:
        lrs = json.loads(f.read_text())["lr"]
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ConfigError(f"train.lr_replay: {f} is not an lr file ({exc})") from exc
    if len(lrs) < steps or not all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in lrs):
        raise ConfigError(f"train.lr_replay: {f} holds {len(lrs)} finite positive lrs, train.steps needs {steps}")
    return [float(v) for v in lrs[:steps]]


def _replay_file(path: str | os.PathLike) -> Path:
    """``train.lr_replay``'s file: a run folder's ``lr.json``, or the file itself."""
    p = Path(path)
    return p / LR_FILE if p.is_dir() else p


def read_bc_weight_replay(path: str | os.PathLike, steps: int, scenes: int) -> list[list[float]]:
    """The first ``steps`` per-scene BC weights (``scenes`` a step, every process's) that a GRPO run
    with ``train.bc_weight_beaten`` wrote to its ``lr.json``: what the control arm replays. A file
    without them, or with too few or bad ones, is a ConfigError naming it."""
    f = _replay_file(path)
    try:
        rows = json.loads(f.read_text())["bc_weights"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ConfigError(f"train.lr_replay: {f} holds no per-scene BC weights (the GRPO arm needs "
                          f"train.bc_weight_beaten too; {exc!r})") from None
    ok = len(rows) >= steps and all(
        isinstance(r, list) and len(r) == scenes and all(isinstance(v, (int, float)) and 0 <= v <= 1 for v in r)
        for r in rows[:steps])
    if not ok:
        raise ConfigError(f"train.lr_replay: {f} holds {len(rows)} steps of BC weights; train.steps needs {steps} "
                          f"steps of {scenes} weights in [0, 1]")
    return [[float(v) for v in r] for r in rows[:steps]]


def group_advantages(rewards: np.ndarray, eps: float = 1e-4) -> np.ndarray:
    """``(r - mean) / (std + eps)`` within each group; ``rewards`` is (B, G) -> (B, G).

    >>> group_advantages(np.array([[1.0, 0.0], [2.0, 2.0]]), eps=0.0).tolist()
    [[1.0, -1.0], [0.0, 0.0]]
    """
    r = np.asarray(rewards, dtype=np.float64)
    std = r.std(axis=1, keepdims=True)
    centred = r - r.mean(axis=1, keepdims=True)
    return np.divide(centred, std + eps, out=np.zeros_like(r), where=std > 0)


def component_advantages(comps: dict[str, np.ndarray], weights: dict[str, float], eps: float = 1e-4) -> np.ndarray:
    """``sum_k w_k * group_advantages(comps[k])`` over the weighted components (B, G) -> (B, G): each
    reward term normalised within each group before weighting. A term constant in a group adds 0.

    >>> comps = {"align": np.array([[1.0, 0.0]]), "pdms": np.array([[0.5, 0.7]])}
    >>> component_advantages(comps, {"align": 1.0, "pdms": 2.0}, eps=0.0).tolist()
    [[-1.0, 1.0]]
    """
    out = None
    for name, w in weights.items():
        if w == 0 or name not in comps:
            continue
        a = w * group_advantages(comps[name], eps)
        out = a if out is None else out + a
    if out is None:
        raise ValueError("per-component advantages need at least one weighted reward component")
    return out


def truncated_advantages(rewards: np.ndarray, log_rewards: np.ndarray, failed: np.ndarray,
                         eps: float = 1e-4) -> np.ndarray:
    """Reference-truncated advantages (DiffusionDriveV2, hustvl/DiffusionDriveV2,
    ``diffusiondrivev2_model_rl.py``): the group advantage of :func:`group_advantages`, kept only
    where it is positive *and* the sample scores at least the logged trajectory of its scene
    (``log_rewards``, (B,)); 0 elsewhere; -1 for a sample that failed outright (``failed``: a
    collision, or off the drivable area), whatever its group.

    >>> r = np.array([[1.0, 0.0, 2.0], [3.0, 3.0, 3.0]])
    >>> truncated_advantages(r, np.array([1.5, 0.0]), np.array([[False, True, False], [False] * 3]), eps=0.0).round(4).tolist()
    [[0.0, -1.0, 1.2247], [0.0, 0.0, 0.0]]
    """
    r = np.asarray(rewards, dtype=np.float64)
    a = group_advantages(r, eps)
    keep = (a > 0) & (r >= np.asarray(log_rewards, dtype=np.float64)[:, None])
    return np.where(np.asarray(failed, bool), -1.0, np.where(keep, a, 0.0))


def varying_groups(rewards: np.ndarray) -> np.ndarray:
    """(B,) True where a group's rewards vary: a group whose samples all score alike carries no
    policy-gradient signal (DAPO's dynamic sampling drops it, so it does not dilute the mean).

    >>> varying_groups(np.array([[1.0, 1.0], [0.0, 1.0]])).tolist()
    [False, True]
    """
    r = np.asarray(rewards, dtype=np.float64)
    return r.max(axis=1) > r.min(axis=1)


class GRPOObjective(torch.nn.Module):
    """The policy's whole GRPO forward as one module call: the step log-probs of the stored chains
    and, with ``bc_batch``, the behaviour-cloning epsilon-MSE on expert trajectories.

    DDP prepares its gradient reducer at every forward of the wrapped module for the one backward
    that follows. A second forward through the wrapper (the BC term) before the single backward
    is outside that contract: with every parameter used in both passes and the default
    ``find_unused_parameters=False`` it happens to average correctly (checked on torch 2.13,
    gloo), but with ``find_unused_parameters=True`` and a parameter unused in one pass it raises
    "Expected to mark a variable ready only once". Both terms therefore run inside this one
    forward and the summed loss gets one backward: the simplest pattern DDP supports as
    documented. ``accelerator.no_sync`` does not apply (this step's gradients must be reduced),
    and ``find_unused_parameters`` would only add a graph traversal per step.
    """

    def __init__(self, planner: DiffusionPlanner):
        super().__init__()
        self.planner = planner

    def forward(self, cond, chain, timesteps, eta, sampler, bc_batch=None):
        logp = means = sig = None
        if chain is not None:  # None: the equal-budget control (BC only, no chains)
            logp, means, sig = self.planner(cond, chain=chain, timesteps=timesteps, eta=eta, sampler=sampler)
        bc = self.planner(bc_batch)[0] if bc_batch is not None else None
        return logp, means, sig, bc


def _policy_terms(t, logp, old_logp, adv, means, ref_means, sig, step_w,
                  chain_keep: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(policy-gradient loss, KL to the reference, ratio)`` of one update, weighted over steps;
    with ``chain_keep`` (0/1 per chain) the policy-gradient loss is the mean over the kept chains
    (the KL stays over every chain)."""
    ratio = torch.exp(logp - old_logp)
    a = adv[:, None]
    if t.loss == "ppo":
        pg = torch.maximum(-a * ratio, -a * ratio.clamp(1 - t.clip_range, 1 + t.clip_range))
    else:
        pg = -a * logp
    kl = (DiffusionPlanner.step_kl(means, ref_means, sig) * step_w).sum(1).mean()
    per_chain = (pg * step_w).sum(1)
    if chain_keep is None:
        return per_chain.mean(), kl, ratio
    return (per_chain * chain_keep).sum() / chain_keep.sum().clamp(min=1.0), kl, ratio


def _step_advantages(t, rewards: np.ndarray, comps: dict[str, np.ndarray], component_weights: dict[str, float] | None,
                     log_scorer: Callable | None, idx: np.ndarray) -> tuple[np.ndarray, dict[str, float], np.ndarray | None]:
    """The (B, G) advantages of one step under ``train.advantages``, what they add to the logs
    (``train/beats_log``: the share of scenes where some sample beats the log, for truncated) and,
    for truncated, which scenes (B,) some sample beat the log in (else None)."""
    if t.advantages == "per_component":
        weights = component_weights or {k: 1.0 for k in comps if k != "nonfinite"}
        return component_advantages(comps, weights, t.adv_eps), {}, None
    if t.advantages == "truncated":
        log_total, _ = log_scorer(idx)
        failed = comps["safe"] < 0 if "safe" in comps else np.zeros_like(rewards, bool)
        if "pdms" in comps:  # a PDM score of 0: at fault in a collision or off the drivable area
            failed = failed | (comps["pdms"] <= 0)
        beaten = (rewards > np.asarray(log_total)[:, None]).any(axis=1)
        return (truncated_advantages(rewards, log_total, failed, t.adv_eps), {"train/beats_log": float(beaten.mean())},
                beaten)
    return group_advantages(rewards, t.adv_eps), {}, None


def _gradient_balance(core: DiffusionPlanner, t, s, cond, chain, timesteps, old_logp, adv, ref_means, step_w,
                      bc_batch) -> dict[str, float]:
    """The gradient norm of each weighted loss term (policy gradient, ``kl_coef`` x KL, ``bc_coef``
    x BC), measured apart on the unwrapped model (no DDP hooks, nothing accumulated): how much BC
    and KL weigh against the policy gradient. Logged once, at the first step."""
    params = [p for p in core.parameters() if p.requires_grad]
    logp, means, sig = core(cond, chain=chain, timesteps=timesteps, eta=s.eta, sampler=s)
    pg, kl, _ = _policy_terms(t, logp, old_logp, adv, means, ref_means, sig, step_w)
    terms = {"pg": pg, "kl": t.kl_coef * kl}
    if bc_batch is not None:
        terms["bc"] = t.bc_coef * core(bc_batch)[0]
    out = {}
    for name, term in terms.items():
        grads = torch.autograd.grad(term, params, retain_graph=True, allow_unused=True)
        out[f"train/grad_norm/{name}"] = float(torch.sqrt(sum((g.float() ** 2).sum() for g in grads if g is not None)))
    pg_norm = max(out["train/grad_norm/pg"], 1e-12)
    out.update({f"train/grad_share/{n}": out[f"train/grad_norm/{n}"] / pg_norm for n in terms if n != "pg"})
    return out


def _trust_region(scale: float, kl_update: float, t) -> float:
    """The lr scale after a step whose updates moved the policy by ``kl_update`` (adaptive-lr PPO):
    / 1.5 above 2x ``train.kl_target``, x 1.5 below half of it, within [``min_lr_scale``, 1].

    >>> from types import SimpleNamespace
    >>> t = SimpleNamespace(kl_target=0.1, min_lr_scale=0.01)
    >>> _trust_region(1.0, 0.5, t), _trust_region(0.5, 0.01, t), _trust_region(1.0, 0.01, t), _trust_region(0.3, 0.1, t)
    (0.6666666666666666, 0.75, 1.0, 0.3)
    """
    if t.kl_target is None:
        return scale
    if kl_update > 2 * t.kl_target:
        return max(scale / 1.5, t.min_lr_scale)
    if kl_update < t.kl_target / 2:
        return min(scale * 1.5, 1.0)
    return scale


def diffusion_grpo(
    cfg: DiffusionRFTConfig,
    train: SceneTensors,
    reward_fn: RewardFn,
    run_dir: Path,
    val: SceneTensors | None = None,
    val_reward_fn: RewardFn | None = None,
) -> dict[str, Any]:
    """GRPO of a copy of the pretrained head (``cfg.init_from``) against its frozen original.

    Data parallel: ``train.scenes_per_step`` and ``train.bc_batch_size`` are per process. At each
    step every rank draws the same global scene set, chain noise (``x_T`` and every denoising
    step's noise), BC batch and BC noise from ``_step_rng(seed, step)`` and keeps its slice: rank
    r owns scenes ``r*B .. (r+1)*B`` with all G chains of each, so a group (and its advantage
    normalisation) never spans ranks. DDP averages the gradients of the per-rank mean losses, so
    W processes x B scenes take the same step as 1 process x W*B scenes from the same seed (equal
    up to float rounding; a reward that thresholds a trajectory can flip on such a difference, so
    long runs drift apart like any two GRPO runs). The logged loss, KL, BC, reward means,
    within-group std, clip fraction and the trust region's KL are averaged over the ranks (so
    every rank takes the same lr decision); rank 0 alone evaluates, tracks, logs and writes
    checkpoints.

    Trust region (``train.kl_target``): after a step's updates the exact KL between the sampling
    policy and the updated one is measured on the step's chains (``train/kl_update``) and the lr
    scale adapts to keep it near the target (:func:`_trust_region`; saved in checkpoints).
    """
    t, s = cfg.train, cfg.sampler
    replay = read_lr_replay(t.lr_replay, t.steps) if t.lr_replay else None
    step_bc = t.bc_weight_beaten is not None  # BC on the step's own scenes, weighted per scene
    log_scorer = getattr(reward_fn, "log_rewards", None)  # truncated advantages: the log's reward per scene
    if t.advantages == "truncated" and log_scorer is None:
        raise ConfigError("train.advantages: 'truncated' needs a reward that scores each scene's logged trajectory "
                          "(a log_rewards(idx) method, as the scene rewarder has)")
    accelerator = _accelerator(t.mixed_precision)
    torch.manual_seed(cfg.seed)
    init = resolve_model_dir(cfg.init_from)
    policy = DiffusionPlanner.from_pretrained(init)
    if policy.config.dropout:
        raise ConfigError(f"{init}: dropout must be 0 for GRPO (the old and new log-probs must agree)")
    reference = DiffusionPlanner.from_pretrained(init).requires_grad_(False).eval()
    opt = torch.optim.AdamW(policy.parameters(), lr=t.lr, weight_decay=t.weight_decay)
    start, state = _resume(accelerator, run_dir, policy, opt)
    objective, opt = accelerator.prepare(GRPOObjective(policy), opt)
    reference.to(accelerator.device)
    core: DiffusionPlanner = accelerator.unwrap_model(objective).planner
    device = accelerator.device
    main, world = accelerator.is_main_process, accelerator.num_processes
    metrics = MetricsLogger(run_dir / "metrics.jsonl", enabled=main)
    track_log = MetricsLogger(run_dir / "track.jsonl", enabled=main)
    bar = _progress(t.steps, start, "diffusion rft", main)
    B, G, T = min(t.scenes_per_step, len(train) // world), t.group_size, s.num_steps
    if B < 1:
        raise ConfigError(f"data.train_split: {len(train)} training scenes cannot be shared by {world} processes")
    n_bc = min(t.bc_batch_size, len(train) // world)
    bc_repeat = max(1, t.bc_batch_size // B)  # with bc_weight_beaten: copies of each step scene in BC
    if step_bc:
        n_bc = B * bc_repeat
    scenes_mine, chains_mine, bc_mine = (_rank_rows(accelerator, n) for n in (B, B * G, n_bc))
    bc_replay = read_bc_weight_replay(t.lr_replay, t.steps, world * B) if step_bc and not t.policy_gradient else None
    timesteps = core.schedule.ddim_timesteps(T, s.start, s.spacing)
    # Weight gamma^(T-1-i) of denoising step i, over the stochastic steps only (a deterministic last
    # step has log-prob 0 and no KL; see DiffusionPlanner.step_sigmas).
    stochastic = torch.tensor([sg > 0 for sg in core.step_sigmas(timesteps, s.eta, s)], device=device)
    step_w = torch.tensor([t.step_discount ** (T - 1 - i) for i in range(T)], device=device) * stochastic
    step_w = step_w / step_w.sum()
    lr_scale = float(state.get("lr_scale", 1.0))
    lrs: list[float] = list(state.get("lrs", []))[:start]  # the lr each step took (lr.json)
    bc_weights: list[list[float]] = list(state.get("bc_weights", []))[:start]  # bc_weight_beaten's (lr.json)
    bc_state = {"bc_weights": bc_weights} if step_bc else {}  # saved with the lrs (checkpoints, lr.json)
    result: dict[str, Any] = {}
    eval_idx = np.arange(min(t.eval_scenes, len(val))) if val is not None else None
    tracker = FixedSceneTracker(core, train, reward_fn, t, s) if main and t.track_scenes else None
    # per-component advantages: the reward function's own weights; one without them counts each component 1
    weigher = getattr(reward_fn, "component_weights", None)
    component_weights = weigher() if t.advantages == "per_component" and weigher else None
    t0 = time.perf_counter()

    def maybe_eval(done: int) -> dict[str, float]:
        if not main or val is None or val_reward_fn is None or not len(val):
            return {}
        ev = evaluate_rewards(core, val, val_reward_fn, eval_idx, cfg.seed, s)
        result.update(ev)
        if done == start:
            result.update({k.replace("eval/", "eval_initial/"): v for k, v in ev.items()})
        return ev

    def maybe_track(done: int) -> dict[str, Any]:
        if tracker is None:
            return {}
        rec, per_scene = tracker(core)
        track_log.log({"step": done, **per_scene})
        result.update({k: v for k, v in rec.items() if not k.endswith("/ci95")})
        if done == 0:  # track/reward -> track_initial/reward, track_eta0/align -> track_eta0_initial/align
            result.update({k.replace("/", "_initial/", 1): v for k, v in rec.items() if not k.endswith("/ci95")})
        return rec

    if start == 0:
        initial = {**maybe_eval(0), **maybe_track(0)}
        if initial:
            metrics.log({"step": 0, **initial})
    for step in range(start, t.steps):
        rng, gen = _step_rng(cfg.seed, step)
        bc_rng, bc_gen = _step_rng(cfg.seed, step, salt=1)  # BC's own draws: the same in both arms
        idx = rng.choice(len(train), size=world * B, replace=False)[scenes_mine]
        lr = replay[step] if replay else t.lr * _lr_factor(step, t.warmup_steps, t.steps, cosine=False) * lr_scale
        for g in opt.param_groups:
            g["lr"] = lr
        lrs.append(lr)
        pg_on = t.policy_gradient
        zero = torch.zeros((), device=device)
        first_check: dict[str, float] = {}
        rewards, comps, ratio, chain, cond, out, old_means = None, None, None, None, None, None, None
        chain_keep, adv_stats, beaten = None, {}, None
        kl_update, ratio_dev = zero, 0.0
        if pg_on:
            # 1. Sample G chains per scene with the current policy (eta > 0).
            cond = train.condition(idx, device)  # B scenes; the G chains of a scene share its encoding
            objective.eval()
            x_T, step_noise = core.sampling_noise(world * B * G, T, gen)
            out = core.sample(cond, num_steps=T, eta=s.eta, sampler=s, num_samples=G,
                              x_T=x_T[chains_mine], step_noise=step_noise[chains_mine])
            chain, old_logp = out.chain, out.log_probs
            # 2. Rewards on the chains' outputs (all scenes in one call) and group-normalised advantages.
            rewards, comps = reward_fn(idx, out.trajectory.cpu().numpy().reshape(B, G, *out.trajectory.shape[1:]))
            if step == start:  # the loud first step: each component's None / non-finite share and group std
                health = report_reward_health({name: v.reshape(-1).tolist() for name, v in comps.items()}, G)
                first_check = {f"train/reward_check/{n}/{k}": v for n, h in health.items()
                               for k, v in h.items() if not math.isnan(v)}
            adv_np, adv_stats, beaten = _step_advantages(t, rewards, comps, component_weights, log_scorer, idx)
            adv = torch.tensor(adv_np.reshape(-1), dtype=torch.float32, device=device)
            if t.drop_constant_groups:
                varying = varying_groups(rewards)
                chain_keep = torch.tensor(np.repeat(varying, G).astype(np.float32), device=device)
                adv_stats["train/varying_groups"] = float(varying.mean())
            with torch.no_grad():
                ref_means = reference.step_means(*reference.encode(cond), chain, out.timesteps, s.eta)
        scene_w = bc_weight = None
        if step_bc:  # weight 1 where no chain beat the log, bc_weight_beaten where one did (all ranks' scenes)
            if bc_replay is not None:
                scene_w = np.asarray(bc_replay[step])
            else:
                mine = torch.tensor(np.where(beaten, t.bc_weight_beaten, 1.0), dtype=torch.float64, device=device)
                scene_w = accelerator.gather(mine).cpu().numpy()
            bc_weights.append([float(v) for v in scene_w])
            scene_w = scene_w[scenes_mine]
            bc_weight = torch.tensor(np.repeat(scene_w, bc_repeat), dtype=torch.float32, device=device)
        # 3. Policy updates on the stored chains (the control arm: the same updates, BC only).
        objective.train()
        for epoch in range(t.ppo_epochs):
            bc_batch = None
            if t.bc_coef > 0:
                if step_bc:
                    bc_batch = {**train.batch(np.repeat(idx, bc_repeat), device), "weight": bc_weight}
                else:
                    bc_batch = train.batch(bc_rng.choice(len(train), size=world * n_bc, replace=False)[bc_mine], device)
                bc_t, bc_noise = core.training_noise(world * n_bc, bc_gen)
                bc_batch["t"], bc_batch["noise"] = bc_t[bc_mine], bc_noise[bc_mine]
                if t.bc_advice_dropout > 0:  # as in pretraining, so "no advice" keeps its meaning
                    drop = torch.from_numpy(bc_rng.random(world * n_bc)[bc_mine] < t.bc_advice_dropout).to(device)
                    bc_batch["advice"] = torch.where(drop, torch.full_like(bc_batch["advice"], NO_ADVICE),
                                                     bc_batch["advice"])
            if pg_on and step == start and epoch == 0:
                first_check.update(_gradient_balance(core, t, s, cond, chain, out.timesteps, old_logp, adv,
                                                     ref_means, step_w, bc_batch))
            logp, means, sig, bc = objective(cond, chain, out.timesteps if pg_on else None, s.eta, s, bc_batch)
            pg_loss = kl = zero
            if pg_on:
                pg_loss, kl, ratio = _policy_terms(t, logp, old_logp, adv, means, ref_means, sig, step_w, chain_keep)
                if epoch == 0:  # the sampling policy itself: ratio 1 up to float error, and its means
                    old_means, ratio_dev = means.detach(), float((ratio.detach() - 1).abs().max())
            loss = pg_loss + t.kl_coef * kl
            if bc is None:
                bc = zero
            else:
                loss = loss + t.bc_coef * bc
            accelerator.backward(loss)
            grad_norm = accelerator.clip_grad_norm_(objective.parameters(), t.grad_clip)
            opt.step()
            opt.zero_grad(set_to_none=True)
        if pg_on:
            with torch.no_grad():  # how far this step's updates moved the policy on its own chains
                new_means = core.step_means(*core.encode(cond), chain, out.timesteps, s.eta)
                kl_update = (DiffusionPlanner.step_kl(new_means, old_means, sig.detach()) * step_w).sum(1).mean()
            kl_update = _mean_over_ranks(accelerator, {"kl": float(kl_update)})["kl"]
            if not replay:
                lr_scale = _trust_region(lr_scale, kl_update, t)
        loss, pg_loss, kl, bc = (v.detach() for v in (loss, pg_loss, kl, bc))
        done = step + 1
        bar.update(1)
        bar.set_postfix(**({"reward": f"{rewards.mean():.3f}", "kl": f"{float(kl):.3f}"} if pg_on else {"bc": f"{float(bc):.4f}"}))
        rec: dict[str, Any] = first_check  # the first step's reward check goes into its line
        first_check = {}
        if done % t.log_every == 0 or done == t.steps:
            local = {"train/loss": float(loss), "train/pg_loss": float(pg_loss), "train/kl": float(kl),
                     "train/bc": float(bc)}
            if pg_on:
                local.update({
                    "train/ratio_dev_first_epoch": ratio_dev,
                    "train/reward": float(rewards.mean()),
                    "train/reward_std_in_group": float(rewards.std(axis=1).mean()),
                    "train/clip_frac": float(((ratio - 1).abs() > t.clip_range).float().mean()),
                })
                local.update({f"train/{name}": float(v.mean()) for name, v in comps.items()})
                local.update(adv_stats)
                if "safe" in comps:
                    local["train/collision_share"] = float((comps["safe"] < 0).mean())
            if scene_w is not None:
                local["train/bc_weight"] = float(np.mean(scene_w))
            rec.update(_mean_over_ranks(accelerator, local))
            rec.update({"train/grad_norm": float(grad_norm), "train/lr": opt.param_groups[0]["lr"],
                        "time_s": round(time.perf_counter() - t0, 2)})
            if pg_on:
                rec["train/kl_update"] = kl_update
            result.update({k: v for k, v in rec.items() if k.startswith("train/")})
        if done % t.eval_every == 0 or done == t.steps:
            rec.update(maybe_eval(done))
        if done % t.track_every == 0 or done == t.steps:
            rec.update(maybe_track(done))
        if rec and main:  # one line per step
            metrics.log({"step": done, **rec})
        if main and (done % t.save_every == 0 or done == t.steps):
            save_checkpoint(run_dir, done, core, opt, t.keep_checkpoints, {"lr_scale": lr_scale, "lrs": lrs, **bc_state})
    bar.close()
    if main:
        write_json_atomic(run_dir / LR_FILE, {"lr": lrs, **bc_state})
        # The saved head samples deterministically (eta = 0) with the T (and grid) it was refined with.
        core.config.sampler = s.model_copy(update={"eta": 0.0})
        core.save_pretrained(run_dir / "model")
        if tracker is not None and (run_dir / "track.jsonl").is_file():
            trend = track_trend(run_dir)
            result.update({"track/slope": trend["slope"], "track/slope_ci95": trend["ci95"]})
        result.update(steps=t.steps, model_dir=str(run_dir / "model"), reference_dir=str(init))
        write_json_atomic(run_dir / "metrics.json", result)
        write_run_curves(run_dir)
    accelerator.wait_for_everyone()  # no rank returns before the final model is on disk
    return result


@with_run_threads
def run_diffusion_rft(cfg: DiffusionRFTConfig) -> dict[str, Any]:
    """``laviplan diffusion rft``: launch check -> scenes -> run folder -> :func:`diffusion_grpo` with
    :class:`SceneRewarder`."""
    from laviplan.models.diffusion_config import DiTConfig
    from laviplan.train.launch import check_launch

    check_launch(sharded=False)
    init = resolve_model_dir(cfg.init_from)
    size = DiTConfig.model_validate(
        {k: v for k, v in json.loads((init / "config.json").read_text()).items() if k != "model_type"}
    ).raster_size
    scenes, train = _load_split(cfg.data, cfg.data.train_split, "data.train_split", size, cfg.data.max_scenes)
    if train is None:
        raise ConfigError(f"data.train_split: no scenes with split '{cfg.data.train_split}' in {cfg.data.scenes}")
    val_scenes, val = _load_split(cfg.data, cfg.data.val_split, "data.val_split", size)
    run_dir = _start_run("diffusion-rft", cfg)
    reward = SceneRewarder(scenes, train.actions, cfg.reward)
    val_reward = SceneRewarder(val_scenes, val.actions, cfg.reward) if val is not None else None
    result = diffusion_grpo(cfg, train, reward, run_dir, val, val_reward)
    result["run_dir"] = str(run_dir)
    _link_latest(run_dir, "diffusion-rft", cfg)
    return result
