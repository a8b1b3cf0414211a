"""Choose the advisor's curriculum and SIP recipe on development scenes: variants of the reproduce
recipe's ``curriculum`` / ``sip`` sections, each trained from the seed's own tiny model and QA
labels, scored by the advisor's dev gate on synth-bev's ``val`` split (never the test split), with
the CPU seconds each stage took.

    python scripts/sweep_sip_dev.py --runs <a laviplan reproduce out dir> --seeds 0,1,2 \\
        --variants scripts/sip_dev_variants.yaml --out outputs/sweep_sip_dev --jobs 2

``--runs`` is a ``laviplan reproduce`` folder: its ``data/synth_bev/scenes.jsonl`` is the scene file,
and with ``--current-from-runs`` a finished advisor job ``advisor/seed<K>/result.json`` stands for
the ``current`` variant (the shipped recipe) of that seed: its gate record and CPU seconds are read,
not trained again (the job ran the same recipe on the same scenes; the report says which seeds).

Each variant is a set of dotted overrides, section by section (``stage``, ``curriculum``, ``sip``),
of the shipped reproduce recipe (``configs/demo/advisor.yaml`` + ``configs/reproduce.yaml``
``advisor.setup``), so it differs from the recipe in exactly the keys it names. Variants with the
same ``stage`` and ``curriculum`` overrides share one curriculum run per seed (the curriculum reads
no ``sip`` key). Work units, one process and torch thread each, ``--jobs`` at a time:

- ``<out>/seed<K>/qa_template.jsonl`` and ``tiny/``: the perceived teacher's labels of the SIP pool
  and the tiny model, as the advisor stage makes them for seed K (``tiny-<key>/`` for a variant's
  own ``stage.model`` sizes);
- ``<out>/seed<K>/curriculum-<key>/``: the curriculum run and ``record.json`` (steps, CPU s);
- ``<out>/seed<K>/<variant>/``: the SIP run and ``gate.json`` (the gate record, CPU s).

``summary.json`` holds per variant and seed: the gate verdict, the lowest recall of a supported
primitive, dev accuracy with its one-sided 95 % lower bound, the image probe's NLL gap, the
curriculum's steps and the CPU seconds of curriculum + SIP; and the rule:

- keeps the gate: its SIP model passes the gate in every seed (what a recipe cut needs);
- cheaper: its mean curriculum + SIP CPU seconds below ``current``'s (the ratio is reported).

A re-run reuses every finished unit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path
from typing import Any

SECTIONS = ("stage", "curriculum", "sip")


def _curriculum_key(over: dict[str, Any]) -> str:
    """One curriculum run per seed serves every variant with these ``stage`` / ``curriculum`` keys."""
    part = {k: over.get(k) or {} for k in ("stage", "curriculum")}
    return hashlib.blake2b(json.dumps(part, sort_keys=True).encode(), digest_size=4).hexdigest()


def _check(variants: dict[str, Any]) -> None:
    if "current" not in variants or variants["current"]:
        raise SystemExit("the variants need `current: {}` (the shipped recipe) to compare against")
    for name, over in variants.items():
        if name.startswith(("tiny", "curriculum", "qa_template")) or not name.isidentifier():
            raise SystemExit(f"variant {name}: names a seed folder's own file, or is not an identifier")
        bad = sorted(set(over or {}) - set(SECTIONS))
        if bad:
            raise SystemExit(f"variant {name}: unknown section(s) {bad} (known: {', '.join(SECTIONS)})")


def _stage_cfg(over: dict[str, Any], sections=SECTIONS):
    from laviplan.reproduce.config import ReproduceConfig, stage_config

    return stage_config("advisor", ReproduceConfig().advisor.setup, {k: over[k] for k in sections if over.get(k)})


def _current_job(runs: Path, seed: int) -> Path:
    return runs / "advisor" / f"seed{seed}" / "result.json"


def _tiny(folder: Path, cfg) -> Path:
    """The seed's tiny model of ``cfg.stage.model``: ``tiny/`` for the shipped sizes, else ``tiny-<key>/``."""
    model = dict(cfg.stage.model)
    if model == dict(_stage_cfg({}).stage.model):
        return folder / "tiny"
    return folder / f"tiny-{hashlib.blake2b(json.dumps(model, sort_keys=True).encode(), digest_size=4).hexdigest()}"


def prepare_seed(scenes: Path, seed: int, folder: Path, variants: dict[str, Any]) -> None:
    """The seed's QA labels and its tiny model of every variant's sizes, as the advisor stage makes them."""
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm
    from laviplan.pipeline import advisor as stage

    folder.mkdir(parents=True, exist_ok=True)
    if not (folder / "qa_template.jsonl").is_file():
        tmp = folder / "qa_template.jsonl.tmp"
        stage.label_sip_pool(scenes, tmp, seed)
        tmp.replace(folder / "qa_template.jsonl")
    for over in variants.values():
        cfg = _stage_cfg(over)
        tiny = _tiny(folder, cfg)
        if not (tiny / "config.json").is_file():
            build_tiny_vlm(TinyVLMConfig(seed=seed, **cfg.stage.model), tiny)


def run_curriculum(scenes: Path, seed: int, over: dict[str, Any], folder: Path) -> None:
    from laviplan.pipeline import advisor as stage

    run = folder / f"curriculum-{_curriculum_key(over)}"
    if (run / "record.json").is_file():
        return
    cfg = _stage_cfg(over, ("stage", "curriculum"))
    t0 = time.process_time()
    _, record = stage._train_curriculum(cfg, _tiny(folder, cfg), scenes, folder / "qa_template.jsonl", run, seed)
    record = {k: v for k, v in record.items() if k != "heldout_scenes"}
    (run / "record.json").write_text(json.dumps({**record, "cpu_seconds": round(time.process_time() - t0, 1)}))


def run_sip(scenes: Path, seed: int, name: str, over: dict[str, Any], folder: Path) -> None:
    from laviplan.pipeline import advisor as stage
    from laviplan.reproduce.config import ReproduceConfig
    from laviplan.reproduce.systems import advisor_gate

    done = folder / name / "gate.json"
    if done.is_file():
        return
    cfg = _stage_cfg(over)
    curriculum = folder / f"curriculum-{_curriculum_key(over)}"
    start = curriculum / "final" if cfg.stage.curriculum else _tiny(folder, cfg)
    t0 = time.process_time()
    sip = stage._train_sip(cfg, start, scenes, folder / "qa_template.jsonl", folder / name / "sip", seed)
    t1 = time.process_time()
    gate = advisor_gate(ReproduceConfig(), {"sip": str(sip)}, scenes)
    record = json.loads((curriculum / "record.json").read_text()) if cfg.stage.curriculum else {}
    cpu = {"curriculum": record.get("cpu_seconds", 0.0), "sip": round(t1 - t0, 1),
           "gate": round(time.process_time() - t1, 1)}
    done.write_text(json.dumps({"variant": name, "seed": seed, "overrides": over, "gate": gate, "cpu_seconds": cpu,
                                "curriculum_steps": record.get("steps"), "sip_steps": cfg.sip.get("train.max_steps"),
                                "source": "trained"}))
    print(f"seed {seed} {name}: gate {'passed' if gate['passed'] else 'failed ' + '; '.join(gate['failed'])}, "
          f"{cpu}", flush=True)


def _current_from_runs(runs: Path, seed: int) -> dict[str, Any] | None:
    job = _current_job(runs, seed)
    if not job.is_file():
        return None
    res = json.loads(job.read_text())
    advice = json.loads((job.parent / "advice" / "result.json").read_text())
    cpu = res["cpu_seconds"]
    return {"variant": "current", "seed": seed, "overrides": {}, "gate": res["gate"],
            "cpu_seconds": {k: cpu.get(k, 0.0) for k in ("curriculum", "sip", "gate")},
            "curriculum_steps": (advice.get("curriculum") or {}).get("steps"), "source": str(job)}


def _record(out: Path, seed: int, name: str) -> dict[str, Any]:
    path = out / f"seed{seed}" / name / "gate.json"
    if not path.is_file():
        raise SystemExit(f"{path}: missing (run the sweep for seed {seed} first)")
    return json.loads(path.read_text())


def summarise(out: Path, seeds: list[int], variants: list[str]) -> dict[str, Any]:
    rec = {v: {s: _record(out, s, v) for s in seeds} for v in variants}

    def cost(r: dict[str, Any]) -> float:
        return float(r["cpu_seconds"]["curriculum"]) + float(r["cpu_seconds"]["sip"])

    base = sum(cost(rec["current"][s]) for s in seeds) / len(seeds)
    table: dict[str, Any] = {}
    for v in variants:
        rs = [rec[v][s] for s in seeds]
        passed = [bool(r["gate"]["passed"]) for r in rs]
        costs = [round(cost(r), 1) for r in rs]
        mean = sum(costs) / len(costs)
        table[v] = {
            "overrides": rs[0]["overrides"],
            "passed": passed,
            "failed": [r["gate"]["failed"] for r in rs],
            "lowest_recall": [round(min(r["gate"]["classes"]["recall"].values()), 4) for r in rs],
            "accuracy": [r["gate"]["classes"]["accuracy"] for r in rs],
            "accuracy_lower95": [r["gate"]["classes"]["accuracy_lower95"] for r in rs],
            "image_gap": [r["gate"]["image_use"]["completion"]["gap"] for r in rs],
            "curriculum_steps": [r.get("curriculum_steps") for r in rs],
            "cpu_seconds": costs,
            "cpu_mean": round(mean, 1),
            "cpu_vs_current": round(mean / base, 4) if base else None,
            "sources": [r.get("source", "trained") for r in rs],
            "keeps_gate": all(passed),
            "cheaper": mean < base,
        }
    summary = {"seeds": seeds, "split": "val", "dev_scenes": rec["current"][seeds[0]]["gate"].get("dev_scenes"),
               "variants": table,
               "rule": "keeps the gate: the SIP model passes the dev gate in every seed; cheaper: mean curriculum + "
                       "SIP CPU seconds below current's. A recipe cut is taken only if it keeps the gate."}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def _units(seeds: list[int], variants: dict[str, Any], runs: Path, from_runs: bool) -> list[tuple[str, list[str]]]:
    """(unit, the units it needs): curricula first, then every SIP variant."""
    units: list[tuple[str, list[str]]] = []
    for s in seeds:
        keys = {}
        for name, over in variants.items():
            if name == "current" and from_runs and _current_job(runs, s).is_file():
                continue
            if _stage_cfg(over or {}).stage.curriculum:
                keys.setdefault(_curriculum_key(over or {}), name)
        units += [(f"curriculum:{s}:{name}", []) for name in keys.values()]
    for name, over in variants.items():  # variant by variant: the first variants' seeds finish first
        for s in seeds:
            if name == "current" and from_runs and _current_job(runs, s).is_file():
                continue
            need = [u for u, _ in units if u.startswith(f"curriculum:{s}:")
                    and _curriculum_key(variants[u.split(":")[2]] or {}) == _curriculum_key(over or {})]
            units.append((f"sip:{s}:{name}", need))
    return units


def main() -> None:
    import yaml

    from laviplan.reproduce.config import check_dev_runs

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", required=True, type=Path, help="a `laviplan reproduce` folder (its synth-bev scenes)")
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated seeds")
    ap.add_argument("--variants", type=Path, default=Path(__file__).with_name("sip_dev_variants.yaml"))
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--jobs", type=int, default=1, help="units run in parallel, one process and torch thread each")
    ap.add_argument("--current-from-runs", action="store_true",
                    help="read `current` from the finished advisor jobs of --runs where they exist")
    ap.add_argument("--only", help="comma-separated variants of the file to run (current is always one)")
    ap.add_argument("--unit", help=argparse.SUPPRESS)  # one work unit, in its own process
    args = ap.parse_args()
    variants = {k: v or {} for k, v in yaml.safe_load(args.variants.read_text()).items()}
    _check(variants)
    if args.only:
        names = ["current", *[n for n in args.only.split(",") if n != "current"]]
        unknown = [n for n in names if n not in variants]
        if unknown:
            raise SystemExit(f"--only: {', '.join(unknown)} not in {args.variants}")
        variants = {n: variants[n] for n in names}
    seeds = [int(s) for s in args.seeds.split(",")]
    check_dev_runs(args.runs, seeds)  # dev data and seeds only: a recipe choice never reads the confirmatory run
    scenes = args.runs / "data" / "synth_bev" / "scenes.jsonl"
    if not scenes.is_file():
        raise SystemExit(f"{scenes}: no synth-bev scene file in --runs")
    if args.unit:
        kind, seed, name = args.unit.split(":")
        folder = args.out / f"seed{seed}"
        run = run_curriculum if kind == "curriculum" else run_sip
        if kind == "curriculum":
            run(scenes, int(seed), variants[name], folder)
        else:
            run(scenes, int(seed), name, variants[name], folder)
        return
    args.out.mkdir(parents=True, exist_ok=True)
    for s in seeds:
        prepare_seed(scenes, s, args.out / f"seed{s}", variants)
        if "current" in variants and args.current_from_runs and (cur := _current_from_runs(args.runs, s)):
            (args.out / f"seed{s}" / "current").mkdir(exist_ok=True)
            (args.out / f"seed{s}" / "current" / "gate.json").write_text(json.dumps(cur))
    from laviplan.pipeline.record import spawn_single_threaded

    pending, running, done = _units(seeds, variants, args.runs, args.current_from_runs), {}, set()
    while pending or running:
        for unit, needs in list(pending):
            if len(running) >= max(1, args.jobs):
                break
            if not all(n in done for n in needs):
                continue
            cmd = [sys.executable, __file__, "--runs", str(args.runs), "--seeds", args.seeds, "--variants",
                   str(args.variants), "--out", str(args.out), "--unit", unit]  # a unit reads the whole file
            log = args.out / (unit.replace(":", "_") + ".log")
            running[unit] = spawn_single_threaded(cmd, log)
            pending.remove((unit, needs))
        time.sleep(2)
        for unit, proc in list(running.items()):
            if proc.poll() is not None:
                del running[unit]
                if proc.returncode:
                    raise SystemExit(f"{unit} failed (exit {proc.returncode}); see its log in {args.out}")
                done.add(unit)
    summary = summarise(args.out, seeds, list(variants))
    for v, row in summary["variants"].items():
        print(f"{v:28s} gate {row['passed']} lowest recall {row['lowest_recall']} CPU {row['cpu_mean']} "
              f"({row['cpu_vs_current']} of current) keeps gate {row['keeps_gate']}")


if __name__ == "__main__":
    main()
