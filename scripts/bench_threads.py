"""Benchmark: the tiny SFT recipe alone vs beside another busy process, with the automatic thread
count against torch's default, in one run.

Each measurement runs ``laviplan sft`` (the tiny recipe on a small synthetic set) in a fresh
process for ``--steps`` optimiser steps and reads the run's own training seconds per step.
"beside a busy process" starts one CPU-bound Python process first (a busy loop), as another user's
job would be. Printed: seconds per step of each arm and the slowdown of the automatic count beside a
busy process against alone (the target is at most 1.5x), with torch's default of all cores for
contrast.

    python scripts/bench_threads.py [--steps 30]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SPIN = "import time\nt = time.time()\nwhile time.time() - t < 3600: pass\n"


def _prepare(tmp: Path) -> list[str]:
    code = (
        "import sys; sys.path.insert(0, %r)\n"
        "from laviplan.data.synth.road import SynthRoadConfig, generate_road_dataset\n"
        "from laviplan.models.tiny_vlm import build_tiny_vlm\n"
        "generate_road_dataset(%r, SynthRoadConfig(n=200, seed=0), progress=False)\n"
        "build_tiny_vlm(None, %r)\n" % (str(ROOT / "src"), str(tmp / "road"), str(tmp / "model"))
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    return [f"model.name_or_path={tmp / 'model'}",
            f"data.annotations={tmp / 'road/annotations/trajectories_train_equidistant.json'}",
            f"data.val_annotations={tmp / 'road/annotations/trajectories_val_equidistant.json'}",
            f"data.images_root={tmp / 'road'}", "train.progress_bar=false", "train.save_steps=100000",
            "train.logging_steps=1", "train.warmup_ratio=0.0"]


def _run(tmp: Path, name: str, overrides: list[str], steps: int, env: dict[str, str]) -> tuple[float, str]:
    """Seconds per optimiser step of one ``laviplan sft`` process (its own train/seconds over the
    steps) and the thread count its config.yaml recorded."""
    out = tmp / name
    cmd = [sys.executable, "-m", "laviplan.cli", "sft", "--config", str(ROOT / "configs/laviplan/tiny_sft.yaml"),
           f"output_dir={out}", f"train.max_steps={steps}", *overrides]
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    config = (out / "config.yaml").read_text()
    threads = next((line.split(":")[1].strip() for line in config.splitlines() if line.startswith("threads:")), "?")
    return json.loads((out / "metrics.json").read_text())["train/seconds"] / steps, threads


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=30, help="optimiser steps per measurement")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_threads_"))
    overrides = _prepare(tmp)
    env = {k: v for k, v in os.environ.items() if k not in ("LAVIPLAN_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env["PYTHONPATH"] = str(ROOT / "src")
    cores = len(os.sched_getaffinity(0))
    results = {}
    results["alone, automatic"] = _run(tmp, "alone_auto", overrides, args.steps, env)
    results["alone, 1 thread"] = _run(tmp, "alone_one", overrides + ["threads=1"], args.steps, env)
    spin = subprocess.Popen([sys.executable, "-c", SPIN])
    try:
        time.sleep(1.0)
        results["beside a busy process, automatic"] = _run(tmp, "busy_auto", overrides, args.steps, env)
        results[f"beside a busy process, {cores} threads (torch's default)"] = _run(
            tmp, "busy_all", overrides + [f"threads={cores}"], args.steps, env)
    finally:
        spin.kill()
    print(f"tiny SFT, {args.steps} steps per arm, {cores} cores; seconds per optimiser step (wall)")
    for name, (per_step, threads) in results.items():
        print(f"  {name:<48} {per_step:6.3f} s/step   threads {threads}")
    alone = results["alone, automatic"][0]
    busy = results["beside a busy process, automatic"][0]
    default = results[f"beside a busy process, {cores} threads (torch's default)"][0]
    one = results["alone, 1 thread"][0]
    print(f"  slowdown beside a busy process, automatic: {busy / alone:.2f}x (target <= 1.5x); "
          f"with {cores} threads: {default / alone:.2f}x")
    # With one of the cores taken, one thread is the most a run can have: the floor of the slowdown
    # is how much the other cores' threads gave it alone.
    print(f"  floor (alone 1 thread / alone automatic): {one / alone:.2f}x; beside a busy process vs alone on "
          f"1 thread: {busy / one:.2f}x")


if __name__ == "__main__":
    main()
