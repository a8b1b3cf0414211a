"""Run every (system, seed) job as its own process, then build the report.

Layout of ``DIR``::

    config.yaml                       the resolved ReproduceConfig
    data/synth_road/, data/synth_bev/ the shared datasets (generated once, stamped)
    <system>/seed<k>/result.json      one job's per-scene values, gate and diagnostics (stamped)
    <system>/seed<k>.log              its output (data/<name>.log for a dataset)
    reproduce.json, reproduce.md, reproduce_<system>.png

A job whose ``result.json`` carries a stamp of the same seed, sizes and code is reused (a killed
``reproduce`` resumes with the jobs it had not finished); any code change recomputes it. Jobs run
``jobs`` at a time, each a process with one torch thread (on 2 shared cores, one thread per
process is faster than two threads in one). The datasets are jobs too: synth-road and synth-bev
are generated side by side, a LaViPlan job starts as soon as synth-road is there (while synth-bev
is still being drawn), an advisor job waits for synth-bev and a planner job for its seed's advisor
(it asks that advisor for advice). A failed job is reported with its log; the others go on.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path
from typing import Any

from laviplan.config import ConfigError, dump_config, write_json_atomic, write_text_atomic
from laviplan.pipeline.record import spawn_single_threaded
from laviplan.reproduce.config import SYSTEMS, ReproduceConfig

__all__ = ["run_reproduce", "run_job", "prepare_data", "prepare_dataset", "check_sizes", "job_folder", "data_paths", "DATASETS"]


def job_folder(out: Path, system: str, seed: int) -> Path:
    return Path(out) / system / f"seed{seed}"


def data_paths(out: Path) -> dict[str, Path]:
    """The shared datasets of a reproduce folder: the synth-road folder and the synth-bev scenes file."""
    return {"synth_road": Path(out) / "data" / "synth_road",
            "synth_bev": Path(out) / "data" / "synth_bev" / "scenes.jsonl"}


def _sizes(cfg: ReproduceConfig, system: str) -> dict[str, Any]:
    """What a job's result depends on besides its seed and the code."""
    shared = {"data_seed": cfg.data_seed, "gate": cfg.gate.model_dump()}
    if system == "laviplan":
        return {**shared, "laviplan": cfg.laviplan.model_dump()}
    bev = {"bev_scenes": cfg.bev_scenes, "bev_image_size": cfg.bev_image_size}
    if system == "advisor":
        return {**shared, **bev, "advisor": cfg.advisor.model_dump()}
    return {**shared, **bev, "advisor": cfg.advisor.model_dump(), "planner": cfg.planner.model_dump()}


#: The shared datasets, as jobs: name -> the systems that need it.
DATASETS = {"synth_road": ("laviplan",), "synth_bev": ("advisor", "planner")}


def _road_config(cfg: ReproduceConfig):
    from laviplan.data.synth.road import SynthRoadConfig
    from laviplan.reproduce.config import stage_config

    s = stage_config("laviplan", cfg.laviplan.setup).stage
    n, held = cfg.laviplan.scenes, cfg.laviplan.test_scenes + cfg.laviplan.dev_scenes
    # the val file is exactly the test + dev scenes; scene i is the same whatever n, so raising
    # dev_scenes (with scenes) appends dev scenes and leaves the train split and the test scenes as they were
    return SynthRoadConfig(n=n, seed=cfg.data_seed, width=s.width, height=s.height,
                           val_fraction=min(held / n, 0.999))


def check_sizes(cfg: ReproduceConfig) -> None:
    """ConfigError before any job if the synth-road scenes cannot hold the test and dev scenes and
    leave a train split of at least as many scenes again."""
    if "laviplan" not in cfg.systems:
        return
    need = cfg.laviplan.test_scenes + cfg.laviplan.dev_scenes
    if cfg.laviplan.scenes < 2 * need:
        raise ConfigError(f"laviplan.test_scenes + laviplan.dev_scenes = {need} held-out scenes need "
                          f"laviplan.scenes >= {2 * need} (a train split at least as large), got {cfg.laviplan.scenes}")
    road = _road_config(cfg)
    n_val = int(round(road.n * road.val_fraction))
    if n_val != need:  # guards the rounding of the fraction
        raise ConfigError(f"laviplan.scenes={road.n}: the synth-road val file would hold {n_val} scenes, "
                          f"not the {need} test + dev scenes")


def prepare_dataset(cfg: ReproduceConfig, out: Path, name: str) -> Path:
    """One shared dataset (``synth_road`` for LaViPlan, ``synth_bev`` for the advisor and the
    planner), generated unless a stamped copy of the same sizes is there."""
    from laviplan.pipeline.reuse import reusable, write_stamp

    if name == "synth_road":
        from laviplan.data.synth.road import generate_road_dataset

        road = _road_config(cfg)
        folder = data_paths(out)["synth_road"]
        if not reusable(folder, cfg.data_seed, road.model_dump(), "the synth-road scenes"):
            print(f"reproduce: synth-road, {road.n} scenes", flush=True)
            generate_road_dataset(folder, road, progress=False)
            write_stamp(folder, cfg.data_seed, road.model_dump())
        return folder
    if name == "synth_bev":
        from laviplan.data.synth.bev import synth_bev

        sizes = {"n": cfg.bev_scenes, "image_size": cfg.bev_image_size}
        folder = data_paths(out)["synth_bev"].parent
        if not reusable(folder, cfg.data_seed, sizes, "the synth-bev scenes"):
            print(f"reproduce: synth-bev, {cfg.bev_scenes} scenes", flush=True)
            synth_bev(folder, n=cfg.bev_scenes, seed=cfg.data_seed, image_size=cfg.bev_image_size, progress=False)
            write_stamp(folder, cfg.data_seed, sizes)
        return folder / "scenes.jsonl"
    raise ConfigError(f"unknown dataset {name!r}; known: {', '.join(DATASETS)}")


def prepare_data(cfg: ReproduceConfig, out: Path) -> dict[str, Path]:
    """Every shared dataset the configured systems need, in this process, one after the other."""
    check_sizes(cfg)
    return {name: prepare_dataset(cfg, out, name) for name, users in DATASETS.items()
            if any(s in cfg.systems for s in users)}


def run_job(cfg: ReproduceConfig, out: Path, system: str, seed: int) -> dict[str, Any]:
    """One job, in this process: reuse its stamped result or compute and stamp it (a dataset job
    generates its dataset unless a stamped copy is there, and returns ``{}``)."""
    if system in DATASETS:
        prepare_dataset(cfg, out, system)
        return {}
    import torch

    from laviplan.pipeline.reuse import code_version, stamp_for
    from laviplan.reproduce import systems

    torch.set_num_threads(1)
    folder = job_folder(out, system, seed)
    result_file = folder / "result.json"
    stamp = json.loads(json.dumps(stamp_for(seed, _sizes(cfg, system))))
    if result_file.is_file():
        old = json.loads(result_file.read_text())
        if old.get("stamp") == stamp:
            print(f"reproduce: reusing {system} seed {seed} (same sizes and code {code_version()})")
            return old
    data = data_paths(out)
    if system == "laviplan":
        result = systems.run_laviplan(cfg, seed, folder, data["synth_road"])
    elif system == "advisor":
        result = systems.run_advisor(cfg, seed, folder, data["synth_bev"])
    elif system == "planner":
        advisor = json.loads((job_folder(out, "advisor", seed) / "result.json").read_text())
        result = systems.run_planner(cfg, seed, folder, data["synth_bev"], Path(advisor["models"]["dag_bar"]))
    else:
        raise ConfigError(f"unknown system {system!r}; known: {', '.join(SYSTEMS)}")
    result["stamp"] = stamp
    write_json_atomic(result_file, result)
    return result


def _jobs(cfg: ReproduceConfig) -> list[tuple[str, int]]:
    """Every job, in report order."""
    order = [s for s in SYSTEMS if s in cfg.systems]
    return [(system, seed) for system in order for seed in cfg.seeds]


def _schedule(cfg: ReproduceConfig) -> list[tuple[str, int]]:
    """Start order: the datasets side by side, then the two long VLM systems alternating seed by
    seed, planners (which wait for their seed's advisor) last."""
    data = [(name, cfg.data_seed) for name, users in DATASETS.items() if any(s in cfg.systems for s in users)]
    first = [(system, seed) for seed in cfg.seeds for system in ("advisor", "laviplan") if system in cfg.systems]
    return data + first + [("planner", seed) for seed in cfg.seeds if "planner" in cfg.systems]


def _needs(job: tuple[str, int], data_seed: int) -> list[tuple[str, int]]:
    """The jobs that must have finished before ``job`` starts."""
    system, seed = job
    data = [(name, data_seed) for name, users in DATASETS.items() if system in users]
    return data + ([("advisor", seed)] if system == "planner" else [])


def _log(out: Path, job: tuple[str, int]) -> Path:
    system, seed = job
    return out / "data" / f"{system}.log" if system in DATASETS else out / system / f"seed{seed}.log"


def run_reproduce(cfg: ReproduceConfig, out: Path, report_only: bool = False) -> dict[str, Any]:
    """Every job (``cfg.jobs`` processes at a time), then ``reproduce.json`` / ``.md`` / PNGs.

    ``report_only``: run no job; rebuild the report from the ``result.json`` files in ``out``
    (whatever code wrote them: the report lists each job's code version).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if report_only:
        done = {job: 0.0 for job in _jobs(cfg) if (job_folder(out, *job) / "result.json").is_file()}
        if not done:
            raise ConfigError(f"--report-only: no job result in {out}")
        old = out / "reproduce.json"
        before = json.loads(old.read_text()) if old.is_file() else {}
        # the run's own timing and config hash: the recipe files may have changed since it ran
        frozen = (before["config_hash"], before["config_files"]) if "config_files" in before else None
        return _report(cfg, out, done, {}, t0, timing=before.get("seconds"), frozen=frozen)
    check_sizes(cfg)
    write_text_atomic(out / "config.yaml", dump_config(cfg))
    pending, running, done, failed = _schedule(cfg), {}, {}, {}
    while pending or running:
        for job in list(pending):
            if len(running) >= cfg.jobs:
                break
            needs = _needs(job, cfg.data_seed)
            if any(n in failed for n in needs):
                pending.remove(job)
                failed[job] = f"{' and '.join(f'{n[0]} {n[1]}' for n in needs if n in failed)} failed"
                continue
            if not all(n in done for n in needs):
                continue
            system, seed = job
            log = _log(out, job)
            log.parent.mkdir(parents=True, exist_ok=True)
            cmd = [sys.executable, "-m", "laviplan.reproduce.job", "--out", str(out), "--system", system, "--seed", str(seed)]
            print(f"reproduce: start {system} {'data' if system in DATASETS else 'seed'} {seed} (log {log})", flush=True)
            running[job] = (spawn_single_threaded(cmd, log), time.perf_counter())
            pending.remove(job)
        time.sleep(1.0)
        for job, (proc, started) in list(running.items()):
            if proc.poll() is None:
                continue
            del running[job]
            took = time.perf_counter() - started
            if proc.returncode == 0:
                done[job] = took
                print(f"reproduce: {job[0]} {job[1]} done in {took:.0f} s", flush=True)
            else:
                failed[job] = f"exit {proc.returncode}; see {_log(out, job)}"
                print(f"reproduce: {job[0]} {job[1]} FAILED ({failed[job]})", flush=True)
    return _report(cfg, out, done, failed, t0)


def _config_hash(cfg: ReproduceConfig) -> tuple[str, list[str]]:
    """sha256 (16 hex) of the fully resolved protocol and of the bytes of every recipe file it reads
    (:func:`~laviplan.reproduce.config.recipe_files`, named relative to ``configs/``), and those names."""
    from laviplan.pipeline.stage_config import configs_dir
    from laviplan.reproduce.config import recipe_files

    h = hashlib.sha256(json.dumps(cfg.model_dump(mode="json"), sort_keys=True).encode())
    root, names = configs_dir().resolve(), []
    for f in recipe_files(cfg):
        name = f.relative_to(root).as_posix() if f.is_relative_to(root) else str(f)
        h.update(b"\0" + name.encode() + b"\0" + f.read_bytes())
        names.append(name)
    return h.hexdigest()[:16], names


def _baselines(cfg: ReproduceConfig, out: Path, results: dict[str, Any]) -> dict[str, Any]:
    """The advisor's baselines on the same test scenes (:mod:`laviplan.reproduce.baselines`): the
    text-only lookup and the image probe with true and shuffled images."""
    from laviplan.reproduce.baselines import advisor_baselines

    scenes = data_paths(out)["synth_bev"]
    if "advisor" in results and scenes.is_file():
        return advisor_baselines(scenes)
    return {}


def _name(job: tuple[str, int]) -> str:
    return f"data/{job[0]}" if job[0] in DATASETS else f"{job[0]}/seed{job[1]}"


def _report(cfg: ReproduceConfig, out: Path, done: dict, failed: dict, t0: float,
            timing: dict[str, Any] | None = None, frozen: tuple[str, list[str]] | None = None) -> dict[str, Any]:
    """Claims, context, gate and diagnostics of the finished jobs. ``timing``: the seconds of the
    run that computed the jobs (a report-only rebuild keeps them and says so); ``frozen``: its
    config hash and files (else computed now)."""
    from laviplan.reproduce.report import (
        build_claims,
        build_context,
        cpu_table,
        draw_system,
        format_markdown,
        planner_trends,
    )

    results: dict[str, dict[int, dict[str, Any]]] = {}
    for system, seed in _jobs(cfg):
        f = job_folder(out, system, seed) / "result.json"
        if (system, seed) in done and f.is_file():
            results.setdefault(system, {})[seed] = json.loads(f.read_text())
    claims, skipped = build_claims(results, cfg.n_boot, cfg.primary, pct_cap=cfg.laviplan.pct_cap)
    diagnostics = {system: {str(seed): r["diagnostics"] for seed, r in per.items()} for system, per in results.items()}
    from laviplan.pipeline.record import run_record

    config_hash, config_files = frozen or _config_hash(cfg)
    report = {
        "run": run_record("laviplan reproduce"),
        # the fully resolved configuration that produced the jobs (seeds, data_seed, sizes, primaries)
        # and the recipe files it reads
        "config_hash": config_hash,
        "config_files": config_files,
        "data_seed": cfg.data_seed,
        "seeds": cfg.seeds,
        # neither data_seed nor a seed was used for a recipe choice (dev_data_seed, dev_seeds)
        "confirmatory": cfg.confirmatory(),
        "n_boot": cfg.n_boot,
        "primary": cfg.primary,
        "claims": claims,
        "skipped": skipped,
        "context": build_context(results, cfg.n_boot),
        "gate": {system: {str(seed): r["gate"] for seed, r in per.items() if r.get("gate")}
                 for system, per in results.items() if system != "planner"},
        "diagnostics": diagnostics,
        "arms": {system: {str(seed): r.get("arms") for seed, r in per.items()} for system, per in results.items()},
        "test_scenes": {system: {str(seed): len(next(iter(r["scenes"].values()))) for seed, r in per.items()}
                        for system, per in results.items()},
        "planner_trends": planner_trends(diagnostics.get("planner", {})),
        "baselines": _baselines(cfg, out, results),
        "failed": {_name(job): why for job, why in failed.items()},
        "seconds": timing or {"total": round(time.perf_counter() - t0, 1),
                              "jobs": {_name(job): round(t, 1) for job, t in done.items()}},
        "report_only": timing is not None,
        "jobs": cfg.jobs,
        "code": {f"{s}/seed{k}": r.get("stamp", {}).get("code") for s, per in results.items() for k, r in per.items()},
        "job_seconds": {f"{s}/seed{k}": r.get("seconds") for s, per in results.items() for k, r in per.items()},
        "cpu_seconds": cpu_table(results),
    }
    write_json_atomic(out / "reproduce.json", report)
    write_text_atomic(out / "reproduce.md", "# laviplan reproduce\n\n" + format_markdown(report))
    for system in results:
        draw_system(report, system, out / f"reproduce_{system}.png")
    print("\n" + format_markdown(report))
    print(f"reproduce: {out / 'reproduce.json'} ({report['seconds']['total']:.0f} s)")
    return report
