"""Choose LaViPlan's RFT (GRPO) recipe on development scenes: variants of the reproduce stage's
``rft`` section from each seed's SFT model, each with its equal-budget control, scored by ADE % on
synth-road's dev scenes (the val file's scenes after the test scenes; never a test scene).

    python scripts/sweep_rft_dev.py --runs <a laviplan reproduce out dir> --seeds 0,1,2,3,4 \
        --variants scripts/rft_dev_variants.yaml --out outputs/sweep_rft_dev --jobs 2

``--runs`` is a ``laviplan reproduce`` folder: its ``data/synth_road`` (data_seed 0), generated
there with the reproduce runner's own function and config (:func:`laviplan.reproduce.runner.prepare_dataset`)
when it is not there. Sizes and setup are ``ReproduceConfig()``'s (``configs/reproduce.yaml``), so
every run's config is the reproduce LaViPlan job's (:func:`laviplan.reproduce.systems.run_laviplan`,
:func:`laviplan.pipeline.laviplan.run`): per seed the tiny model and one SFT on the SFT pool, shared
by every variant; per variant the RFT run from it on the RFT set (drawn with data_seed) and its
control "SFT + same samples" (the prompts RFT visited, in its order, for its optimiser steps at its
lr: :func:`laviplan.pipeline.laviplan._same_samples_config`). Each variant is a set of dotted
overrides of the stage's ``rft`` section (``configs/laviplan/tiny_rft.yaml`` + ``configs/demo/laviplan.yaml``
+ ``configs/reproduce.yaml`` ``laviplan.setup.rft``), so a variant differs from the shipped RFT in
exactly the keys it names.

Per seed the sweep writes every run and ``dev_<run>.json`` (``sft``, ``<variant>``,
``<variant>_control``): each dev scene's subset (easy / hard), whether the greedy answer parsed, its
ADE % / FDE % and the penalised values (an unparsed answer scored as the straight baseline path,
:func:`laviplan.reproduce.systems._penalised`), the run's CPU seconds, and for an RFT run the share
of groups without reward spread (trl's ``frac_reward_zero_std``, which under ``normalize_then_sum``
trl takes from the whole batch's spread; ``zero_spread_groups``, the monitor's count, alike for every
option; and the mean within-group std of the total, ``reward_group_std``) and the logged total reward's rise (its readings in the second half of the run
minus the first: :func:`_rft_record`); a re-run reuses every finished run.

``summary.json`` holds, per variant: dev ADE % per seed on the Hard scenes and on all (penalised,
each scene capped at ``laviplan.pct_cap``: the values of the primary claim ``laviplan.ade_hard``),
the difference against ``current`` and against its own control with seed-level intervals (a crossed
seed x scene t interval, df capped at k - 1), the same on common ground (the Hard scenes both runs
parsed in every seed) as context, the parse rate, the budget check, and the rule fixed before the
run: a variant **wins** only if its interval against ``current`` on dev ADE % Hard (penalised) lies
wholly below 0 (and has non-zero width); otherwise ``current`` stays. Of several winners the one
with the lowest mean difference is chosen.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

#: summary metric -> (per-scene key, subset): the penalised values decide; common ground is context
METRICS = {"ade_hard": ("ade_pct_penalised", "hard"), "ade_all": ("ade_pct_penalised", None),
           "ade_hard_common": ("ade_pct", "hard")}
#: the metric of the selection rule (the primary claim laviplan.ade_hard, penalised)
DECIDES = "ade_hard"
#: folder names of a seed's shared runs: no variant may take them
RESERVED = ("tiny", "sft_questions", "sft")


def _reproduce_config(path: Path | None):
    """``ReproduceConfig()`` (the shipped protocol) on its ``dev_data_seed`` (the data every recipe
    choice is made on), or a ReproduceConfig YAML (``--config``: smoke tests)."""
    from laviplan.reproduce.config import ReproduceConfig

    if path is None:
        cfg = ReproduceConfig()
        return cfg.model_copy(update={"data_seed": cfg.dev_data_seed})
    from laviplan.config import load_config

    return load_config(ReproduceConfig, path)


def _stage(cfg, data: Path, over: dict[str, Any] | None = None):
    """The reproduce LaViPlan stage config (``run_laviplan``'s ``own``), the variant's ``rft`` overrides on it."""
    from laviplan.reproduce.config import stage_config

    own = {"stage": {"data_dir": str(data), "eval_samples": cfg.laviplan.test_scenes, "rft_set_seed": cfg.data_seed}}
    return stage_config("laviplan", cfg.laviplan.setup, {**own, "rft": over or {}})


def prepare_road(cfg, runs: Path) -> Path:
    """``<runs>/data/synth_road``: the reproduce run's (used as it is), or generated there by the
    reproduce runner (:func:`~laviplan.reproduce.runner.prepare_dataset`) when it has no stamp (not
    there, or a generation that did not finish). A stamp of other sizes is refused: its dev scenes
    would not be the reproduce run's."""
    from laviplan.reproduce.runner import _road_config, check_sizes, data_paths, prepare_dataset

    folder = data_paths(runs)["synth_road"]
    stamp = folder / "stamp.json"
    if not stamp.is_file():
        check_sizes(cfg)
        return prepare_dataset(cfg, runs, "synth_road")
    sizes = json.loads(stamp.read_text()).get("sizes")
    want = json.loads(json.dumps(_road_config(cfg).model_dump()))
    if sizes != want:
        raise SystemExit(f"{folder}: generated with the sizes {sizes}, not the reproduce config's {want}")
    return folder


def dev_samples(cfg, data: Path) -> list[Any]:
    """The dev scenes: the val file's scenes after the test scenes (``run_laviplan``'s ``dev``)."""
    from laviplan.data.roadwork import load_roadwork
    from laviplan.reproduce.systems import synth_road_files

    n, n_dev = cfg.laviplan.test_scenes, cfg.laviplan.dev_scenes
    _, val_ann = synth_road_files(data)
    val = load_roadwork(val_ann, images_root=data)
    dev = val[n : n + n_dev]
    if len(dev) < n_dev:
        raise SystemExit(f"laviplan.dev_scenes={n_dev}: the val file has {len(val) - n} scenes after the test scenes")
    return dev


def _score(model: Path, dev: list[Any], folder: Path, run: str, max_new_tokens: int, cap: float) -> dict[str, Any]:
    """Greedy answers of ``model`` on the dev scenes (:func:`laviplan.pipeline.laviplan._evaluate`),
    scored per scene as the reproduce scores its test scenes (``score_rows``, penalised)."""
    from laviplan.eval.roadwork import load_predictions, score_rows, straight_baseline
    from laviplan.pipeline.laviplan import _evaluate
    from laviplan.reproduce.systems import _penalised

    t0 = time.process_time()
    block, _ = _evaluate(model, dev, folder, run, max_new_tokens)
    preds = load_predictions(folder / f"predictions_{run}.jsonl")
    scenes = _penalised(score_rows(dev, preds), score_rows(dev, straight_baseline(dev)))
    return {"model": str(model), "ids": [r["id"] for r in scenes], "scenes": scenes, "pct_cap": cap,
            "parse_rate": round(sum(r["parsed"] for r in scenes) / len(scenes), 4),
            "consistency": block["consistency"], "eval_cpu_seconds": round(time.process_time() - t0, 1)}


def _fresh(*paths: Path) -> None:
    """Remove what an unfinished run left (an existing output_dir is refused by the run)."""
    for p in paths:
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()


def _sft(cfg, data: Path, folder: Path, seed: int) -> Path:
    """The seed's tiny model and SFT, as :func:`laviplan.pipeline.laviplan.run` makes them (reused when finished)."""
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm
    from laviplan.pipeline.laviplan import _data, _sft_config
    from laviplan.train.sft import run_sft

    done = folder / "sft.json"
    if done.is_file():
        return Path(json.loads(done.read_text())["model"])
    _fresh(*(folder / x for x in RESERVED), folder / "dev_sft.json")
    st = cfg.stage
    t0 = time.process_time()
    tiny = folder / "tiny"
    build_tiny_vlm(TinyVLMConfig(seed=seed, **st.model), tiny)
    start = tiny
    if st.questions:
        start = run_sft(_sft_config(cfg, tiny, _data(data, "sft", seed), folder / "sft_questions", seed,
                                    cfg.questions)) / "final"
    sft = run_sft(_sft_config(cfg, start, _data(data, "sft", seed), folder / "sft", seed)) / "final"
    done.write_text(json.dumps({"model": str(sft), "seed": seed, "cpu_seconds": round(time.process_time() - t0, 1)}))
    return sft


def _rft_record(run_dir: Path) -> dict[str, Any]:
    """What the RFT run did (:func:`laviplan.pipeline.laviplan._diagnostics`: steps, groups without
    reward spread, KL) and the logged total reward's rise: the mean of its readings in the second
    half of the run minus the first (trl logs it once per generation batch)."""
    from laviplan.pipeline.laviplan import _diagnostics

    d = _diagnostics(run_dir)
    first, second = d["reward_first_half"], d["reward_second_half"]
    return {"steps": d["steps"], "global_step": int(json.loads((run_dir / "metrics.json").read_text())["global_step"]),
            "frac_reward_zero_std": d["frac_reward_zero_std_mean"], "reward_group_std": d["reward_group_std_mean"],
            "zero_spread_groups": d["zero_spread_groups_mean"],
            "reward_rise": None if first is None or second is None else round(second - first, 4),
            "kl_last": d["kl_last"], "diagnostics": d}


def run_seed(runs: Path, seed: int, variants: dict[str, dict[str, Any]], out: Path, config: Path | None = None) -> None:
    """The seed's SFT, then every variant's RFT run and its control, and their dev scores (reusing
    what a previous run finished)."""
    from laviplan.pipeline import laviplan as lav
    from laviplan.train.rft import run_rft
    from laviplan.train.sft import run_sft

    lav._set_threads()
    cfg = _reproduce_config(config)
    data = prepare_road(cfg, runs)
    dev = dev_samples(cfg, data)
    cap = cfg.laviplan.pct_cap
    folder = out / f"seed{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    base = _stage(cfg, data)
    st = base.stage
    rft_set = cfg.data_seed if st.rft_set_seed is None else int(st.rft_set_seed)
    sft = _sft(base, data, folder, seed)
    if not (folder / "dev_sft.json").is_file():
        rec = {"run": "sft", "seed": seed, **json.loads((folder / "sft.json").read_text()),
               **_score(sft, dev, folder, "sft", st.eval_max_new_tokens, cap)}
        (folder / "dev_sft.json").write_text(json.dumps(rec))
    for name, over in variants.items():
        stage = _stage(cfg, data, over)
        rft_cfg = lav._rft_config(stage, sft, lav._data(data, "rft", rft_set), folder / name, seed)
        budget = lav._budget(rft_cfg)
        common = {"variant": name, "overrides": over, "seed": seed, "budget": budget}
        done, ctl = folder / f"dev_{name}.json", folder / f"dev_{name}_control.json"
        if done.is_file() and json.loads(done.read_text())["overrides"] != over:
            raise SystemExit(f"{done}: variant {name} ran with other overrides; remove it or rename the variant")
        if not done.is_file():  # the control replays this run's visits: both start again
            _fresh(folder / name, folder / f"{name}_control", ctl)
            t0 = time.process_time()
            rft = run_rft(rft_cfg)
            cpu = round(time.process_time() - t0, 1)
            del rft
            rec = {"run": name, **common, "cpu_seconds": cpu, **_rft_record(folder / name),
                   "config": {"train": rft_cfg.train.model_dump(mode="json"), "grpo": rft_cfg.grpo.model_dump(mode="json")},
                   **_score(folder / name / "final", dev, folder, name, st.eval_max_new_tokens, cap)}
            done.write_text(json.dumps(rec))
            print(f"seed {seed} {name}: dev ADE % (all, penalised) {_mean(rec, 'ade_pct_penalised', None, cap):.2f}, "
                  f"zero-std groups {rec['frac_reward_zero_std']}, reward rise {rec['reward_rise']}, {cpu} CPU s",
                  flush=True)
        if not ctl.is_file():
            _fresh(folder / f"{name}_control")
            same = lav._same_samples_config(stage, sft, lav._data(data, "rft", rft_set, visits=folder / name),
                                            folder / f"{name}_control", seed, rft_cfg)
            t0 = time.process_time()
            run_sft(same)
            cpu = round(time.process_time() - t0, 1)
            steps = json.loads(done.read_text())["global_step"]
            rft_view = {"run_dir": folder / name, "trainer": SimpleNamespace(state=SimpleNamespace(global_step=steps))}
            rec = {"run": f"{name}_control", **common, "cpu_seconds": cpu,
                   "arms": lav._arms(folder / f"{name}_control", rft_view, budget),
                   "config": {"train": same.train.model_dump(mode="json")},
                   **_score(folder / f"{name}_control" / "final", dev, folder, f"{name}_control",
                            st.eval_max_new_tokens, cap)}
            ctl.write_text(json.dumps(rec))
            print(f"seed {seed} {name}_control: dev ADE % (all, penalised) "
                  f"{_mean(rec, 'ade_pct_penalised', None, cap):.2f}, equal budget {rec['arms']['equal']}, {cpu} CPU s",
                  flush=True)


def _values(rec: dict[str, Any], key: str, subset: str | None, cap: float) -> list[float]:
    return [min(float(r[key]), cap) for r in rec["scenes"] if (subset is None or r["subset"] == subset)
            and r.get(key) is not None]


def _mean(rec: dict[str, Any], key: str, subset: str | None, cap: float) -> float:
    xs = _values(rec, key, subset, cap)
    return sum(xs) / len(xs) if xs else float("nan")


def _interval(a: dict[int, dict[str, Any]], b: dict[int, dict[str, Any]], key: str, subset: str | None,
              cap: float) -> dict[str, Any]:
    """``b - a`` per (seed, scene) on the scenes both have ``key`` in every seed (each value capped
    at ``cap``, as the reproduce claims pair them: :func:`laviplan.reproduce.report._pairs`), and
    its crossed seed x scene interval (:func:`laviplan.metrics.inference.crossed_interval`)."""
    from laviplan.metrics.inference import _seed_pairs, _shared_table, crossed_interval
    from laviplan.reproduce.report import _pairs

    pairs = {s: _pairs({"scenes": {"a": a[s]["scenes"], "b": b[s]["scenes"]}}, "a", "b", key, subset, cap) for s in a}
    by_seed = _seed_pairs(pairs, "lower")
    if len(by_seed) < len(pairs):
        return {"mean": None, "ci95": [None, None], "se": None, "df": None, "p": None, "k": len(by_seed), "n": 0,
                "note": "a seed has no paired scene"}
    shared, xa, xb = _shared_table(by_seed)
    c = crossed_interval(xb - xa)
    r4 = (lambda x: None if x is None else round(float(x), 4))
    return {"mean": r4(c["mean"]), "ci95": [r4(x) for x in c["ci95"]], "se": c["se"], "df": c["df"],
            "p": None if c["p"] is None else round(c["p"], 6), "k": c["k"], "n": c["n"],
            "a": r4(xa.mean()) if xa.size else None, "b": r4(xb.mean()) if xb.size else None}


def _wins(iv: dict[str, Any] | None) -> bool:
    """The rule: the interval lies wholly below 0 (ADE %: lower is better) and has non-zero width."""
    return bool(iv and iv["ci95"][1] is not None and iv["se"] and iv["ci95"][1] < 0)


def summarise(out: Path, seeds: list[int], variants: list[str]) -> dict[str, Any]:
    """``summary.json`` from the seeds' ``dev_<run>.json`` files (see the module docstring)."""

    def load(s: int, run: str) -> dict[str, Any]:
        return json.loads((out / f"seed{s}" / f"dev_{run}.json").read_text())

    sft = {s: load(s, "sft") for s in seeds}
    cap = sft[seeds[0]]["pct_cap"]
    res = {v: {s: load(s, v) for s in seeds} for v in variants}
    ctl = {v: {s: load(s, f"{v}_control") for s in seeds} for v in variants}
    for v in variants:
        for s in seeds:
            for rec in (res[v][s], ctl[v][s]):
                if rec["ids"] != sft[s]["ids"] or rec["pct_cap"] != cap:
                    raise SystemExit(f"seed {s} {rec['run']}: not scored on the SFT model's dev scenes at pct_cap {cap}")

    def per_seed(runs: dict[int, dict[str, Any]], key: str, subset: str | None) -> list[float]:
        return [round(_mean(runs[s], key, subset, cap), 4) for s in seeds]

    rows: dict[str, Any] = {}
    for v in variants:
        row: dict[str, Any] = {"overrides": res[v][seeds[0]]["overrides"], "budget": res[v][seeds[0]]["budget"]}
        for metric, (key, subset) in METRICS.items():
            m: dict[str, Any] = {}
            if key.endswith("_penalised"):
                m["per_seed"] = per_seed(res[v], key, subset)
                m["mean"] = round(sum(m["per_seed"]) / len(seeds), 4)
                m["control_mean"] = round(sum(per_seed(ctl[v], key, subset)) / len(seeds), 4)
            m["vs_current"] = None if v == "current" else _interval(res["current"], res[v], key, subset, cap)
            m["vs_control"] = _interval(ctl[v], res[v], key, subset, cap)
            m["vs_sft"] = _interval(sft, res[v], key, subset, cap)
            row[metric] = m
        row["parse_rate"] = [res[v][s]["parse_rate"] for s in seeds]
        row["control_parse_rate"] = [ctl[v][s]["parse_rate"] for s in seeds]
        row["frac_reward_zero_std"] = [res[v][s]["frac_reward_zero_std"] for s in seeds]
        row["reward_group_std"] = [res[v][s].get("reward_group_std") for s in seeds]
        row["reward_rise"] = [res[v][s]["reward_rise"] for s in seeds]
        row["cpu_seconds"] = [res[v][s]["cpu_seconds"] for s in seeds]
        row["control_cpu_seconds"] = [ctl[v][s]["cpu_seconds"] for s in seeds]
        row["equal_budget"] = [(ctl[v][s].get("arms") or {}).get("equal") for s in seeds]
        row["wins"] = _wins(row[DECIDES]["vs_current"])
        rows[v] = row
    winners = sorted((rows[v][DECIDES]["vs_current"]["mean"], v) for v in variants if rows[v]["wins"])
    summary = {"seeds": seeds, "dev_scenes": len(sft[seeds[0]]["ids"]),
               "dev_hard_scenes": sum(r["subset"] == "hard" for r in sft[seeds[0]]["scenes"]),
               "split": "synth-road val file, the scenes after the test scenes", "pct_cap": cap,
               "sft": {metric: per_seed(sft, key, subset) for metric, (key, subset) in METRICS.items()
                       if key.endswith("_penalised")},
               "sft_cpu_seconds": [sft[s].get("cpu_seconds") for s in seeds],
               "variants": rows, "chosen": winners[0][1] if winners else "current",
               "rule": "wins: the crossed seed x scene 95 % interval of dev ADE % on the Hard scenes (penalised: an "
                       "unparsed answer scores as the straight path; each scene capped at pct_cap) against current "
                       "lies wholly below 0, with non-zero width; otherwise current stays; of several winners the "
                       "lowest mean difference is chosen"}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def main() -> None:
    import yaml

    from laviplan.reproduce.config import check_dev_runs

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", required=True, type=Path, help="a `laviplan reproduce` folder (its data/synth_road)")
    ap.add_argument("--seeds", default="0,1,2,3,4", help="comma-separated seeds")
    ap.add_argument("--variants", type=Path, default=Path(__file__).with_name("rft_dev_variants.yaml"))
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--jobs", type=int, default=1, help="seeds run in parallel, one process and torch thread each")
    ap.add_argument("--config", type=Path, default=None, help=argparse.SUPPRESS)  # a ReproduceConfig YAML: smoke tests
    args = ap.parse_args()
    variants = {k: v or {} for k, v in yaml.safe_load(args.variants.read_text()).items()}
    if "current" not in variants:
        raise SystemExit(f"{args.variants}: needs a `current` variant (the shipped recipe) to compare against")
    bad = [v for v in variants if v in RESERVED or v.endswith("_control")]
    if bad:
        raise SystemExit(f"{args.variants}: variant name(s) {bad} clash with a seed's own runs")
    seeds = [int(s) for s in args.seeds.split(",")]
    check_dev_runs(args.runs, seeds)  # dev data and seeds only: a recipe choice never reads the confirmatory run
    cfg = _reproduce_config(args.config)
    data = prepare_road(cfg, args.runs)  # before any seed process: none of them generates it
    for over in variants.values():  # a misspelt key stops the sweep before any run
        _stage(cfg, data, over)
    args.out.mkdir(parents=True, exist_ok=True)
    if len(seeds) == 1 or args.jobs <= 1:
        for s in seeds:
            run_seed(args.runs, s, variants, args.out, args.config)
    else:
        from laviplan.pipeline.record import run_per_seed

        def command(seed: int) -> list[str]:
            cmd = [sys.executable, __file__, "--runs", str(args.runs), "--seeds", str(seed), "--variants",
                   str(args.variants), "--out", str(args.out)]
            return cmd + (["--config", str(args.config)] if args.config is not None else [])

        run_per_seed(command, seeds, args.jobs, args.out)
    if len(seeds) > 1:
        summary = summarise(args.out, seeds, list(variants))
        for v, row in summary["variants"].items():
            h = row[DECIDES]
            ci = h["vs_current"]["ci95"] if h["vs_current"] else None
            print(f"{v:16s} dev ADE % Hard {h['mean']:.2f} per seed {h['per_seed']} vs current {ci} "
                  f"vs control {h['vs_control']['ci95']} all {row['ade_all']['mean']:.2f} parse {row['parse_rate']} "
                  f"zero-std {row['frac_reward_zero_std']} rise {row['reward_rise']} wins {row['wins']}")
        print(f"chosen: {summary['chosen']}")


if __name__ == "__main__":
    main()
