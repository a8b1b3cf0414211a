"""Throughput of the diffusion trajectory head on this machine (no scenes needed).

Usage: python scripts/bench_diffusion.py [--scenes 64] [--group 8] [--steps 10] [--config tiny|dit]

Prints:
- sampling trajectories/s: T DDIM steps, G chains per scene, a batch of scenes (eta = 1, with
  log-probs), against a same-run baseline that samples one scene's G chains at a time;
- pretraining steps/s (epsilon-MSE, batch of 64) and GRPO update steps/s (log-probs of all
  G x scenes chains, PPO backward);
- the peak RSS of the process.
"""

from __future__ import annotations

import argparse
import resource
import time

import torch

from laviplan.models.diffusion import DiffusionPlanner, dummy_condition
from laviplan.models.diffusion_config import DiTConfig

CONFIGS = {
    "tiny": dict(d_model=64, n_layers=2, n_heads=4, raster_size=64, encoder_channels=[16, 32, 64]),
    "dit": dict(d_model=256, n_layers=6, n_heads=8, raster_size=128, encoder_channels=[32, 64, 128, 256]),
}


def timed(fn, repeat: int) -> float:
    fn()  # warm-up
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=64)
    ap.add_argument("--group", type=int, default=8)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--config", choices=sorted(CONFIGS), default="tiny")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (0: torch's default; on 2 shared cores 1 is much faster)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    torch.manual_seed(0)
    model = DiffusionPlanner(DiTConfig(**CONFIGS[args.config])).to(device).eval()
    n_params = sum(p.numel() for p in model.parameters())
    B, G, T = args.scenes, args.group, args.steps
    cond = {k: v.to(device) for k, v in dummy_condition(B, model.config).items()}
    grouped = {k: v.repeat_interleave(G, 0) for k, v in cond.items()}
    print(f"model {args.config}: {n_params:,} parameters, device {device}, torch threads {torch.get_num_threads()}")

    def batched():
        model.sample(cond, num_steps=T, eta=1.0, generator=torch.Generator().manual_seed(0), num_samples=G)

    def per_scene():  # the naive loop: one scene's G chains per call, its encoding repeated G times
        for b in range(B):
            one = {k: v[b * G : (b + 1) * G] for k, v in grouped.items()}
            model.sample(one, num_steps=T, eta=1.0, generator=torch.Generator().manual_seed(0))

    t_batched = timed(batched, args.repeat)
    t_single = timed(per_scene, max(1, args.repeat // 3))
    n = B * G
    print(f"sampling T={T}, G={G}, {B} scenes ({n} chains, eta=1, with log-probs):")
    print(f"  batched   {n / t_batched:10.0f} trajectories/s  ({t_batched * 1000:.0f} ms per batch)")
    print(f"  per-scene {n / t_single:10.0f} trajectories/s  (baseline: one scene's G chains per call)")
    print(f"  ratio     {t_single / t_batched:10.1f}x")

    # Pretraining step (batch 64).
    model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    batch = {k: v[:64] for k, v in dummy_condition(max(64, B), model.config, seed=1).items()}
    batch = {k: v.to(device) for k, v in batch.items()}
    batch["trajectory"] = torch.randn(len(batch["ego"]), 8, 3, device=device)

    def pretrain_step():
        loss, _ = model(batch)
        loss.backward()
        opt.step()
        opt.zero_grad()

    t_pre = timed(pretrain_step, args.repeat * 3)
    print(f"pretraining step (batch 64): {1 / t_pre:8.2f} steps/s ({t_pre * 1000:.0f} ms)")

    # GRPO update on the chains of the batch (recompute T log-probs per chain, backward).
    out = model.sample(cond, num_steps=T, eta=1.0, generator=torch.Generator().manual_seed(0), num_samples=G)
    adv = torch.randn(n, device=device)

    def rft_step():
        logp, _, _ = model(cond, chain=out.chain, timesteps=out.timesteps, eta=1.0)
        ratio = torch.exp(logp - out.log_probs)
        loss = torch.maximum(-adv[:, None] * ratio, -adv[:, None] * ratio.clamp(0.8, 1.2)).mean()
        loss.backward()
        opt.step()
        opt.zero_grad()

    t_rft = timed(rft_step, args.repeat)
    t_step = t_rft + t_batched
    print(f"GRPO update ({n} chains x {T} steps): {1 / t_rft:8.2f} updates/s ({t_rft * 1000:.0f} ms); "
          f"with sampling {1 / t_step:.2f} steps/s")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS: {peak:.0f} MiB")


if __name__ == "__main__":
    main()
