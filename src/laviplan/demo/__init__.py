"""``laviplan demo``: the whole pipeline on embedded synthetic data, on the CPU.

Each stage (:func:`run_stage`) is a stage of :mod:`laviplan.pipeline` at the demo's settings, except
``rewards`` (:mod:`laviplan.demo.rewards`, the demo's own); its result becomes the top-level key ``<stage>`` of ``<out>/summary.json`` (written after every stage, so a
stopped demo keeps what it finished). Stages run in :data:`STAGES` order and may read what earlier
stages put in ``summary``; the ``laviplan`` stage reads nothing of the others, so on a machine with
two or more cores it runs in a second process (:mod:`laviplan.demo.one_stage`, output in
``<out>/laviplan_stage.log``) beside the other stages, each process on one torch thread.

``summary["run"]`` records which code made the numbers and when (:func:`laviplan.pipeline.record.run_record`): the hash of
laviplan's source (:func:`laviplan.pipeline.reuse.code_version`), the git commit when the package runs
from a checkout, and the UTC date; ``laviplan results`` reads it into RESULTS.md.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Any

from laviplan.config import write_json_atomic
from laviplan.pipeline.record import run_record, spawn_single_threaded
from laviplan.threads import ENV

log = logging.getLogger(__name__)

STAGES: list[str] = ["laviplan", "rewards", "advice", "planner"]


def run_demo(out: Path, seed: int = 0, stages: list[str] | None = None, parallel: bool | None = None) -> dict[str, Any]:
    """Run ``stages`` (default :data:`STAGES`) in order; unknown names are a ConfigError.

    ``parallel`` (default: two or more CPU cores) runs the ``laviplan`` stage in a second process.
    """
    from laviplan.config import ConfigError

    unknown = [s for s in stages or [] if s not in STAGES]
    if unknown:
        raise ConfigError(f"unknown demo stage(s) {unknown}; known: {', '.join(STAGES)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {"seed": seed}
    run = run_record()
    todo = list(stages or STAGES)
    if parallel is None:
        parallel = (os.cpu_count() or 1) >= 2
    side = None
    # One torch thread per stage process: the tiny models gain little from a second thread, and two
    # processes on two cores with two threads each are far slower (oversubscribed OpenMP).
    os.environ.setdefault(ENV, "1")
    if parallel and "laviplan" in todo and len(todo) > 1:
        import torch

        torch.set_num_threads(int(os.environ[ENV]))
        side = _start_side_stage(out, seed, "laviplan")
        todo.remove("laviplan")
    t_all = time.perf_counter()
    try:
        for name in todo:
            t0 = time.perf_counter()
            summary[name] = run_stage(name, out, seed, summary)
            summary.setdefault("seconds", {})[name] = round(time.perf_counter() - t0, 1)
            write_json_atomic(out / "summary.json", {**summary, "run": run})
    except BaseException:
        if side is not None:
            side[0].kill()
        raise
    if side is not None:
        summary["laviplan"], seconds = _finish_side_stage(out, "laviplan", side)
        summary.setdefault("seconds", {})["laviplan"] = seconds
        summary = {"seed": seed, **{k: summary[k] for k in STAGES if k in summary}, "seconds": summary["seconds"]}
    summary["run"] = run
    summary["seconds"]["wall"] = round(time.perf_counter() - t_all, 1)
    write_json_atomic(out / "summary.json", summary)
    print(f"\nsummary: {out / 'summary.json'}")
    return summary


def run_stage(name: str, out: Path, seed: int, summary: dict[str, Any]) -> dict[str, Any]:
    """One demo stage's block: the :mod:`laviplan.pipeline` stage of that name with the demo's
    settings (``configs/demo/<stage>.yaml``, and ``configs/demo/quick.yaml`` under
    ``LAVIPLAN_DEMO_QUICK=1``; :func:`laviplan.pipeline.stage_config.read_stage`). The advice and
    planner stages share one synth-bev scene set (``configs/demo/scenes.yaml``;
    ``LAVIPLAN_DEMO_SCENES=N`` sets its size); ``LAVIPLAN_DEMO_PLANNER_PRETRAIN_STEPS`` /
    ``_RFT_STEPS`` set the planner's steps."""
    from laviplan.pipeline.stage_config import AdvisorStage, LaViPlanStage, PlannerStage, ScenesStage, read_stage

    if name == "rewards":
        from laviplan.demo import rewards

        return rewards.run(out, seed, summary)
    if name == "laviplan":
        from laviplan.pipeline import laviplan

        return laviplan.run(read_stage(LaViPlanStage, "laviplan"), out, seed)
    from laviplan.pipeline.reuse import shared_scenes

    sizes = read_stage(ScenesStage, "scenes").stage
    scenes = shared_scenes(out, seed, int(os.environ.get("LAVIPLAN_DEMO_SCENES", sizes.n)), sizes.image_size)
    if name == "advice":
        from laviplan.pipeline import advisor

        return advisor.run(read_stage(AdvisorStage, "advisor"), out, seed, scenes)
    from laviplan.pipeline import planner

    env = {"pretrain": os.environ.get("LAVIPLAN_DEMO_PLANNER_PRETRAIN_STEPS"),
           "arms": os.environ.get("LAVIPLAN_DEMO_PLANNER_RFT_STEPS")}
    steps = {section: {"train.steps": int(v)} for section, v in env.items() if v}
    block = planner.run(read_stage(PlannerStage, "planner", steps, "LAVIPLAN_DEMO_PLANNER_*_STEPS"), out, seed,
                        scenes, advice=summary.get("advice"))
    summary["joint"] = block["joint"]
    return block


def _start_side_stage(out: Path, seed: int, name: str):
    import sys

    log = out / f"{name}_stage.log"
    (out / f"{name}_result.json").unlink(missing_ok=True)
    print(f"demo: the {name} stage runs in a second process (output: {log})", flush=True)
    cmd = [sys.executable, "-m", "laviplan.demo.one_stage", "--out", str(out), "--seed", str(seed), "--stage", name]
    return spawn_single_threaded(cmd, log), log


def _finish_side_stage(out: Path, name: str, side) -> tuple[dict[str, Any], float]:
    import json

    proc, log = side
    if proc.wait() != 0:
        tail = "".join(Path(log).read_text(errors="replace").splitlines(True)[-20:])
        raise RuntimeError(f"the demo's {name} stage failed (exit {proc.returncode}); the end of {log}:\n{tail}")
    done = json.loads((out / f"{name}_result.json").read_text())
    table = out / name / "table.md"
    if table.is_file():
        print(f"\n{name} stage (second process):\n{table.read_text()}")
    return done["block"], done["seconds"]
