"""The advice-following diffusion trajectory head of Driving with Advice (a small DiT).

What it is
----------
- **Data**: 8 future poses ``(x, y, heading)`` at 0.5 s in the ego frame, normalised per element by
  a :class:`Normalizer` whose mean/std are buffers of the module (so they live in
  ``model.safetensors`` beside the weights).
- **Condition** (:meth:`DiffusionPlanner.encode`): a small CNN turns the BEV raster into a grid of
  scene tokens; the ego status (vx, vy, ax, ay, speed limit), the driving command and the advised primitive
  (index into :data:`laviplan.actions.ALL_ACTIONS`, or ``NO_ADVICE``) become three more tokens.
  The pose tokens cross-attend to all of them.
- **Denoiser**: DiT blocks with adaLN-Zero timestep conditioning (self-attention over the 8 pose
  tokens, cross-attention to the scene tokens, MLP). With ``advice_in_adaln`` the advice, command
  and ego embeddings are also added to the adaLN vector. It predicts epsilon.
- **Schedule**: DDPM (cosine or linear betas) for training; DDIM with ``T`` steps (default 10)
  for sampling, spaced below ``start * N`` (default 0.9, trailing: the first step is t = 899 of
  1000, not t = 999, where alpha_bar is 2e-9 and the predicted x0 is clamped in 99.8 % of the
  elements of a trained head; at t = 899 in 0.1 %). ``spacing="leading"`` ends the grid at t = 0. With ``eta > 0`` each step is a Gaussian policy step
  ``x_{t-1} ~ N(mu_theta(x_t, t, c), sigma_t^2 I)``; :meth:`DiffusionPlanner.sample` then returns
  the whole chain and each step's log-prob. The log-prob and the KL are those of the distribution
  actually sampled: one sigma per step, ``max(eta * sigma_DDIM, sigma_min)``, serves both (an
  earlier design, as in ReCogDrive, sampled with a 0.04 floor but scored with 0.1, so its
  log-probs and "exact" KL belonged to another distribution). The last step, to the clean sample,
  has DDIM sigma 0 and is deterministic by default (log-prob 0, probability 1): the trajectory a
  chain ends in is the model's predicted x0 given the chain's last noisy state, the same function
  that produces evaluation outputs at eta = 0. That map is then out of GRPO's reach (no log-prob,
  no KL), though a discrete reward is decided there; ``SamplerConfig.stochastic_last_step`` makes
  it a policy step with ``sigma_min`` (on in the GRPO config's default sampler and the DwA
  recipes). Noise is not truncated by default; with ``noise_clip`` the log-prob is the
  truncated normal's (x0 is clipped to the normalised range as before: a deterministic part of
  the mean).
- **Inputs**: scenes become tensors in :mod:`laviplan.models.diffusion_inputs`.

>>> import torch
>>> from laviplan.models.diffusion_config import DiTConfig
>>> m = DiffusionPlanner(DiTConfig(d_model=32, n_layers=1, raster_size=32, encoder_channels=[8, 16]))
>>> cond = dummy_condition(2, m.config)
>>> out = m.sample(cond, num_steps=4, eta=1.0, generator=torch.Generator().manual_seed(0))
>>> tuple(out.trajectory.shape), tuple(out.chain.shape), tuple(out.log_probs.shape)
((2, 8, 3), (2, 5, 8, 3), (2, 4))
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from laviplan.models.diffusion_config import DiTConfig, SamplerConfig

__all__ = [
    "NO_ADVICE",
    "COMMANDS",
    "DiffusionPlanner",
    "DDPMSchedule",
    "Normalizer",
    "SampleOutput",
    "ddim_step",
    "gaussian_log_prob",
    "dummy_condition",
]

#: Index of "no advice" in the advice embedding (after the 20 Direction x Speed actions).
NO_ADVICE = 20
#: Driving commands in embedding order.
COMMANDS = ("left", "straight", "right", "unknown")

WEIGHTS_NAME = "model.safetensors"
CONFIG_NAME = "config.json"
MODEL_TYPE = "laviplan-dit-planner"


# --------------------------------------------------------------------------- schedule


class DDPMSchedule:
    """DDPM betas and cumulative alphas, plus the DDIM timestep grid.

    >>> s = DDPMSchedule(DiTConfig(num_train_timesteps=100))
    >>> s.ddim_timesteps(4)
    [99, 74, 49, 24]
    """

    def __init__(self, config: DiTConfig):
        n = config.num_train_timesteps
        if config.beta_schedule == "linear":
            betas = torch.linspace(config.beta_start, config.beta_end, n, dtype=torch.float64)
        else:  # cosine (Nichol & Dhariwal), as diffusers' "squaredcos_cap_v2"
            f = lambda t: math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2  # noqa: E731
            betas = torch.tensor([min(1 - f((i + 1) / n) / f(i / n), 0.999) for i in range(n)], dtype=torch.float64)
        self.num_train_timesteps = n
        self.betas = betas.float()
        self.alphas_cumprod = torch.cumprod(1.0 - betas, dim=0).float()

    def alpha_bar(self, t: int) -> float:
        """Cumulative alpha at timestep ``t``; 1.0 for ``t < 0`` (the clean sample)."""
        return 1.0 if t < 0 else float(self.alphas_cumprod[t])

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        ab = self.alphas_cumprod.to(x0.device)[t].view(-1, *([1] * (x0.dim() - 1)))
        return ab.sqrt() * x0 + (1 - ab).sqrt() * noise

    def ddim_timesteps(self, num_steps: int, start: float = 1.0, spacing: str = "trailing") -> list[int]:
        """``num_steps`` timesteps below ``start * N``; the step after the last is -1.

        ``trailing``: from ``start * N - 1`` down in equal strides, the last one stride above 0;
        ``leading``: the last one is t = 0, so the final (deterministic) step to the clean sample
        is almost the identity and a chain's output is its last stochastic state.

        >>> s = DDPMSchedule(DiTConfig(num_train_timesteps=1000))
        >>> s.ddim_timesteps(10, start=0.9)
        [899, 809, 719, 629, 539, 449, 359, 269, 179, 89]
        >>> s.ddim_timesteps(10, spacing="leading")
        [900, 800, 700, 600, 500, 400, 300, 200, 100, 0]
        """
        if not 0 < start <= 1:
            raise ValueError(f"start must be in (0, 1], got {start}")
        if spacing not in ("trailing", "leading"):
            raise ValueError(f"spacing must be 'trailing' or 'leading', got {spacing!r}")
        top = int(round(start * self.num_train_timesteps))
        if not 1 <= num_steps <= top:
            raise ValueError(f"num_steps must be in [1, {top}], got {num_steps}")
        ratio = top / num_steps
        if spacing == "leading":
            return [int(round((num_steps - 1 - i) * ratio)) for i in range(num_steps)]
        return [int(round(top - i * ratio)) - 1 for i in range(num_steps)]


def ddim_step(
    x_t: torch.Tensor,
    eps: torch.Tensor,
    alpha_bar_t: float,
    alpha_bar_prev: float,
    eta: float,
    clip_sample: float | None = None,
) -> tuple[torch.Tensor, float, torch.Tensor]:
    """One DDIM step: the mean of ``x_{t-1}``, the (unclamped) sigma, and the predicted x0.

    ``x0 = (x_t - sqrt(1 - ab_t) eps) / sqrt(ab_t)`` (clipped; eps is then recomputed from the
    clipped x0, as diffusers does), ``sigma = eta sqrt((1 - ab_prev) / (1 - ab_t)) sqrt(1 - ab_t / ab_prev)``,
    ``mean = sqrt(ab_prev) x0 + sqrt(1 - ab_prev - sigma^2) eps``.
    """
    x0 = (x_t - math.sqrt(1 - alpha_bar_t) * eps) / math.sqrt(alpha_bar_t)
    if clip_sample is not None:
        x0 = x0.clamp(-clip_sample, clip_sample)
        eps = (x_t - math.sqrt(alpha_bar_t) * x0) / math.sqrt(1 - alpha_bar_t)
    var = (1 - alpha_bar_prev) / (1 - alpha_bar_t) * (1 - alpha_bar_t / alpha_bar_prev)
    sigma = eta * math.sqrt(max(var, 0.0))
    mean = math.sqrt(alpha_bar_prev) * x0 + math.sqrt(max(1 - alpha_bar_prev - sigma**2, 0.0)) * eps
    return mean, sigma, x0


def gaussian_log_prob(
    x: torch.Tensor, mean: torch.Tensor, sigma: float | torch.Tensor, clip: float | None = None
) -> torch.Tensor:
    """log N(x; mean, sigma^2 I), summed over the last two dims (poses x 3).

    With ``clip`` it is the density of the *truncated* normal that sampling with noise clipped to
    ``[-clip, clip]`` draws from: each dimension's density is divided by its mass
    ``erf(clip / sqrt(2))``, and a point outside the truncation has log-prob -inf.

    >>> round(float(gaussian_log_prob(torch.zeros(1, 1, 1), torch.zeros(1, 1, 1), 1.0)), 4)
    -0.9189
    >>> round(float(gaussian_log_prob(torch.zeros(1, 1, 1), torch.zeros(1, 1, 1), 1.0, clip=1.0)), 4)
    -0.5372
    """
    sigma = torch.as_tensor(sigma, dtype=x.dtype, device=x.device)
    z = (x - mean) / sigma
    lp = -0.5 * z**2 - torch.log(sigma) - 0.5 * math.log(2 * math.pi)
    if clip is not None:
        lp = lp - math.log(math.erf(clip / math.sqrt(2)))
        # (a tolerance of 1e-3 sigma: recomputed means differ from the sampled ones by float error)
        lp = torch.where(z.abs() <= clip + 1e-3, lp, torch.full_like(lp, -math.inf))
    return lp.sum(dim=(-1, -2))


# --------------------------------------------------------------------------- modules


class Normalizer(nn.Module):
    """Per-element affine normaliser; mean/std are buffers, saved with the weights."""

    def __init__(self, shape: tuple[int, ...]):
        super().__init__()
        self.register_buffer("mean", torch.zeros(shape))
        self.register_buffer("std", torch.ones(shape))

    @torch.no_grad()
    def fit(self, data: torch.Tensor, min_std: float = 1e-3) -> None:
        """Set mean/std from ``data`` of shape (N, *shape)."""
        data = torch.as_tensor(data, dtype=torch.float32)
        self.mean.copy_(data.mean(0))
        self.std.copy_(data.std(0, unbiased=False).clamp_min(min_std) if len(data) > 1 else torch.ones_like(self.std))

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def unnormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean


class BEVEncoder(nn.Module):
    """Strided conv stack: a (B, C, S, S) raster -> (B, (S/2^n)^2, d) scene tokens with positions."""

    def __init__(self, config: DiTConfig):
        super().__init__()
        layers, c_in = [], config.raster_channels
        for c in config.encoder_channels:
            layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1), nn.GroupNorm(min(8, c), c), nn.SiLU()]
            c_in = c
        self.convs = nn.Sequential(*layers)
        self.proj = nn.Linear(c_in, config.d_model)
        side = config.raster_size // 2 ** len(config.encoder_channels)
        self.pos = nn.Parameter(torch.randn(1, side * side, config.d_model) * 0.02)

    def forward(self, raster: torch.Tensor) -> torch.Tensor:
        h = self.convs(raster)  # (B, C, s, s)
        return self.proj(h.flatten(2).transpose(1, 2)) + self.pos


def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """Sinusoidal embedding of integer timesteps (B,) -> (B, dim)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    args = t.float()[:, None] * freqs[None]
    emb = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)
    return F.pad(emb, (0, dim % 2))


def _modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale[:, None]) + shift[:, None]


class Attention(nn.Module):
    """Multi-head attention (scaled_dot_product_attention) whose keys/values may be shared.

    Queries ``x`` are (N, L, d) with N = B * R (R rows per key/value set, contiguous); keys and
    values come from ``kv`` (B, S, d). The R query sets of one key/value set are folded into one
    sequence, which is exact for cross-attention (queries do not interact) and lets the G chains
    x T denoising steps of a scene share one projection of its scene tokens.
    """

    def __init__(self, d: int, heads: int, dropout: float):
        super().__init__()
        self.heads, self.dropout = heads, dropout
        self.q = nn.Linear(d, d)
        self.kv = nn.Linear(d, 2 * d)
        self.out = nn.Linear(d, d)

    def forward(self, x: torch.Tensor, kv: torch.Tensor) -> torch.Tensor:
        n, length, d = x.shape
        b = kv.shape[0]
        if n % b:
            raise ValueError(f"{n} query rows cannot share {b} key/value sets")
        q = self.q(x).reshape(b, (n // b) * length, self.heads, d // self.heads).transpose(1, 2)
        k, v = self.kv(kv).reshape(b, kv.shape[1], 2, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        p = self.dropout if self.training else 0.0
        o = F.scaled_dot_product_attention(q, k, v, dropout_p=p)
        return self.out(o.transpose(1, 2).reshape(n, length, d))


class DiTBlock(nn.Module):
    """adaLN-Zero DiT block: self-attention, cross-attention to scene tokens, MLP (all gated)."""

    def __init__(self, config: DiTConfig):
        super().__init__()
        d, h, p = config.d_model, config.n_heads, config.dropout
        self.norm1 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.self_attn = Attention(d, h, p)
        self.norm2 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.cross_attn = Attention(d, h, p)
        self.norm3 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        hidden = int(d * config.mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(d, hidden), nn.GELU(approximate="tanh"), nn.Dropout(p), nn.Linear(hidden, d))
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(d, 9 * d))
        nn.init.zeros_(self.ada[1].weight)
        nn.init.zeros_(self.ada[1].bias)

    def forward(self, x: torch.Tensor, ctx: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        s1, b1, g1, s2, b2, g2, s3, b3, g3 = self.ada(c).chunk(9, dim=-1)
        h = _modulate(self.norm1(x), s1, b1)
        x = x + g1[:, None] * self.self_attn(h, h)
        h = _modulate(self.norm2(x), s2, b2)
        x = x + g2[:, None] * self.cross_attn(h, ctx)
        h = _modulate(self.norm3(x), s3, b3)
        return x + g3[:, None] * self.mlp(h)


@dataclass
class SampleOutput:
    """What :meth:`DiffusionPlanner.sample` returns.

    ``trajectory``: (B, H, 3) in metres / radians (ego frame). ``chain``: (B, T+1, H, 3) normalised
    states ``x_T .. x_0``. ``log_probs``: (B, T) Gaussian log-prob of each step (None when eta = 0).
    ``timesteps``: the T DDIM timesteps (the step after the last is -1).
    """

    trajectory: torch.Tensor
    chain: torch.Tensor
    log_probs: torch.Tensor | None
    timesteps: list[int]


class DiffusionPlanner(nn.Module):
    """DiT epsilon-prediction head over 8 future poses, conditioned on scene and advice."""

    def __init__(self, config: DiTConfig | None = None):
        super().__init__()
        self.config = config = config or DiTConfig()
        d = config.d_model
        self.traj_norm = Normalizer((config.horizon, config.pose_dim))
        self.ego_norm = Normalizer((config.ego_dim,))
        self.schedule = DDPMSchedule(config)
        # condition
        self.bev = BEVEncoder(config)
        self.ego_embed = nn.Sequential(nn.Linear(config.ego_dim, d), nn.SiLU(), nn.Linear(d, d))
        self.command_embed = nn.Embedding(config.num_commands, d)
        self.advice_embed = nn.Embedding(config.num_actions, d)
        self.type_embed = nn.Parameter(torch.randn(4, d) * 0.02)  # scene / ego / command / advice
        self.time_embed = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        # denoiser
        self.pose_in = nn.Linear(config.pose_dim, d)
        self.pose_pos = nn.Parameter(torch.randn(1, config.horizon, d) * 0.02)
        self.blocks = nn.ModuleList(DiTBlock(config) for _ in range(config.n_layers))
        self.norm_out = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.ada_out = nn.Sequential(nn.SiLU(), nn.Linear(d, 2 * d))
        self.pose_out = nn.Linear(d, config.pose_dim)
        for layer in (self.ada_out[1], self.pose_out):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    # ----------------------------------------------------------------- condition and denoiser

    def encode(self, cond: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Scene tokens (B, S+3, d) and the condition vector (B, d) added to adaLN.

        ``cond``: ``raster`` (B, C, S, S) float in [0, 1], ``ego`` (B, ego_dim) raw status,
        ``command`` (B,) long, ``advice`` (B,) long.
        """
        _check_condition(cond, self.config)
        scene = self.bev(cond["raster"].float()) + self.type_embed[0]
        ego = self.ego_embed(self.ego_norm.normalize(cond["ego"].float()))
        cmd = self.command_embed(cond["command"].long())
        adv = self.advice_embed(cond["advice"].long())
        extra = torch.stack([ego, cmd, adv], dim=1) + self.type_embed[1:]
        ctx = torch.cat([scene, extra], dim=1)
        cvec = ego + cmd + adv if self.config.advice_in_adaln else torch.zeros_like(ego)
        return ctx, cvec

    def denoise(self, x_t: torch.Tensor, t: torch.Tensor, ctx: torch.Tensor, cvec: torch.Tensor) -> torch.Tensor:
        """Predicted epsilon for normalised noisy poses ``x_t`` (N, H, 3) at integer timesteps ``t`` (N,).

        ``ctx`` / ``cvec`` come from :meth:`encode` of B conditions, N = B * R: rows ``b*R .. b*R+R-1``
        of ``x_t`` belong to condition b (R samples or denoising steps per scene share its encoding).
        """
        rows = x_t.shape[0] // ctx.shape[0]
        c = self.time_embed(timestep_embedding(t, self.config.d_model)) + cvec.repeat_interleave(rows, 0)
        h = self.pose_in(x_t) + self.pose_pos
        for block in self.blocks:
            h = block(h, ctx, c)
        shift, scale = self.ada_out(c).chunk(2, dim=-1)
        return self.pose_out(_modulate(self.norm_out(h), shift, scale))

    # ----------------------------------------------------------------- training

    def forward(
        self,
        batch: dict[str, torch.Tensor],
        generator: torch.Generator | None = None,
        chain: torch.Tensor | None = None,
        timesteps: list[int] | None = None,
        eta: float | None = None,
        sampler: SamplerConfig | None = None,
    ):
        """Epsilon-MSE on ``batch["trajectory"]`` (B, H, 3, metres) -> ``(loss, {"loss": float})``;
        with ``batch["weight"]`` (B,) the mean of each sample's MSE times its weight.

        The timesteps and noise are ``batch["t"]`` / ``batch["noise"]`` when given (a data-parallel
        rank passes its slice of one global draw, see :meth:`training_noise`), else drawn from
        ``generator``.

        With ``chain`` (and ``timesteps``, ``eta``) it returns :meth:`chain_log_probs` instead, so
        that RL gradients also flow through ``forward`` (what DDP wrappers synchronise).
        """
        if chain is not None:
            return self.chain_log_probs(batch, chain, timesteps, eta, sampler)
        x0 = self.traj_norm.normalize(batch["trajectory"].float())
        if "t" in batch and "noise" in batch:
            t, noise = batch["t"], batch["noise"]
        else:
            t, noise = self.training_noise(x0.shape[0], generator)
        t, noise = t.to(x0.device), noise.to(x0.device)
        x_t = self.schedule.add_noise(x0, noise, t)
        ctx, cvec = self.encode(batch)
        pred = self.denoise(x_t, t, ctx, cvec)
        if "weight" in batch:  # per-sample weights (n,): the mean of weight x each sample's MSE
            per_sample = ((pred - noise) ** 2).mean(dim=tuple(range(1, pred.dim())))
            loss = (per_sample * batch["weight"].to(per_sample)).mean()
        else:
            loss = F.mse_loss(pred, noise)
        return loss, {"loss": float(loss.detach())}

    def training_noise(self, n: int, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The timesteps (n,) and noise (n, H, 3) :meth:`forward` draws for ``n`` trajectories, on
        the CPU and in the same order. Drawn for a global batch and sliced, rank r of W gets exactly
        the rows a single process would use for the same samples."""
        t = torch.randint(0, self.schedule.num_train_timesteps, (n,), generator=generator)
        noise = torch.randn((n, self.config.horizon, self.config.pose_dim), generator=generator)
        return t, noise

    def sampling_noise(
        self, n: int, num_steps: int, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``x_T`` (n, H, 3) and the per-step noise (n, num_steps, H, 3) that :meth:`sample` with
        eta > 0 draws for ``n`` chains, on the CPU and in the same order (x_T, then one draw per
        step), for :meth:`sample`'s ``x_T`` / ``step_noise`` (sliced per data-parallel rank)."""
        shape = (n, self.config.horizon, self.config.pose_dim)
        x_T = torch.randn(shape, generator=generator)
        steps = [torch.randn(shape, generator=generator) for _ in range(num_steps)]
        return x_T, torch.stack(steps, dim=1)

    # ----------------------------------------------------------------- sampling

    def step_sigmas(self, timesteps: list[int], eta: float, sampler: SamplerConfig | None = None) -> list[float]:
        """Sigma of each step, the same for sampling and for the log-prob.

        0 for a deterministic step: every step when ``eta = 0``, and the last step (to the clean
        sample, where DDIM's own sigma is 0) unless ``stochastic_last_step`` gives it ``sigma_min``.
        Otherwise ``max(eta * sigma_DDIM, sigma_min)``.
        """
        s = sampler or self.config.sampler
        out = []
        for i, t in enumerate(timesteps):
            t_prev = timesteps[i + 1] if i + 1 < len(timesteps) else -1
            ab, ab_prev = self.schedule.alpha_bar(t), self.schedule.alpha_bar(t_prev)
            var = (1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev)
            if eta > 0 and t_prev < 0 and s.stochastic_last_step:
                out.append(s.sigma_min)
                continue
            stochastic = eta > 0 and t_prev >= 0 and var > 0
            out.append(max(eta * math.sqrt(var), s.sigma_min) if stochastic else 0.0)
        return out

    @staticmethod
    def step_kl(means: torch.Tensor, ref_means: torch.Tensor, sigmas: torch.Tensor) -> torch.Tensor:
        """Exact KL(policy || reference) of each step (N, T): both are N(mean, sigma^2 I) with the
        same sigma, so it is ``|mu - mu_ref|^2 / (2 sigma^2)``; 0 for deterministic steps (sigma 0),
        which carry no probability mass to compare."""
        sig = sigmas.view(1, -1)
        sq = ((means - ref_means) ** 2).sum(dim=(-1, -2))
        return torch.where(sig > 0, sq / (2 * sig.clamp_min(1e-12) ** 2), torch.zeros_like(sq))

    def step_means(
        self, ctx: torch.Tensor, cvec: torch.Tensor, chain: torch.Tensor, timesteps: list[int], eta: float
    ) -> torch.Tensor:
        """Mean of every transition ``x_t -> x_{t-1}`` of ``chain`` (N, T+1, H, 3) -> (N, T, H, 3).

        All T steps go through the denoiser as one batch (this is what RL differentiates). N may be
        a multiple of the encoded conditions (G chains per scene, contiguous).
        """
        b, steps = chain.shape[0], len(timesteps)
        x_t = chain[:, :-1].reshape(b * steps, *chain.shape[2:])
        t = torch.tensor(timesteps, device=chain.device).repeat(b)
        eps = self.denoise(x_t, t, ctx, cvec)
        ab = torch.tensor([self.schedule.alpha_bar(s) for s in timesteps], device=chain.device)
        ab_prev = torch.tensor(
            [self.schedule.alpha_bar(timesteps[i + 1] if i + 1 < steps else -1) for i in range(steps)],
            device=chain.device,
        )
        sig = eta * ((1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev)).clamp_min(0).sqrt()
        shape = (b, steps, 1, 1)
        ab, ab_prev, sig = (v.repeat(b).view(shape) for v in (ab, ab_prev, sig))
        eps = eps.view(b, steps, *chain.shape[2:])
        x_t = x_t.view(b, steps, *chain.shape[2:])
        clip = self.config.clip_sample
        x0 = ((x_t - (1 - ab).sqrt() * eps) / ab.sqrt()).clamp(-clip, clip)
        eps = (x_t - ab.sqrt() * x0) / (1 - ab).sqrt()
        return ab_prev.sqrt() * x0 + (1 - ab_prev - sig**2).clamp_min(0).sqrt() * eps

    def chain_log_probs(
        self,
        cond: dict[str, torch.Tensor] | tuple[torch.Tensor, torch.Tensor],
        chain: torch.Tensor,
        timesteps: list[int],
        eta: float,
        sampler: SamplerConfig | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Log-prob of each step of ``chain`` under this model: ``(log_probs (N, T), means, sigmas (T,))``.

        ``cond`` holds B conditions (or their :meth:`encode` output); ``chain`` has N = B * G rows.
        Deterministic steps (sigma 0, see :meth:`step_sigmas`) have log-prob 0: probability 1.
        """
        s = sampler or self.config.sampler
        ctx, cvec = self.encode(cond) if isinstance(cond, dict) else cond
        means = self.step_means(ctx, cvec, chain, timesteps, eta)
        sig = torch.tensor(self.step_sigmas(timesteps, eta, s), device=chain.device, dtype=chain.dtype)
        stochastic = sig > 0
        lp = torch.zeros(chain.shape[0], len(timesteps), device=chain.device, dtype=chain.dtype)
        if stochastic.any():
            sel = stochastic.nonzero().view(-1)
            lp_sel = gaussian_log_prob(chain[:, 1:][:, sel], means[:, sel], sig[sel].view(1, -1, 1, 1), s.noise_clip)
            lp = lp.index_copy(1, sel, lp_sel)
        return lp, means, sig

    @torch.no_grad()
    def sample(
        self,
        cond: dict[str, torch.Tensor],
        num_steps: int | None = None,
        eta: float | None = None,
        generator: torch.Generator | None = None,
        sampler: SamplerConfig | None = None,
        x_T: torch.Tensor | None = None,
        num_samples: int = 1,
        step_noise: torch.Tensor | None = None,
    ) -> SampleOutput:
        """DDIM sampling. ``eta = 0``: deterministic (evaluation); ``eta > 0``: stochastic, with log-probs.

        ``num_samples`` chains per condition (a GRPO group), returned contiguously: (B * G, ...).
        Noise is drawn on the CPU from ``generator``, so a seed gives the same trajectory anywhere;
        ``x_T`` and ``step_noise`` (B * G, T, H, 3) replace those draws (:meth:`sampling_noise`).
        """
        s = sampler or self.config.sampler
        num_steps = num_steps or s.num_steps
        eta = s.eta if eta is None else eta
        ctx, cvec = self.encode(cond)
        b = ctx.shape[0] * num_samples
        shape = (b, self.config.horizon, self.config.pose_dim)
        device = ctx.device
        x = x_T.to(device) if x_T is not None else torch.randn(shape, generator=generator).to(device)
        timesteps = self.schedule.ddim_timesteps(num_steps, s.start, s.spacing)
        sigmas = self.step_sigmas(timesteps, eta, s)
        chain, log_probs = [x], []
        for i, t in enumerate(timesteps):
            t_prev = timesteps[i + 1] if i + 1 < num_steps else -1
            eps = self.denoise(x, torch.full((b,), t, device=device, dtype=torch.long), ctx, cvec)
            mean, _, _ = ddim_step(
                x, eps, self.schedule.alpha_bar(t), self.schedule.alpha_bar(t_prev), eta, self.config.clip_sample
            )
            if eta > 0:  # one noise draw per step (a deterministic last step discards its draw)
                z = step_noise[:, i] if step_noise is not None else torch.randn(shape, generator=generator)
            if sigmas[i] > 0:
                z = z.to(device)
                if s.noise_clip is not None:
                    z = z.clamp(-s.noise_clip, s.noise_clip)
                x = mean + sigmas[i] * z
                log_probs.append(gaussian_log_prob(x, mean, sigmas[i], s.noise_clip))
            else:
                x = mean
                log_probs.append(torch.zeros(b, device=device))
            chain.append(x)
        chain_t = torch.stack(chain, dim=1)
        return SampleOutput(
            trajectory=self.traj_norm.unnormalize(chain_t[:, -1]),
            chain=chain_t,
            log_probs=torch.stack(log_probs, dim=1) if eta > 0 else None,
            timesteps=timesteps,
        )

    # ----------------------------------------------------------------- persistence

    def save_pretrained(self, path: str | os.PathLike) -> Path:
        """Write ``config.json`` + ``model.safetensors`` (+ a short README) atomically to ``path``."""
        from safetensors.torch import save_file

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
        try:
            state = {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}
            save_file(state, str(tmp / WEIGHTS_NAME), metadata={"format": "pt", "model_type": MODEL_TYPE})
            cfg = {"model_type": MODEL_TYPE, **self.config.model_dump(mode="json")}
            (tmp / CONFIG_NAME).write_text(json.dumps(cfg, indent=2) + "\n", encoding="utf-8")
            n = sum(p.numel() for p in self.parameters())
            (tmp / "README.md").write_text(
                f"# Driving-with-Advice diffusion trajectory head\n\nDiT epsilon-prediction head, {n:,} parameters, "
                f"d_model {self.config.d_model}, {self.config.n_layers} blocks, {self.config.horizon} poses. "
                "Load with `laviplan.models.diffusion.DiffusionPlanner.from_pretrained(dir)`.\n",
                encoding="utf-8",
            )
            if path.exists():
                old = path.with_name(f".{path.name}.old")
                shutil.rmtree(old, ignore_errors=True)
                os.replace(path, old)
                os.replace(tmp, path)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, path)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return path

    @classmethod
    def from_pretrained(cls, path: str | os.PathLike, map_location: str = "cpu") -> "DiffusionPlanner":
        """Load a folder written by :meth:`save_pretrained` (FileNotFoundError names the missing file)."""
        from safetensors.torch import load_file

        path = Path(path)
        for name in (CONFIG_NAME, WEIGHTS_NAME):
            if not (path / name).is_file():
                raise FileNotFoundError(f"diffusion planner folder '{path}' has no {name}")
        data = json.loads((path / CONFIG_NAME).read_text(encoding="utf-8"))
        if data.pop("model_type", MODEL_TYPE) != MODEL_TYPE:
            raise ValueError(f"{path / CONFIG_NAME}: model_type is not '{MODEL_TYPE}'")
        model = cls(DiTConfig.model_validate(data))
        model.load_state_dict(load_file(str(path / WEIGHTS_NAME), device=map_location))
        return model


def _check_condition(cond: dict[str, Any], config: DiTConfig) -> None:
    for key in ("raster", "ego", "command", "advice"):
        if key not in cond:
            raise KeyError(f"condition is missing '{key}' (needs raster, ego, command, advice)")
    r = cond["raster"]
    want = (config.raster_channels, config.raster_size, config.raster_size)
    if r.dim() != 4 or tuple(r.shape[1:]) != want:
        raise ValueError(f"condition 'raster' must be (B, {want[0]}, {want[1]}, {want[2]}), got {tuple(r.shape)}")


def dummy_condition(batch: int, config: DiTConfig, seed: int = 0) -> dict[str, torch.Tensor]:
    """A random condition batch (for tests and benchmarks that need no scenes)."""
    g = torch.Generator().manual_seed(seed)
    return {
        "raster": torch.rand(batch, config.raster_channels, config.raster_size, config.raster_size, generator=g),
        "ego": torch.randn(batch, config.ego_dim, generator=g) * 3 + F.one_hot(torch.tensor(0), config.ego_dim) * 8.0,
        "command": torch.randint(0, config.num_commands, (batch,), generator=g),
        "advice": torch.randint(0, config.num_actions, (batch,), generator=g),
    }
