"""Throughput of the PDM scorer (``laviplan.metrics.pdms.score_scene``, simulate: true), one core.

Usage: python scripts/bench_pdms.py [--scenes 100] [--k 256] [--seed 0]

Scenes come from the synth-bev generator. Each scene gets K candidate trajectories (the expert
with random speed scaling, lateral offsets, swerves and braking) scored in one batched call. The
same-run baseline is the same scorer called once per trajectory (on the first 5 scenes), which is
how NAVSIM's scorer is usually driven. The process is pinned to one core; rates are given per
second of that process's CPU time (what one core delivers, whatever else shares the machine) and
per second of wall time. NAVSIM v1.1's own scorer, measured by the team on a 2-core machine on
hand-built scenes of this schema, managed about 65 trajectories/s one call per trajectory and
320-420/s with 256 variants of one scene simulated together; the ratio to those figures is
printed too. Target: >= 5,000 trajectories/s per core.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from laviplan.data.scenes import Scene  # noqa: E402
from laviplan.data.synth.bev import generate_scenes  # noqa: E402
from laviplan.metrics.pdms import score_scene  # noqa: E402

NAVSIM_BATCHED = (320.0, 420.0)
NAVSIM_SINGLE = 65.0


def candidates(scene: Scene, k: int, rng: np.random.Generator) -> np.ndarray:
    """K perturbed versions of the expert (8, 3) -> (K, 8, 3)."""
    e = scene.expert_array
    t = np.arange(1, 9) / 8.0
    scale = rng.uniform(0.3, 1.6, (k, 1))
    lat = rng.normal(0, 1.5, (k, 1)) * t[None] ** 2
    out = np.repeat(e[None], k, axis=0)
    out[..., 0] *= scale
    out[..., 1] += lat
    out[..., 2] += np.arctan2(np.gradient(lat, axis=1), np.maximum(np.gradient(out[..., 0], axis=1), 0.1))
    out[0] = e
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=100)
    ap.add_argument("--k", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})

    dicts, _ = generate_scenes(args.scenes, seed=args.seed)
    scenes = [Scene.model_validate(d) for d in dicts]
    rng = np.random.default_rng(args.seed)
    cands = [candidates(s, args.k, rng) for s in scenes]
    score_scene(scenes[0], cands[0][:4])  # warm caches (shapely preparation, filter matrices)

    t0, c0 = time.perf_counter(), time.process_time()
    results = [score_scene(s, c, simulate=True) for s, c in zip(scenes, cands)]
    batched, batched_cpu = time.perf_counter() - t0, time.process_time() - c0
    n = args.scenes * args.k
    rate, rate_wall = n / batched_cpu, n / batched

    few = scenes[:5]
    t0, c0 = time.perf_counter(), time.process_time()
    for s, c in zip(few, cands):
        for traj in c:
            score_scene(s, traj[None], simulate=True)
    single_rate = len(few) * args.k / (time.process_time() - c0)
    single_rate_wall = len(few) * args.k / (time.perf_counter() - t0)

    pdms = np.concatenate([r["pdms"] for r in results])
    expert = np.array([r["pdms"][0] for r in results])
    print(f"scenes {args.scenes}, K={args.k}, simulate=True, one core")
    print(f"batched score_scene: {rate:,.0f} trajectories/s per core ({batched_cpu / args.scenes * 1e3:.1f} ms "
          f"CPU per scene; {rate_wall:,.0f}/s wall)")
    print(f"same-run baseline, one call per trajectory: {single_rate:,.0f} trajectories/s per core "
          f"({single_rate_wall:,.0f}/s wall) -> batched is {rate / single_rate:.1f}x")
    print(f"vs NAVSIM v1.1 batched ({NAVSIM_BATCHED[0]:.0f}-{NAVSIM_BATCHED[1]:.0f}/s): "
          f"{rate / NAVSIM_BATCHED[1]:.0f}x-{rate / NAVSIM_BATCHED[0]:.0f}x; "
          f"vs NAVSIM one call per trajectory ({NAVSIM_SINGLE:.0f}/s): {rate / NAVSIM_SINGLE:.0f}x")
    print(f"mean PDMS of the candidates {pdms.mean():.3f}; of the experts {expert.mean():.4f}")
    print("target >= 5,000 trajectories/s per core:", "met" if rate >= 5000 else "NOT met")


if __name__ == "__main__":
    main()
