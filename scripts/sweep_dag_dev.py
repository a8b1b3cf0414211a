"""Choose the advisor's DAG recipe on development scenes: DAG-BAR variants from each seed's SIP model,
scored by greedy all-match on synth-bev's ``val`` split (never the test split).

    python scripts/sweep_dag_dev.py --runs <a laviplan reproduce out dir> --seeds 0,1,2 \
        --variants scripts/dag_dev_variants.yaml --out outputs/sweep_dag_dev --jobs 2

``--runs`` is a finished ``laviplan reproduce`` folder (its ``advisor/seed<K>/advice/sip/final`` models
and ``data/synth_bev/scenes.jsonl``). Each variant is a set of dotted overrides of the shipped
reproduce recipe's ``dag`` section (``configs/reproduce.yaml`` ``advisor.setup``), so every variant
differs from the recipe in exactly the keys it names. Per seed and variant the sweep writes the DAG
run and ``dev.json`` (per-scene dev matches, the logged BAR reward by half, KL), and
``fixed_<model>.json``: the sampled match of SIP and of each variant on the same fixed DAG-pool
prompts (the training reward, measured on fixed prompts: the logged one is 6 readings of 16
different samples per run); a re-run reuses them.
``summary.json`` holds, per variant: dev all-match per seed, the difference against SIP per seed,
the difference against ``current`` with its seed-level interval (a crossed seed x scene t
interval, df capped at k - 1), and the selection rule:

- eligible: the training reward on the fixed prompts rises over SIP's in every seed, and dev
  all-match is not below SIP's in any seed;
- wins: eligible, and its interval against ``current`` excludes 0 on the better side.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any


def _dev_rows(scenes: Path, n: int) -> list[dict[str, Any]]:
    from laviplan.reproduce.systems import _advisor_rows

    return _advisor_rows(scenes, "val")[:n]


def _answer(model: Path, rows: list[dict[str, Any]]) -> dict[str, Any]:
    from laviplan.actions import parse_action
    from laviplan.answers import read_action
    from laviplan.eval.advice import advise_scenes
    from laviplan.eval.generate import GenerationConfig

    comps = advise_scenes(str(model), rows, GenerationConfig(batch_size=20, max_new_tokens=64))
    pred = [read_action(c) for c in comps]
    gold = [parse_action(r["primitive"]) for r in rows]
    return {"ids": [r["id"] for r in rows], "match": [float(p == g) for p, g in zip(pred, gold)],
            "parsed": [p is not None for p in pred]}


def _sampled_match(model: Path, rows: list[dict[str, Any]], generations: int, max_new_tokens: int,
                   seed: int) -> dict[str, Any]:
    """The policy's training reward on fixed prompts: the share of its samples (temperature 1, as
    DAG samples) whose primitive is the logged one (BAR without the format term), per prompt."""
    from laviplan.actions import parse_action
    from laviplan.answers import read_action
    from laviplan.eval.advice import advise_scenes
    from laviplan.eval.generate import GenerationConfig

    gen = GenerationConfig(batch_size=32, max_new_tokens=max_new_tokens, do_sample=True, temperature=1.0, seed=seed)
    comps = advise_scenes(str(model), [r for r in rows for _ in range(generations)], gen)
    gold = [parse_action(r["primitive"]) for r in rows]
    per = [sum(read_action(c) == gold[i] for c in comps[i * generations : (i + 1) * generations]) / generations
           for i in range(len(rows))]
    return {"ids": [r["id"] for r in rows], "sampled_match": per, "generations": generations}


def _run_record(run_dir: Path) -> dict[str, Any]:
    """What the DAG run did (:func:`laviplan.pipeline.advisor._diagnostics`: steps, KL, groups
    without reward spread), and its logged BAR reward by half."""
    from laviplan.pipeline.advisor import _diagnostics

    d = _diagnostics(run_dir)
    rows = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines() if x.strip()]
    bar = [r.get("train/rewards/binary_alignment_reward/mean") for r in rows if "train/loss" in r]
    half = max(1, len(bar) // 2)
    first, second = ([x for x in part if x is not None] for part in (bar[:half], bar[half:]))
    rise = sum(second) / len(second) - sum(first) / len(first) if first and second else None
    return {"steps": d["steps"], "bar_rise": rise, "kl_mean": d["kl_mean"],
            "frac_reward_zero_std": d["frac_reward_zero_std_mean"]}


def run_seed(runs: Path, seed: int, variants: dict[str, dict[str, Any]], out: Path, dev_scenes: int,
             fixed_prompts: int = 64, controls: tuple[str, ...] = (), control_lr: float | None = None) -> None:
    """Every variant of one seed (reusing what a previous run finished), the equal-budget control
    of each variant in ``controls`` (the SIP model trained on the decision rows of the DAG-pool
    prompts that variant's run visited, for its steps, at the shipped ``stage.control_lr``), then
    the sampled match of SIP and of every variant on the first ``fixed_prompts`` prompts of the
    DAG pool (DAG's own training prompts; the same prompts, samples and seed for every model).
    ``control_lr`` trains the controls at that lr instead (folders ``control_<variant>@lr<lr>``)."""
    from laviplan.pipeline import advisor as stage
    from laviplan.reproduce.config import ReproduceConfig, stage_config
    from laviplan.train.rft import run_rft

    scenes = runs / "data" / "synth_bev" / "scenes.jsonl"
    sip = runs / "advisor" / f"seed{seed}" / "advice" / "sip" / "final"
    if not sip.is_dir():
        raise SystemExit(f"{sip}: no SIP model of seed {seed} in --runs")
    rows = _dev_rows(scenes, dev_scenes)
    folder = out / f"seed{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    if not (folder / "sip_dev.json").is_file():
        (folder / "sip_dev.json").write_text(json.dumps(_answer(sip, rows)))
    setup = ReproduceConfig().advisor.setup
    for name, over in variants.items():
        done = folder / name / "dev.json"
        if done.is_file():
            continue
        t0 = time.process_time()
        cfg = stage_config("advisor", setup, {"dag": over})
        dag = stage._dag_config(cfg, "dag_bar", sip, scenes, folder / name, seed)
        run_rft(dag)
        result = {"variant": name, "overrides": over, "seed": seed, **_run_record(folder / name),
                  **_answer(folder / name / "final", rows), "cpu_seconds": round(time.process_time() - t0, 1),
                  "lr": dag.train.lr, "lr_scheduler": dag.train.lr_scheduler, "beta": dag.grpo.beta,
                  "num_generations": dag.grpo.num_generations, "max_steps": dag.train.max_steps}
        done.write_text(json.dumps(result))
        print(f"seed {seed} {name}: dev all-match {sum(result['match']) / len(result['match']):.3f}, "
              f"BAR rise {result['bar_rise']}, {result['cpu_seconds']} CPU s", flush=True)
    for name in controls:
        run = folder / (f"control_{name}" + ("" if control_lr is None else f"@lr{control_lr:g}"))
        done = run / "dev.json"
        if done.is_file():
            continue
        t0 = time.process_time()
        lr = {} if control_lr is None else {"stage": {"control_lr": control_lr}}  # else the shipped control_lr
        cfg = stage_config("advisor", setup, {"dag": variants[name], **lr})
        qa_dag = folder / "qa_template_dag.jsonl"
        if not qa_dag.is_file():
            stage.label_dag_pool(scenes, qa_dag)
        final = stage._train_same_steps(cfg, sip, scenes, qa_dag, run, seed, dag_dir=folder / name)
        steps = int(json.loads((final.parent / "metrics.json").read_text())["train/steps"])
        result = {"control_of": name, "seed": seed, "steps": steps, "lr": control_lr, **_answer(final, rows),
                  "cpu_seconds": round(time.process_time() - t0, 1)}
        done.write_text(json.dumps(result))
        print(f"seed {seed} control of {name} ({run.name}): {steps} steps, dev all-match "
              f"{sum(result['match']) / len(result['match']):.3f}", flush=True)
    if not fixed_prompts:
        return
    from types import SimpleNamespace

    from laviplan.data.advice import dag_prompt_rows, load_scene_split

    pool = dag_prompt_rows(*load_scene_split(SimpleNamespace(annotations=str(scenes), images_root=None), "dag"))
    pool = pool[:fixed_prompts]
    dag = stage._dag_config(stage_config("advisor", setup), "dag_bar", sip, scenes, folder / "current", seed)
    g, tokens = dag.grpo.num_generations, dag.grpo.max_completion_length
    for name, model in [("sip", sip), *[(v, folder / v / "final") for v in variants]]:
        done = folder / f"fixed_{name}.json"
        if not done.is_file():
            done.write_text(json.dumps(_sampled_match(model, pool, g, tokens, seed)))


def summarise(out: Path, seeds: list[int], variants: list[str]) -> dict[str, Any]:
    import numpy as np

    from laviplan.metrics.inference import crossed_interval

    sip = {s: json.loads((out / f"seed{s}" / "sip_dev.json").read_text()) for s in seeds}

    def fixed(s: int, name: str) -> float | None:
        p = out / f"seed{s}" / f"fixed_{name}.json"
        return float(np.mean(json.loads(p.read_text())["sampled_match"])) if p.is_file() else None

    res = {v: {s: json.loads((out / f"seed{s}" / v / "dev.json").read_text()) for s in seeds} for v in variants}
    table: dict[str, Any] = {}
    for v in variants:
        m = np.array([res[v][s]["match"] for s in seeds])
        cur = np.array([res["current"][s]["match"] for s in seeds])
        base = np.array([sip[s]["match"] for s in seeds])
        vs_sip = [float((m[i] - base[i]).mean()) for i in range(len(seeds))]
        rises = [None if fixed(s, v) is None else fixed(s, v) - fixed(s, "sip") for s in seeds]
        eligible = all(r is not None and r > 0 for r in rises) and all(d >= 0 for d in vs_sip)
        vs_cur = crossed_interval(m - cur) if v != "current" else None
        wins = bool(eligible and vs_cur and vs_cur["ci95"][0] is not None and vs_cur["ci95"][0] > 0)
        control, probes = None, {}
        names = {p.name for s in seeds for p in (out / f"seed{s}").glob(f"control_{v}@lr*")}
        for name in [f"control_{v}", *sorted(names)]:
            ctrl = [out / f"seed{s}" / name / "dev.json" for s in seeds]
            if not all(p.is_file() for p in ctrl):
                continue
            recs = [json.loads(p.read_text()) for p in ctrl]
            c = np.array([r["match"] for r in recs])
            row = {"dev_all_match": [round(float(x), 4) for x in c.mean(1)],
                   "vs_sip": [round(float((c[i] - base[i]).mean()), 4) for i in range(len(seeds))],
                   "steps": [r["steps"] for r in recs],
                   "variant_vs_control": crossed_interval(m - c)}
            if name == f"control_{v}":
                control = row
            else:  # a probe of the control's own lr: not the equal-budget control
                probes[name.split("@", 1)[1]] = row
        table[v] = {"overrides": res[v][seeds[0]]["overrides"],
                    "dev_all_match": [round(float(x), 4) for x in m.mean(1)], "mean": round(float(m.mean()), 4),
                    "vs_sip": [round(x, 4) for x in vs_sip],
                    "fixed_prompt_reward": [None if fixed(s, v) is None else round(fixed(s, v), 4) for s in seeds],
                    "fixed_prompt_rise": [None if r is None else round(r, 4) for r in rises],
                    "logged_bar_rise": [None if (r := res[v][s]["bar_rise"]) is None else round(r, 4) for s in seeds],
                    "kl_mean": [res[v][s]["kl_mean"] for s in seeds],
                    "frac_reward_zero_std": [res[v][s]["frac_reward_zero_std"] for s in seeds],
                    "parse_rate": [round(float(np.mean(res[v][s]["parsed"])), 4) for s in seeds],
                    "cpu_seconds": [res[v][s]["cpu_seconds"] for s in seeds],
                    "vs_current": vs_cur, "eligible": eligible, "wins": wins, "control": control,
                    "control_lr_probes": probes}
    summary = {"seeds": seeds, "dev_scenes": len(sip[seeds[0]]["match"]), "split": "val",
               "sip_dev_all_match": [round(float(np.mean(sip[s]["match"])), 4) for s in seeds],
               "sip_fixed_prompt_reward": [fixed(s, "sip") for s in seeds],
               "variants": table,
               "rule": "eligible: the training reward on fixed DAG-pool prompts (sampled match, temperature 1) rises "
                       "over SIP's in every seed, and dev all-match >= SIP's in every seed; "
                       "wins: eligible and the crossed seed x scene 95 % interval against current excludes 0 above"}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def main() -> None:
    import yaml

    from laviplan.reproduce.config import check_dev_runs

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", required=True, type=Path, help="a finished `laviplan reproduce` folder")
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (their SIP models must exist)")
    ap.add_argument("--variants", type=Path, default=Path(__file__).with_name("dag_dev_variants.yaml"))
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--dev-scenes", type=int, default=300, help="the first N prompts of the val split")
    ap.add_argument("--fixed-prompts", type=int, default=64,
                    help="DAG-pool prompts on which each model's sampled training reward is measured (0: none)")
    ap.add_argument("--controls", default="",
                    help="comma-separated variants whose equal-budget control (SIP + the same steps of decision "
                         "rows of the prompts the variant visited) is trained and compared")
    ap.add_argument("--control-lr", type=float, default=None,
                    help="train the --controls at this lr instead of the shipped control_lr (a probe: folders control_<v>@lr<x>)")
    ap.add_argument("--jobs", type=int, default=1, help="seeds run in parallel, one process and torch thread each")
    args = ap.parse_args()
    variants = yaml.safe_load(args.variants.read_text())
    if "current" not in variants:
        raise SystemExit(f"{args.variants}: needs a `current` variant (the shipped recipe) to compare against")
    seeds = [int(s) for s in args.seeds.split(",")]
    check_dev_runs(args.runs, seeds)  # dev data and seeds only: a recipe choice never reads the confirmatory run
    controls = tuple(c for c in args.controls.split(",") if c)
    if unknown := [c for c in controls if c not in variants]:
        raise SystemExit(f"--controls: {', '.join(unknown)} not in {args.variants}")
    args.out.mkdir(parents=True, exist_ok=True)
    if len(seeds) == 1 or args.jobs <= 1:
        for s in seeds:
            run_seed(args.runs, s, variants, args.out, args.dev_scenes, args.fixed_prompts, controls, args.control_lr)
    else:
        from laviplan.pipeline.record import run_per_seed

        run_per_seed(lambda seed: [sys.executable, __file__, "--runs", str(args.runs), "--seeds", str(seed),
                                   "--variants", str(args.variants), "--out", str(args.out), "--dev-scenes",
                                   str(args.dev_scenes), "--fixed-prompts", str(args.fixed_prompts),
                                   "--controls", args.controls,
                                   *(["--control-lr", str(args.control_lr)] if args.control_lr is not None else [])],
                     seeds, args.jobs, args.out)
    if len(seeds) > 1:
        summary = summarise(args.out, seeds, list(variants))
        for v, row in summary["variants"].items():
            ci = row["vs_current"]["ci95"] if row["vs_current"] else None
            vs_ctrl = row["control"]["variant_vs_control"]["ci95"] if row["control"] else None
            print(f"{v:26s} dev all-match {row['mean']:.3f} per seed {row['dev_all_match']} vs SIP {row['vs_sip']} "
                  f"reward rise {row['fixed_prompt_rise']} vs current {ci} eligible {row['eligible']} wins {row['wins']}"
                  + (f" vs its control {vs_ctrl}" if row["control"] else ""))


if __name__ == "__main__":
    main()
