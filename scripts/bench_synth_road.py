"""Throughput of the synthetic ROADWork-format generator and of the loader (one core).

Usage: python scripts/bench_synth_road.py [--n 2000] [--width 320] [--height 192]

Writes a dataset to a temporary folder with OpenCV limited to one thread, then reads it back
with the loader. The same-run baseline is the I/O floor: JPEG-encoding and writing the same
number of blank images of the same size. Target: 2,000 scenes in under 60 s.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from laviplan.data.roadwork import load_roadwork  # noqa: E402
from laviplan.data.synth.road import SynthRoadConfig, generate_road_dataset  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=192)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "synth"
        t0 = time.perf_counter()
        cfg = SynthRoadConfig(n=args.n, width=args.width, height=args.height)
        summary = generate_road_dataset(out, cfg, progress=False)
        t_gen = time.perf_counter() - t0
        t0 = time.perf_counter()
        ann = out / "annotations"
        samples = load_roadwork(sorted(ann.glob("trajectories_*_equidistant.json")))
        t_load = time.perf_counter() - t0
        blank = np.full((args.height, args.width, 3), 128, np.uint8)
        t0 = time.perf_counter()
        for i in range(args.n):
            ok, buf = cv2.imencode(".jpg", blank, [cv2.IMWRITE_JPEG_QUALITY, 90])
            (Path(tmp) / f"b{i}.jpg").write_bytes(buf.tobytes())
        t_floor = time.perf_counter() - t0
    print(f"scenes: {args.n} at {args.width}x{args.height}")
    print(f"generate: {t_gen:.1f} s ({args.n / t_gen:.0f} scenes/s); target < 60 s for 2,000")
    print(f"load back: {t_load:.2f} s ({len(samples) / t_load:.0f} samples/s)")
    print(f"I/O floor (blank JPEGs): {t_floor:.2f} s; generator / floor = {t_gen / t_floor:.1f}x")
    print(f"easy {summary['easy']}, hard {summary['hard']} (std(x/W) > {summary['hard_threshold']})")
    print(f"weather/daytime: {summary['weather_daytime']}")


if __name__ == "__main__":
    main()
