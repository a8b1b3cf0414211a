"""Throughput of format_reward + planning_reward on synthetic completions (one core).

Usage: python scripts/bench_rewards.py [--n 100000] [--batch 64]

Completions are scored in trl-sized batches (each reward function called once per batch, as
trl does). A naive reference (json.loads + Python loops) scores the same completions in the same
run, and the ratio is printed. Target: >= 50k completions/s.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from laviplan.rewards import format_reward, planning_reward  # noqa: E402


def make_completions(n: int, seed: int = 0) -> tuple[list[str], list[list[list[float]]]]:
    rng = np.random.default_rng(seed)
    comps, gts = [], []
    for i in range(n):
        gt = np.stack([160 + np.cumsum(rng.normal(0, 2, 20)), np.linspace(190, 90, 20)], 1).round(1)
        pred = (gt + rng.normal(0, 5, gt.shape)).round(1)
        body = json.dumps(pred.tolist())
        kind = i % 10
        if kind == 7:
            body = json.dumps(pred[:19].tolist())  # wrong count
        elif kind == 8:
            body = body[:-5]  # truncated
        text = f"<think>Cones block the right lane, so I keep left of them. Scene {i}.</think><answer>{body}</answer>"
        if kind == 9:
            text = "I think we should drive forward."  # no tags
        comps.append(text)
        gts.append(gt.tolist())
    return comps, gts


_NAIVE_RE = re.compile(r"^\s*<think>(.*?)</think>\s*<answer>(.*?)</answer>\s*$", re.DOTALL)


def naive_scores(comps, gts, w, h):
    """The obvious implementation: json.loads, Python loops over points."""
    out = []
    for text, gt in zip(comps, gts):
        m = _NAIVE_RE.match(text)
        pts = None
        if m:
            try:
                pts = json.loads(m.group(2))
            except json.JSONDecodeError:
                pts = None
        ok = (
            isinstance(pts, list)
            and len(pts) == 20
            and all(isinstance(p, list) and len(p) == 2 and all(isinstance(v, (int, float)) and math.isfinite(v) for v in p) for p in pts)
        )
        fmt = 1.0 if ok else 0.0
        if ok:
            errs = [math.hypot(p[0] - g[0], p[1] - g[1]) for p, g in zip(pts, gt)]
            a, f = sum(errs) / len(errs), errs[-1]
        else:
            a = f = math.hypot(w, h)
        out.append(fmt - math.log1p(a) - math.log1p(f))
    return out


def ours(comps, gts, w, h, batch):
    out = []
    for s in range(0, len(comps), batch):
        c, g = comps[s : s + batch], gts[s : s + batch]
        n = len(c)
        f = format_reward(c)
        p = planning_reward(c, trajectory=g, width=[w] * n, height=[h] * n)
        out.extend(a + b for a, b in zip(f, p))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--batch", type=int, default=64)
    args = ap.parse_args()
    comps, gts = make_completions(args.n)
    w, h = 320, 192

    t0 = time.perf_counter()
    ref = naive_scores(comps, gts, w, h)
    t_naive = time.perf_counter() - t0
    t0 = time.perf_counter()
    got = ours(comps, gts, w, h, args.batch)
    t_ours = time.perf_counter() - t0
    assert np.allclose(ref, got), "our rewards disagree with the naive reference"

    print(f"completions: {args.n} (batch {args.batch}; 70% valid, 30% malformed)")
    print(f"laviplan format+planning : {args.n / t_ours:10,.0f} completions/s  ({t_ours:.2f} s)")
    print(f"naive json.loads + loops : {args.n / t_naive:10,.0f} completions/s  ({t_naive:.2f} s)")
    print(f"speed-up vs naive        : {t_naive / t_ours:10.2f} x")
    print(f"target 50,000/s          : {'met' if args.n / t_ours >= 50_000 else 'NOT met'}")


if __name__ == "__main__":
    main()
