"""``python -m laviplan.demo.one_stage --out DIR --seed K --stage NAME``: one demo stage in its own
process; its block goes to ``DIR/<stage>_result.json`` (:func:`laviplan.demo.run_demo` reads it)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def main() -> None:
    from laviplan.config import write_json_atomic
    from laviplan.demo import run_stage

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--stage", required=True)
    args = ap.parse_args()
    t0 = time.perf_counter()
    block = run_stage(args.stage, Path(args.out), args.seed, {})
    write_json_atomic(Path(args.out) / f"{args.stage}_result.json",
                      {"block": block, "seconds": round(time.perf_counter() - t0, 1)})


if __name__ == "__main__":
    main()
