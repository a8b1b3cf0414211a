"""``python -m laviplan.reproduce.job --out DIR --system S --seed K``: one job of ``laviplan
reproduce`` (reads ``DIR/config.yaml``; see :mod:`laviplan.reproduce.runner`)."""

from __future__ import annotations

import argparse
from pathlib import Path


def main() -> None:
    from laviplan.config import load_config
    from laviplan.reproduce.config import ReproduceConfig
    from laviplan.reproduce.runner import run_job

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--system", required=True)
    ap.add_argument("--seed", type=int, required=True)
    args = ap.parse_args()
    cfg = load_config(ReproduceConfig, Path(args.out) / "config.yaml")
    run_job(cfg, Path(args.out), args.system, args.seed)


if __name__ == "__main__":
    main()
