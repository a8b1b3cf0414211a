"""Choose the PDMS-reward head's GRPO recipe on development scenes: variants of the reproduce
planner's ``rft_pdms`` arm from each seed's reference head, scored by PDMS on synth-bev's ``val``
split (never the test split).

    python scripts/sweep_planner_dev.py --runs <a laviplan reproduce out dir> --seeds 0,1,2,3,4 \
        --variants scripts/planner_dev_variants.yaml --out outputs/sweep_planner_dev --jobs 2

``--runs`` is a ``laviplan reproduce`` folder: its ``data/synth_bev/scenes.jsonl`` and, where a
planner job finished, ``planner/seed<K>/planner/pretrain/model`` (the reference). A seed without
one gets its reference pretrained here with the reproduce recipe (the same config). Each variant
is a set of dotted overrides of the reproduce recipe's ``rft_pdms`` section (``configs/demo/planner.yaml``
+ ``configs/reproduce.yaml`` ``planner.setup``), so a variant differs from the shipped arm in exactly
the keys it names. Every variant also gets its equal-budget control: the same BC updates (scenes,
timesteps, noise, and with ``bc_weight_beaten`` the per-scene weights), no policy gradient, the
variant's per-step lr replayed.

Per seed the sweep writes each run, ``dev_<run>.json`` (per-scene dev PDMS under two advice sources:
``expert``, each val scene's logged primitive, the input the arms trained with, an oracle; and
``none``), and the reference's. ``summary.json`` holds, per variant, dev PDMS per seed, the
difference against ``current`` and against its control with seed-level intervals (crossed seed x
scene t, df capped at k - 1), the tracked training reward's rise, and the rule fixed before the run:
a variant **wins** only if its interval against ``current`` on dev PDMS with the expert advice
excludes 0 above and its mean with no advice is not lower; otherwise ``current`` stays.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

ADVICE = ("expert", "none")


def _cfgs(runs: Path, seed: int, over: dict[str, Any], folder: Path):
    """The reference's config and the variant's rft_pdms config (output in ``folder``)."""
    from laviplan.pipeline.planner import _configs
    from laviplan.reproduce.config import ReproduceConfig, stage_config

    cfg = stage_config("planner", ReproduceConfig().planner.setup, {"rft_pdms": over})
    pre, arms = _configs(folder, runs / "data" / "synth_bev" / "scenes.jsonl", seed, cfg)
    return pre, arms["rft_pdms"]


def _control(arm, run_dir: Path):
    """The variant's equal-budget control: its config without the policy gradient, replaying its lr."""
    from laviplan.train.diffusion_config import DiffusionRFTConfig

    d = arm.model_dump()
    d["name"], d["output_dir"] = f"{d['name']}_control", str(run_dir)
    d["train"].update(policy_gradient=False, lr_replay=str(Path(arm.output_dir)))
    return DiffusionRFTConfig.model_validate(d)


def _score(model: Path, scenes: list[Any], seed: int) -> dict[str, Any]:
    from laviplan.eval.planner import load_advice, plan_scenes, score_planner

    out: dict[str, Any] = {"ids": [s.token for s in scenes]}
    for advice in ADVICE:
        actions, _ = load_advice(advice, scenes)
        res = score_planner(scenes, plan_scenes(model, scenes, actions, seed=seed), actions)
        out[advice] = [r["pdms"] for r in res["scenes"]]
        out[f"{advice}_collision_rate"] = res["metrics"]["collision_rate"]
    return out


def _rise(run_dir: Path) -> dict[str, Any]:
    from laviplan.train.diffusion import track_trend

    tr = track_trend(run_dir, "track/reward")
    return {"slope": tr["slope"], "ci95": tr["ci95"], "first": tr["first"], "last": tr["last"],
            "rises": bool(tr["ci95"][0] is not None and tr["ci95"][0] > 0)}


def run_seed(runs: Path, seed: int, variants: dict[str, dict[str, Any]], out: Path) -> None:
    """The reference (reused from --runs, else pretrained here), every variant and its control, and
    their dev scores (reusing what a previous run finished)."""
    from laviplan.models.diffusion_inputs import load_scenes
    from laviplan.train.diffusion import run_diffusion_pretrain, run_diffusion_rft

    scenes_path = runs / "data" / "synth_bev" / "scenes.jsonl"
    folder = out / f"seed{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    dev = load_scenes(scenes_path, split="val")
    ref = runs / "planner" / f"seed{seed}" / "planner" / "pretrain" / "model"
    if not ref.is_dir():
        pre, _ = _cfgs(runs, seed, {}, folder)
        ref = folder / "pretrain" / "model"
        if not ref.is_dir():
            t0 = time.process_time()
            run_diffusion_pretrain(pre)
            (folder / "pretrain_cpu.json").write_text(json.dumps({"cpu_seconds": round(time.process_time() - t0, 1)}))
    if not (folder / "dev_reference.json").is_file():
        (folder / "dev_reference.json").write_text(json.dumps({"model": str(ref), **_score(ref, dev, seed)}))
    for name, over in variants.items():
        _, arm = _cfgs(runs, seed, over, folder)
        arm.init_from = str(ref)
        arm.output_dir = str(folder / name)
        for run, cfg in ((name, arm), (f"{name}_control", None)):
            done = folder / f"dev_{run}.json"
            if done.is_file():
                continue
            cfg = cfg or _control(arm, folder / run)
            t0 = time.process_time()
            run_diffusion_rft(cfg)
            rec = {"run": run, "variant": name, "overrides": over, "seed": seed,
                   "cpu_seconds": round(time.process_time() - t0, 1), "config": cfg.model_dump(mode="json")["train"]}
            if cfg.train.policy_gradient:
                rec["track"] = _rise(folder / run)
                metrics = json.loads((folder / run / "metrics.json").read_text())
                rec.update({k.split("/", 1)[1]: metrics[k] for k in ("train/kl", "train/beats_log",
                                                                     "train/varying_groups", "train/bc_weight")
                            if k in metrics})
            rec.update(_score(folder / run / "model", dev, seed))
            done.write_text(json.dumps(rec))
            print(f"seed {seed} {run}: dev PDMS (expert advice) {sum(rec['expert']) / len(rec['expert']):.4f}, "
                  f"{rec['cpu_seconds']} CPU s", flush=True)


def summarise(out: Path, seeds: list[int], variants: list[str]) -> dict[str, Any]:
    import numpy as np

    from laviplan.metrics.inference import crossed_interval

    def load(s: int, run: str) -> dict[str, Any]:
        return json.loads((out / f"seed{s}" / f"dev_{run}.json").read_text())

    def iv(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
        c = crossed_interval(a - b)
        return {"mean": round(float(c["mean"]), 4), "ci95": [None if x is None else round(float(x), 4) for x in c["ci95"]],
                "df": c["df"], "p": c["p"]}

    def table(run: str, advice: str) -> np.ndarray:
        return np.array([load(s, run)[advice] for s in seeds], dtype=float)

    ids = {s: load(s, "reference")["ids"] for s in seeds}
    rows: dict[str, Any] = {}
    for v in variants:
        if any(load(s, v)["ids"] != ids[s] or load(s, f"{v}_control")["ids"] != ids[s] for s in seeds):
            raise SystemExit(f"{v}: not scored on the reference's dev scenes")
        row: dict[str, Any] = {"overrides": load(seeds[0], v)["overrides"]}
        for advice in ADVICE:
            m, ctl, ref = table(v, advice), table(f"{v}_control", advice), table("reference", advice)
            row[advice] = {"pdms": [round(float(x), 4) for x in m.mean(1)], "mean": round(float(m.mean()), 4),
                           "control_mean": round(float(ctl.mean()), 4), "vs_control": iv(m, ctl),
                           "vs_reference": iv(m, ref),
                           "vs_current": None if v == "current" else iv(m, table("current", advice))}
        rec = [load(s, v) for s in seeds]
        row["track_rises"] = [r["track"]["rises"] for r in rec]
        row["track_slope"] = [round(float(r["track"]["slope"]), 6) for r in rec]
        for k in ("kl", "beats_log", "varying_groups", "bc_weight"):
            if k in rec[0]:
                row[k] = [round(float(r[k]), 4) for r in rec]
        row["cpu_seconds"] = [r["cpu_seconds"] for r in rec]
        cur = row["expert"]["vs_current"]
        row["wins"] = bool(cur and cur["ci95"][0] is not None and cur["ci95"][0] > 0
                           and row["none"]["vs_current"]["mean"] >= 0)
        rows[v] = row
    summary = {"seeds": seeds, "dev_scenes": len(ids[seeds[0]]), "split": "val",
               "reference": {a: [round(float(x), 4) for x in table("reference", a).mean(1)] for a in ADVICE},
               "variants": rows,
               "rule": "wins: the crossed seed x scene 95 % interval of dev PDMS (expert advice, the input the arms "
                       "trained with) against current excludes 0 above, and the mean difference with no advice is "
                       "not below 0; otherwise current stays"}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def main() -> None:
    import yaml

    from laviplan.reproduce.config import check_dev_runs

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", required=True, type=Path, help="a `laviplan reproduce` folder")
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated seeds")
    ap.add_argument("--variants", type=Path, default=Path(__file__).with_name("planner_dev_variants.yaml"))
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--jobs", type=int, default=1, help="seeds run in parallel, one process and torch thread each")
    args = ap.parse_args()
    variants = {k: v or {} for k, v in yaml.safe_load(args.variants.read_text()).items()}
    if "current" not in variants:
        raise SystemExit(f"{args.variants}: needs a `current` variant (the shipped recipe) to compare against")
    seeds = [int(s) for s in args.seeds.split(",")]
    check_dev_runs(args.runs, seeds)  # dev data and seeds only: a recipe choice never reads the confirmatory run
    if not (args.runs / "data" / "synth_bev" / "scenes.jsonl").is_file():
        raise SystemExit(f"{args.runs}: no data/synth_bev/scenes.jsonl")
    args.out.mkdir(parents=True, exist_ok=True)
    if len(seeds) == 1 or args.jobs <= 1:
        for s in seeds:
            run_seed(args.runs, s, variants, args.out)
    else:
        from laviplan.pipeline.record import run_per_seed

        run_per_seed(lambda seed: [sys.executable, __file__, "--runs", str(args.runs), "--seeds", str(seed),
                                   "--variants", str(args.variants), "--out", str(args.out)],
                     seeds, args.jobs, args.out)
    if len(seeds) > 1:
        summary = summarise(args.out, seeds, list(variants))
        for v, row in summary["variants"].items():
            e = row["expert"]
            print(f"{v:22s} dev PDMS {e['mean']:.4f} per seed {e['pdms']} vs current {e['vs_current']} "
                  f"vs control {e['vs_control']} rises {row['track_rises']} wins {row['wins']}")


if __name__ == "__main__":
    main()
