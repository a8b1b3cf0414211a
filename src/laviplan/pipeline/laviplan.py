"""Stage ``laviplan``: the LaViPlan result reproduced in miniature, end to end, on the CPU.

synth-road data -> tiny Qwen2-VL -> SFT on the SFT pool -> GRPO (RFT) on the 6:4 RFT set (drawn
from the RFT pool, which the SFT model never saw: :mod:`laviplan.data.splits`), and, for a fair
comparison, the same SFT model trained on the *same RFT prompts for the same number of samples and
steps* with their ground-truth completions ("SFT + same samples"). All three are evaluated greedily
on the held-out synth-road val file (never a training row): ADE% / FDE% on Easy / Hard (the paper's
table), parse rate, reasoning-action consistency. One seed drives data, model init, sampling and
order.

Common ground: the table's ADE/FDE are means over the test scenes that *all three* models parsed
(:func:`laviplan.eval.compare.compare_on_common_ground`), with each model's own parse rate beside
them; each model's means over its own parsed answers are kept under ``own_parsed``.

"Same samples seen, same steps": RFT makes ``steps x prompts_per_step`` prompt visits to the RFT
set (each with ``num_generations`` sampled completions); the SFT baseline runs the same number of
optimiser steps with ``prompts_per_step`` rows per step, so it makes the same number of row visits
to the same prompts, with their labels. Both start from the same SFT checkpoint; ``arms`` in the
summary holds the measured steps and samples of each.

Writes ``<out>/laviplan/`` (runs, predictions, ``table.md``), ``<out>/laviplan_overlays_*.png``
and ``<out>/laviplan_reward_curves.png``. Returns the ``summary["laviplan"]`` block::

    {"sft": {"easy": {"ade_pct", "fde_pct", "n", "parse_rate", ...}, "hard": {...}, "all": {...},
             "consistency": ..., "own_parsed": {...}},
     "sft_same_samples": {...}, "rft": {...}, "common_ground": {"n", "n_common", "common"},
     "arms": {"sft_same_samples": {"steps", "samples_seen"}, "rft": {"steps", "samples_seen", ...}},
     "rft_diagnostics": {...}, "setup": {...}, "models": {name: folder}}

Its settings (:class:`~laviplan.pipeline.stage_config.LaViPlanStage`, ``configs/demo/laviplan.yaml``):
the shipped recipes ``configs/laviplan/tiny_sft.yaml`` (every SFT run) and ``tiny_rft.yaml`` with
the stage's overrides; ``stage.data_dir`` names an existing synth-road folder to use instead of
generating one (every seed of ``laviplan reproduce`` shares one). ``budget`` in the block holds
RFT's steps, prompts per step, group size and completion budget as its config set them.
"""

from __future__ import annotations

import json
import logging
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from laviplan.pipeline.stage_config import LaViPlanStage, configs_dir, recipe

log = logging.getLogger(__name__)

def _set_threads():
    """One torch thread: the tiny model gains nothing from a second one, and on a shared machine
    oversubscribed OpenMP threads are far slower."""
    import torch

    torch.set_num_threads(1)


def _data(data: Path, split: str, seed: int, visits: Path | None = None) -> list[str]:
    """The run's synth-road files, pool and seed (the recipe's other data keys stay)."""
    ann = data / "annotations"
    return [f"data.annotations={ann / 'trajectories_train_equidistant.json'}",
            f"data.val_annotations={ann / 'trajectories_val_equidistant.json'}", f"data.images_root={data}",
            f"data.split={split}", f"data.seed={seed}", *([f"data.visits={visits}"] if visits else [])]


def _run_paths(model: Path, out: Path, seed: int) -> list[str]:
    return [f"name={out.name}", f"seed={seed}", f"output_dir={out}", f"model.name_or_path={model}"]


def _sft_config(cfg: LaViPlanStage, model: Path, data: list[str], out: Path, seed: int, *sections, after=()):
    """The SFT recipe with this run's paths, then the ``sft`` section, then ``sections``."""
    from laviplan.train.sft_config import SFTRunConfig

    return recipe(SFTRunConfig, configs_dir() / cfg.recipes["sft"], cfg.sft, *sections,
                  paths=[*_run_paths(model, out, seed), *data], after=after)


def _rft_config(cfg: LaViPlanStage, model: Path, data: list[str], out: Path, seed: int):
    from laviplan.train.rft_config import RFTConfig

    return recipe(RFTConfig, configs_dir() / cfg.recipes["rft"], cfg.rft, paths=[*_run_paths(model, out, seed), *data])


def _budget(rft) -> dict[str, Any]:
    """RFT's steps, prompts per step, group size and completion budget, as its config sets them."""
    g = rft.grpo.num_generations
    return {"rft_steps": rft.train.max_steps, "rft_prompts_per_step": rft.train.per_device_batch_size // g,
            "num_generations": g, "max_completion_length": rft.grpo.max_completion_length}


def _same_samples_config(cfg: LaViPlanStage, sft: Path, data: list[str], out: Path, seed: int, rft):
    """SFT + same samples: the SFT recipe continued on exactly the prompts RFT visited, in its
    order (``data.visits``), for RFT's optimiser steps with RFT's prompts per step as rows per step,
    at RFT's lr (the ``same_samples`` section: constant)."""
    b = _budget(rft)
    return _sft_config(cfg, sft, data, out, seed, cfg.same_samples, after=[
        f"train.max_steps={b['rft_steps']}", f"train.per_device_batch_size={b['rft_prompts_per_step']}",
        f"train.lr={rft.train.lr}"])


def _evaluate(model: Path, samples: list, out: Path, name: str, max_new_tokens: int) -> tuple[dict[str, Any], dict]:
    from laviplan.answers import parse_trajectory
    from laviplan.eval.generate import GenerationConfig, predict_roadwork
    from laviplan.eval.roadwork import score_predictions, score_reasoning

    gen = GenerationConfig(batch_size=16, max_new_tokens=max_new_tokens, do_sample=False)
    lines = predict_roadwork(str(model), samples, gen, progress=False)
    (out / f"predictions_{name}.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    preds = {x["id"]: parse_trajectory(x["completion"]) if "completion" in x else x["trajectory"] for x in lines}
    metrics = score_predictions(samples, preds)
    reasoning = score_reasoning(samples, {x["id"]: x["completion"] for x in lines if "completion" in x})
    block: dict[str, Any] = {"own_parsed": {
        sub: {k: metrics[sub][k] for k in ("ade_pct", "fde_pct", "parse_rate", "ade_px", "fde_px", "n", "n_parsed")}
        for sub in ("easy", "hard", "all")
    }}
    block["consistency"] = reasoning["all"]["consistency"]["rate"]
    block["hazard_recall"] = reasoning["all"]["hazard_recall"]["recall"]
    block["distinct_reasonings"] = len({x.get("completion", "").split("</think>")[0] for x in lines})
    return block, preds


def _diagnostics(run_dir: Path) -> dict[str, Any]:
    """What the RFT run did, by measurement: reward spread within groups, KL, formats, time split."""
    rows = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
    rows = [r for r in rows if "train/loss" in r]

    def series(key: str) -> list[float]:
        return [r[key] for r in rows if r.get(key) is not None]

    def mean(xs: list[float]) -> float | None:
        return round(sum(xs) / len(xs), 4) if xs else None

    def halves(key: str) -> tuple[float | None, float | None]:
        """The means of the first and second half of a key's readings: trl logs the rewards once
        per generation batch (every grpo.steps_per_generation steps), not on every step's row."""
        xs = series(key)
        h = max(1, len(xs) // 2)
        return mean(xs[:h]), mean(xs[h:])

    reward, formed = halves("train/reward"), halves("train/completions/well_formed")
    return {
        "steps": len(rows),
        "reward_first_half": reward[0],
        "reward_second_half": reward[1],
        "reward_group_std_mean": mean(series("train/reward_group_std")),
        "frac_reward_zero_std_mean": mean(series("train/frac_reward_zero_std")),  # trl's
        "zero_spread_groups_mean": mean(series("train/reward_zero_spread_groups")),  # ours: alike for every option
        "kl_last": series("train/kl")[-1] if series("train/kl") else None,
        "kl_max": max(series("train/kl"), default=None),
        "well_formed_first_half": formed[0],
        "well_formed_second_half": formed[1],
        "completion_length_mean": mean(series("train/completions/mean_length")),
        "seconds_per_step": mean(series("train/time/step")),
        "time_split": {k: mean(series(f"train/time/{k}")) for k in ("generation", "reward", "optimisation")},
    }


def _reward_curves(run_dir: Path, path: Path) -> None:
    """The GRPO run's rewards, their spread within groups and the KL, one panel each."""
    from laviplan.viz.plots import plot_runs

    keys = ["train/reward", "train/rewards/planning_reward/mean", "train/rewards/format_reward/mean",
            "train/reward_group_std", "train/completions/well_formed", "train/kl"]
    plot_runs([run_dir], path, keys=keys, title=f"LaViPlan GRPO on the RFT set ({Path(run_dir).name})")


def _labels(extra_samples: int) -> dict[str, str]:
    return {"sft": "SFT", "sft_same_samples": f"SFT + {extra_samples} samples (RFT set, labels)",
            "rft": f"SFT + RFT ({extra_samples} prompt visits)"}


def _table(common: dict[str, Any], results: dict[str, dict], extra_samples: int, arms: dict[str, Any]) -> str:
    """The paper's table on common ground (:func:`laviplan.eval.compare.format_comparison_table`)."""
    from laviplan.eval.compare import format_comparison_table

    labels = _labels(extra_samples)
    extra = {k: {"consistency": "-" if results[k]["consistency"] is None else f"{100 * results[k]['consistency']:.1f}%"}
             for k in labels}
    text = format_comparison_table(common, labels, extra)
    a, b = arms["sft_same_samples"], arms["rft"]
    return (text + f" Both arms from the SFT model: {a['steps']} / {b['steps']} optimiser steps and "
            f"{a['samples_seen']} / {b['samples_seen']} samples seen (SFT + samples / SFT + RFT; RFT samples "
            f"{b['completions']} completions for them); consistency: laviplan.metrics.text; distinct reasonings: "
            + ", ".join(f"{labels[k].split(' (')[0]} {results[k]['distinct_reasonings']}" for k in labels))


def _arms(sft_more_run: Path, rft: dict[str, Any], s: dict[str, Any]) -> dict[str, Any]:
    """Measured steps and samples seen of the two arms that start from the SFT model (``s``: :func:`_budget`)."""
    sft_metrics = json.loads((sft_more_run / "metrics.json").read_text())
    sft_steps = int(sft_metrics["train/steps"])
    rft_steps = int(rft["trainer"].state.global_step)
    arms = {
        "sft_same_samples": {"steps": sft_steps, "batch": s["rft_prompts_per_step"],
                             "samples_seen": sft_steps * s["rft_prompts_per_step"]},
        "rft": {"steps": rft_steps, "prompts_per_step": s["rft_prompts_per_step"],
                "samples_seen": rft_steps * s["rft_prompts_per_step"],
                "completions": rft_steps * s["rft_prompts_per_step"] * s["num_generations"]},
    }
    from laviplan.train.rows import read_visits

    visited = read_visits(rft["run_dir"])  # the control trained on the first samples_seen of these, in order
    arms["rft"]["prompts_visited"] = len(visited)
    arms["equal"] = (sft_steps == rft_steps and arms["sft_same_samples"]["samples_seen"] == arms["rft"]["samples_seen"]
                     and len(visited) >= arms["sft_same_samples"]["samples_seen"])
    if not arms["equal"]:
        log.warning("the compared arms differ: %s", arms)
    return arms


def run(cfg: LaViPlanStage, out: Path, seed: int) -> dict[str, Any]:
    """Run the miniature reproduction of ``cfg``; see the module docstring."""
    from laviplan.data.roadwork import load_roadwork
    from laviplan.data.synth.road import SynthRoadConfig, generate_road_dataset
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm

    st = cfg.stage
    _set_threads()
    out = Path(out)
    work = out / "laviplan"
    if work.exists():
        import shutil

        shutil.rmtree(work)
    work.mkdir(parents=True)
    from laviplan.pipeline.clock import stage

    times: dict[str, float] = {}  # wall seconds per stage (CPU seconds: laviplan.pipeline.clock)
    t0 = time.perf_counter()

    @contextmanager
    def timed(name: str):
        t = time.perf_counter()
        with stage(name):
            yield
        times[name] = time.perf_counter() - t

    # 1. data: ROADWork-format synthetic scenes; the val file is the held-out test set (never a training row).
    #    ``data_dir`` (set by ``laviplan reproduce``) reuses one generated set for every seed.
    with timed("data"):
        if st.data_dir:
            data = Path(st.data_dir)
        else:
            data = work / "synth_road"
            generate_road_dataset(data, SynthRoadConfig(n=st.scenes, seed=seed, width=st.width, height=st.height),
                                  progress=False)
        val_ann = data / "annotations" / "trajectories_val_equidistant.json"
        test = load_roadwork(val_ann, images_root=data)[: st.eval_samples]

    # 2. tiny model
    tiny = work / "tiny"
    build_tiny_vlm(TinyVLMConfig(seed=seed, **st.model), tiny)

    # 3. SFT on the SFT pool: first the short questions (if any), then the full completions
    from laviplan.train.rft import run_rft
    from laviplan.train.sft import run_sft

    with timed("sft"):
        start = tiny
        if st.questions:
            start = run_sft(_sft_config(cfg, tiny, _data(data, "sft", seed), work / "sft_questions", seed,
                                        cfg.questions)) / "final"
        sft = run_sft(_sft_config(cfg, start, _data(data, "sft", seed), work / "sft", seed)) / "final"

    # 4. RFT on the RFT set (from the RFT pool: rft refuses SFT rows), and the SFT baseline on the same
    #    prompts for the same steps and samples (prompts_per_step rows per step)
    #    (``rft_set_seed``, when set, draws the RFT set independently of the run seed)
    rft_set = seed if st.rft_set_seed is None else int(st.rft_set_seed)
    rft_cfg = _rft_config(cfg, sft, _data(data, "rft", rft_set), work / "rft", seed)
    budget = _budget(rft_cfg)
    visits = budget["rft_steps"] * budget["rft_prompts_per_step"]
    with timed("rft"):
        rft = run_rft(rft_cfg)
    with timed("sft_same_samples"):  # exactly the prompts RFT visited, in its order, with their labels
        sft_more = run_sft(_same_samples_config(cfg, sft, _data(data, "rft", rft_set, visits=rft["run_dir"]),
                                                work / "sft_same_samples", seed, rft_cfg)) / "final"
    arms = _arms(work / "sft_same_samples", rft, budget)

    # 5. evaluation on the held-out test set, compared on the scenes all three parsed
    from laviplan.eval.compare import compare_on_common_ground

    with timed("eval"):
        own, preds = {}, {}
        for name, folder in (("sft", sft), ("sft_same_samples", sft_more), ("rft", rft["final"])):
            own[name], preds[name] = _evaluate(folder, test, work, name, st.eval_max_new_tokens)
        common = compare_on_common_ground(test, preds)
        results = {name: {**common["models"][name], **own[name]} for name in own}

    # 6. table, overlays, reward curves
    from laviplan.viz.roadwork import render_grids

    for name in ("sft", "rft"):
        for i, p in enumerate(render_grids(test, work / f"overlays_{name}", preds[name], cols=4, rows=2,
                                           max_images=8, tile_width=320)):
            p.replace(out / f"laviplan_overlays_{name}_{i}.png")
    _reward_curves(rft["run_dir"], out / "laviplan_reward_curves.png")
    table = _table(common, results, visits, arms)
    (work / "table.md").write_text(table + "\n")
    diag = _diagnostics(rft["run_dir"])
    wins = {
        f"{m}_{sub}": results["rft"][sub][f"{m}_pct"] is not None
        and results["sft_same_samples"][sub][f"{m}_pct"] is not None
        and results["rft"][sub][f"{m}_pct"] < results["sft_same_samples"][sub][f"{m}_pct"]
        for m in ("ade", "fde") for sub in ("easy", "hard")
    }
    print(f"\nLaViPlan in miniature (synth-road val, {len(test)} scenes, greedy decoding, seed {seed})")
    print(table)
    print("RFT beats SFT at equal samples (on common ground) on: "
          + (", ".join(k for k, v in wins.items() if v) or "none"))
    print(f"RFT diagnostics: {json.dumps(diag)}")
    times["total"] = time.perf_counter() - t0
    return {
        **results,
        "models": {"sft": str(sft), "sft_same_samples": str(sft_more), "rft": str(rft["final"]),
                   "rft_run_dir": str(rft["run_dir"]), "predictions": str(work)},
        "rft_beats_sft_same_samples": wins,
        "common_ground": {k: common[k] for k in ("n", "n_common", "common", "common_ids")},
        "arms": arms,
        "rft_diagnostics": diag,
        "setup": {**cfg.model_dump(mode="json"), "seed": seed, "extra_samples": visits, "test_samples": len(test)},
        "budget": budget,
        "seconds": {k: round(v, 1) for k, v in times.items()},
    }
