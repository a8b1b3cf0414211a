"""What a GRPO run of the diffusion head watches besides its training reward: the mean val reward
of deterministic samples (:func:`evaluate_rewards`), the trend of the reward and of the denoiser's
epsilon-MSE on fixed training scenes with fixed noise (:class:`FixedSceneTracker`, written to
``track.jsonl``), and that trend's slope with its interval (:func:`track_trend`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from laviplan.config import MetricsLogger
from laviplan.models.diffusion import DiffusionPlanner
from laviplan.models.diffusion_inputs import SceneTensors
from laviplan.rewards.diffusion import RewardFn


@torch.no_grad()
def evaluate_rewards(
    model: DiffusionPlanner, data: SceneTensors, reward_fn: RewardFn, idx: np.ndarray, seed: int, sampler
) -> dict[str, float]:
    """Mean reward components of deterministic (eta = 0) samples on scenes ``idx``."""
    was = model.training
    model.eval()
    device = next(model.parameters()).device
    out = model.sample(data.condition(idx, device), num_steps=sampler.num_steps, eta=0.0, sampler=sampler,
                       generator=torch.Generator().manual_seed(seed))
    total, comps = reward_fn(idx, out.trajectory.cpu().numpy()[:, None])
    model.train(was)
    res = {"eval/reward": float(total.mean())}
    for name, value in comps.items():
        res[f"eval/{name}"] = float(value.mean())
    if "safe" in comps:
        res["eval/collision_share"] = float((comps["safe"] < 0).mean())
    return res


class FixedSceneTracker:
    """The trend of what GRPO optimises, on a fixed set of training scenes with fixed noise.

    ``train.track_scenes`` training scenes (drawn once from ``train.track_seed``, not the run seed,
    so that every arm and seed is scored on the same scenes and noise) x ``train.track_chains``
    chains: the reward and each component under the training sampler (``track/*``, the fixed
    x_T and step noise) and at eta 0 from the same x_T (``track_eta0/*``), and the denoiser's
    epsilon-MSE on the scenes' expert trajectories at the timesteps ``train.track_t`` (``track/
    eps_mse/t<t>``, fixed noise). Each value is a mean over scenes with its 95 % interval
    (``<key>/ci95``); the per-scene values go to ``track.jsonl`` for :func:`track_trend`.
    """

    def __init__(self, model: DiffusionPlanner, data: SceneTensors, reward_fn: RewardFn, t, sampler):
        self.data, self.reward_fn, self.sampler, self.chains = data, reward_fn, sampler, t.track_chains
        self.idx = np.sort(np.random.default_rng(t.track_seed).permutation(len(data))[: t.track_scenes])
        gen = torch.Generator().manual_seed(t.track_seed)
        n = len(self.idx) * self.chains
        self.x_T, self.step_noise = model.sampling_noise(n, sampler.num_steps, gen)
        N = model.schedule.num_train_timesteps
        self.eps_t = [min(N - 1, max(0, int(round(f * N)) - 1)) for f in t.track_t]
        self.eps_noise = [torch.randn(self.x_T.shape, generator=gen) for _ in self.eps_t]

    @torch.no_grad()
    def __call__(self, model: DiffusionPlanner) -> tuple[dict[str, Any], dict[str, list[float]]]:
        """``(metrics with intervals, per-scene values)`` of ``model`` now."""
        from laviplan.metrics.trend import mean_ci95

        was = model.training
        model.eval()
        device = next(model.parameters()).device
        cond = self.data.condition(self.idx, device)
        B, K, s = len(self.idx), self.chains, self.sampler
        per_scene: dict[str, np.ndarray] = {}
        for prefix, eta in (("track", s.eta), ("track_eta0", 0.0)):
            out = model.sample(cond, num_steps=s.num_steps, eta=eta, sampler=s, num_samples=K, x_T=self.x_T,
                               step_noise=self.step_noise if eta > 0 else None)
            total, comps = self.reward_fn(self.idx, out.trajectory.cpu().numpy().reshape(B, K, *out.trajectory.shape[1:]))
            per_scene[f"{prefix}/reward"] = total.mean(1)
            per_scene.update({f"{prefix}/{k}": v.mean(1) for k, v in comps.items() if k != "nonfinite"})
        ctx, cvec = model.encode(cond)
        x0 = model.traj_norm.normalize(self.data.trajectory[torch.as_tensor(self.idx)].to(device)).repeat_interleave(K, 0)
        for step_t, noise in zip(self.eps_t, self.eps_noise):
            tt = torch.full((B * K,), step_t, dtype=torch.long, device=device)
            noise = noise.to(device)
            err = (model.denoise(model.schedule.add_noise(x0, noise, tt), tt, ctx, cvec) - noise) ** 2
            per_scene[f"track/eps_mse/t{step_t}"] = err.mean(dim=(1, 2)).view(B, K).mean(1).cpu().numpy()
        model.train(was)
        rec: dict[str, Any] = {}
        for key, values in per_scene.items():
            rec[key], rec[f"{key}/ci95"] = mean_ci95(values)
        return rec, {k: np.round(v, 6).tolist() for k, v in per_scene.items()}


def track_trend(run_dir: str | os.PathLike, key: str = "track/reward") -> dict[str, Any]:
    """The per-step slope of a tracked quantity over a run (``track.jsonl``), with its 95 %
    interval over the tracked scenes (:func:`laviplan.metrics.trend.slope_ci95`), and its first and
    last values."""
    from laviplan.metrics.trend import slope_ci95

    rows = [r for r in MetricsLogger.read(Path(run_dir) / "track.jsonl") if key in r]
    if len(rows) < 2:
        raise ValueError(f"{run_dir}: fewer than two tracked evaluations of {key}")
    out = slope_ci95([r["step"] for r in rows], [r[key] for r in rows])
    out.update(first=float(np.mean(rows[0][key])), last=float(np.mean(rows[-1][key])))
    return out
