"""Throughput of the PDM scorers (``laviplan.metrics.pdm``, simulate on), v1.1 PDMS and v2 EPDMS, one core.

Usage: python scripts/bench_pdms.py [--scenes 32] [--seed 0]

Scenes come from the synth-bev generator; each gets candidates perturbed from its expert (speed
scaling, lateral offsets, swerves, braking). For each version the same run measures, in
trajectories per second of this process's CPU time (pinned to one core):

- K = 1: one ``score_scene`` call per trajectory (how NAVSIM's scorer is usually driven): the
  baseline of every ratio below;
- K = 8 (a GRPO group) and K = 256: one ``score_scene`` call per scene, and all scenes' groups in
  one ``score_scenes`` call (the batch API);
- the multi-scene batch: 64 scenes x 8 candidates in one call (a NAVSIM-scale GRPO step).

Targets (v1.1, per core-second): K = 8 at least 10,000/s and K = 256 at least 50,000/s.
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
from laviplan.metrics.pdm import score_scene, score_scenes  # noqa: E402

TARGETS = {8: 10_000.0, 256: 50_000.0}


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


def rate(fn, n: int) -> float:
    c0 = time.process_time()
    fn()
    return n / (time.process_time() - c0)


def bench(version: str, scenes: list, rng: np.random.Generator) -> None:
    few = scenes[:4]
    single = [candidates(s, 16, rng) for s in few]
    base = rate(lambda: [score_scene(s, t[None], version=version) for s, c in zip(few, single) for t in c],
                sum(len(c) for c in single))
    print(f"{version}: K=1, one call per trajectory (baseline): {base:,.0f}/s")
    for k, n_scenes in ((8, len(scenes)), (256, max(2, len(scenes) // 4))):
        part = scenes[:n_scenes]
        cands = [candidates(s, k, rng) for s in part]
        n = n_scenes * k
        per_scene = rate(lambda p=part, c=cands: [score_scene(s, x, version=version) for s, x in zip(p, c)], n)
        batch = rate(lambda p=part, c=cands: score_scenes(p, c, version=version), n)
        line = (f"{version}: K={k}: one call per scene {per_scene:,.0f}/s ({per_scene / base:.1f}x), "
                f"all {n_scenes} scenes in one call {batch:,.0f}/s ({batch / base:.1f}x)")
        if version == "v1.1":
            best = max(per_scene, batch)
            line += f"; target {TARGETS[k]:,.0f}/s " + ("met" if best >= TARGETS[k] else "NOT met")
        print(line)
    grpo = (scenes * 2)[:64]
    cands = [candidates(s, 8, rng) for s in grpo]
    batch = rate(lambda: score_scenes(grpo, cands, version=version), 64 * 8)
    loop = rate(lambda: [score_scene(s, c, version=version) for s, c in zip(grpo, cands)], 64 * 8)
    print(f"{version}: multi-scene batch, 64 scenes x 8 in one call: {batch:,.0f}/s ({batch / base:.1f}x; "
          f"{batch / loop:.1f}x the per-scene loop's {loop:,.0f}/s; {64 * 8 / batch * 1e3:.0f} ms per GRPO step)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    dicts, _ = generate_scenes(args.scenes, seed=args.seed)
    scenes = [Scene.model_validate(d) for d in dicts]
    rng = np.random.default_rng(args.seed)
    for s in scenes:  # warm the per-scene caches (prepared polygons), as repeated GRPO steps have them
        s.lane_polygons, s.drivable_polygons, s.intersection_polygons  # noqa: B018
    for version in ("v1.1", "v2"):  # and the filter matrices and the compiled tracker
        score_scenes(scenes, [candidates(s, 64, rng) for s in scenes], version=version)
    print(f"{args.scenes} synth-bev scenes, simulate on, one core, rates per second of CPU time")
    for version in ("v1.1", "v2"):
        bench(version, scenes, rng)


if __name__ == "__main__":
    main()
