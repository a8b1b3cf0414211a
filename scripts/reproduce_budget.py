"""What a ``laviplan reproduce`` run's wall time would be with its RL steps multiplied, from the
CPU seconds it measured per stage.

    python scripts/reproduce_budget.py docs/results/reproduce.json --multiplier 4 [--limit-min 90] [--out FILE.json]

The RL stages (LaViPlan's RFT, the two DAG runs, the planner's two GRPO arms) and their
equal-budget controls (which take the same steps) scale with the step counts
(``laviplan.setup.rft_steps``, ``advisor.setup.dag_steps``, ``planner.rft_steps``); every other
stage (data, curriculum, SIP, SFT, pretraining, evaluations, gates) does not. The projection adds
``(multiplier - 1) x`` the scaling stages' CPU seconds, spread over the run's ``jobs`` processes,
to the measured wall time: it assumes the run's packing (busy processes / jobs) stays as measured,
and that a stage's seconds grow in proportion to its steps (the planner arms' fixed-scene tracking
runs every 10 steps, so it does). It prints, and writes with ``--out``, the measured wall, the
projection, the largest multiplier inside the limit and the CPU seconds the fixed stages would have
to lose for the asked one to fit.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def budget(report: dict[str, Any], multiplier: float, limit_s: float) -> dict[str, Any]:
    """The projection for ``report`` (a reproduce.json) at ``multiplier`` x the RL steps."""
    from laviplan.reproduce.report import RL_CONTROLS, RL_STAGES

    table = report.get("cpu_seconds") or {}
    if not table:
        raise ValueError("the report has no cpu_seconds (a run older than the per-stage clock)")
    wall = float((report.get("seconds") or {}).get("total") or 0.0)
    if wall <= 0:
        raise ValueError("the report has no wall time (seconds.total); a --report-only rebuild keeps the run's")
    jobs = int(report.get("jobs") or 1)
    per: dict[str, Any] = {}
    for system, stages in table.items():
        names = (*RL_STAGES.get(system, ()), *RL_CONTROLS.get(system, ()))
        scaling = sum(float(v) for k, v in stages.items() if k in names)
        total = sum(float(v) for v in stages.values())
        per[system] = {"cpu_s": round(total, 1), "scaling_cpu_s": round(scaling, 1),
                       "scaling_stages": [k for k in stages if k in names],
                       "cpu_s_at_multiplier": round(total + (multiplier - 1) * scaling, 1)}
    cpu = sum(p["cpu_s"] for p in per.values())
    scaling = sum(p["scaling_cpu_s"] for p in per.values())
    projected = wall + (multiplier - 1) * scaling / jobs
    # 0: the stages that do not scale already exceed the limit without any RL step
    fits = max(0.0, 1 + (limit_s - wall) * jobs / scaling) if scaling > 0 else float("inf")
    return {
        "multiplier": multiplier, "limit_s": limit_s, "jobs": jobs,
        "measured_wall_s": round(wall, 1), "measured_cpu_s": round(cpu, 1),
        "packing": round(cpu / (jobs * wall), 3),  # busy processes per slot over the run
        "rl_share_of_cpu": round(scaling / cpu, 4),
        "rl_share_of_cpu_at_multiplier": round(multiplier * scaling / (cpu + (multiplier - 1) * scaling), 4),
        "projected_wall_s": round(projected, 1),
        "fits": projected <= limit_s,
        "largest_multiplier_inside_limit": round(fits, 2),
        "wall_s_without_rl": round(wall - scaling / jobs, 1),  # the stages that do not scale, same packing
        "cpu_s_to_cut_from_fixed_stages": round(max(0.0, projected - limit_s) * jobs, 1),
        "systems": per,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("report", type=Path, help="a reproduce.json with cpu_seconds and seconds.total")
    ap.add_argument("--multiplier", type=float, default=4.0, help="the RL steps' multiplier")
    ap.add_argument("--limit-min", type=float, default=90.0, help="the wall-time limit, minutes")
    ap.add_argument("--out", type=Path, default=None, help="write the projection here (json)")
    args = ap.parse_args()
    try:
        report = json.loads(args.report.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SystemExit(f"{args.report}: cannot read a reproduce.json ({exc})") from None
    try:
        out = budget(report, args.multiplier, 60.0 * args.limit_min)
    except ValueError as exc:
        raise SystemExit(f"{args.report}: {exc}") from None
    out["report"] = str(args.report)
    text = json.dumps(out, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
