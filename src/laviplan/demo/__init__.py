"""``laviplan demo``: the whole pipeline on embedded synthetic data, on the CPU.

Each stage is a module ``laviplan.demo.<stage>`` with ``run(out, seed, summary) -> dict``; its result
becomes the top-level key ``<stage>`` of ``<out>/summary.json`` (written after every stage, so a
stopped demo keeps what it finished). Stages run in :data:`STAGES` order and may read what earlier
stages put in ``summary``.
"""

from __future__ import annotations

import importlib
import logging
import time
from pathlib import Path
from typing import Any

from laviplan.config import write_json_atomic

log = logging.getLogger(__name__)

STAGES: list[str] = ["laviplan", "rewards", "advice", "planner"]


def run_demo(out: Path, seed: int = 0, stages: list[str] | None = None) -> dict[str, Any]:
    """Run ``stages`` (default :data:`STAGES`) in order; unknown names are a ConfigError."""
    from laviplan.config import ConfigError

    unknown = [s for s in stages or [] if s not in STAGES]
    if unknown:
        raise ConfigError(f"unknown demo stage(s) {unknown}; known: {', '.join(STAGES)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {"seed": seed}
    for name in stages or STAGES:
        t0 = time.perf_counter()
        module = importlib.import_module(f"laviplan.demo.{name}")
        summary[name] = module.run(out, seed, summary)
        summary.setdefault("seconds", {})[name] = round(time.perf_counter() - t0, 1)
        write_json_atomic(out / "summary.json", summary)
    print(f"\nsummary: {out / 'summary.json'}")
    return summary
