"""One seed of one system: train its arms, score them per test scene, measure the gate on dev scenes.

Each function runs the system's stage (:mod:`laviplan.pipeline`) with its ``setup`` of
:class:`~laviplan.reproduce.config.ReproduceConfig` over the demo's stage config
(:func:`~laviplan.reproduce.config.stage_config`) on the shared datasets, then returns a
JSON-ready dict::

    {"system", "seed", "scenes": {arm: [{"id", ...per-scene values}]}, "gate": {...} | None,
     "diagnostics": {...}, "arms": {...}, "seconds": ..., "cpu_seconds": {stage: CPU s}}

The per-scene values are what :mod:`laviplan.reproduce.report` pairs across arms. The gate
(:mod:`laviplan.reproduce.gate`) runs on development scenes, which are neither training rows nor
test scenes: LaViPlan's are the synth-road val scenes after the test scenes, the advisor's the
synth-bev ``val`` split. Every arm answers them greedily (criteria 2 and 3 per arm); the gated
SFT model's own completions are the image probe's rows.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from laviplan.pipeline import clock
from laviplan.reproduce.config import ReproduceConfig, stage_config

__all__ = ["run_laviplan", "run_advisor", "advisor_gate", "run_planner", "LAVIPLAN_ARMS", "ADVISOR_ARMS", "PLANNER_ARMS"]

LAVIPLAN_ARMS = ("sft", "sft_same_samples", "rft")
ADVISOR_ARMS = ("sip", "sip_same_steps", "dag_regex", "dag_bar")
PLANNER_ARMS = ("reference", "reference_same_steps", "rft")
#: Read when the planner stage scores them: ``rft_pdms``, GRPO with the PDM score as reward.
OPTIONAL_PLANNER_ARMS = ("rft_pdms",)


def synth_road_files(data_dir: Path) -> tuple[Path, Path]:
    """(train, val) annotation files of a synth-road folder."""
    ann = Path(data_dir) / "annotations"
    return ann / "trajectories_train_equidistant.json", ann / "trajectories_val_equidistant.json"


def _maneuver(traj: Any, w: float, h: float) -> str | None:
    from laviplan.metrics.text import trajectory_maneuver

    return None if traj is None else trajectory_maneuver(traj, w, h)


# --------------------------------------------------------------------------- LaViPlan


def _laviplan_sampling(model: str, samples: list, generations: int, seed: int, max_new_tokens: int) -> dict[str, Any]:
    """Does the SFT policy ever sample a better answer than its greedy one? ``generations`` samples
    (temperature 1, top-p 0.95, the RFT settings) per prompt against the greedy answer, by ADE%."""
    import numpy as np

    from laviplan.answers import parse_trajectory
    from laviplan.eval.generate import GenerationConfig, predict_roadwork
    from laviplan.metrics import ade_pct

    def ade_by_line(lines: list[dict[str, Any]], subset: list) -> list[float | None]:
        out: list[float | None] = []
        for line, sample in zip(lines, subset):
            pts = parse_trajectory(line["completion"]) if "completion" in line else np.asarray(line["trajectory"])
            gt = np.asarray(sample.trajectory, float)
            ok = pts is not None and np.shape(pts) == gt.shape
            out.append(float(ade_pct(pts, gt, sample.width, sample.height)) if ok else None)
        return out

    greedy = predict_roadwork(model, samples, GenerationConfig(batch_size=16, max_new_tokens=max_new_tokens), progress=False)
    repeated = [s for s in samples for _ in range(generations)]
    sampled = predict_roadwork(model, repeated, GenerationConfig(batch_size=16, max_new_tokens=max_new_tokens, do_sample=True,
                                                                 temperature=1.0, top_p=0.95, seed=seed),
                               progress=False)
    g = ade_by_line(greedy, samples)
    s = ade_by_line(sampled, repeated)
    better, best, base = 0, [], []
    for i in range(len(samples)):
        mine = [x for x in s[i * generations : (i + 1) * generations] if x is not None]
        if g[i] is None or not mine:
            continue
        best.append(min(mine))
        base.append(g[i])
        better += min(mine) < g[i]
    n = len(base)
    return {"prompts": len(samples), "generations": generations, "scored": n,
            "share_with_a_better_sample": round(better / n, 4) if n else None,
            "greedy_ade_pct": round(float(np.mean(base)), 4) if n else None,
            "best_of_g_ade_pct": round(float(np.mean(best)), 4) if n else None,
            "sample_parse_rate": round(sum(x is not None for x in s) / len(s), 4) if s else None}


def _penalised(rows: list[dict[str, Any]], baseline: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``rows`` with ``ade_pct_penalised`` / ``fde_pct_penalised``: the scene's own value when its
    answer parsed, else the straight-ahead baseline path's value (an unparsed answer costs)."""
    base = {r["id"]: r for r in baseline}
    return [{**r, **{f"{m}_penalised": r[m] if r["parsed"] else base[r["id"]][m] for m in ("ade_pct", "fde_pct")}}
            for r in rows]


def _dev_gate(cfg: ReproduceConfig, model: str, probe_rows: list[dict[str, Any]], own: list[str],
              changed: list[bool], answered: dict[str, list[str | None]], truth: list[str], gated_arm: str) -> dict[str, Any]:
    """The gate record of one seed (:mod:`laviplan.reproduce.gate`) on dev scenes: the gated
    model's own-completion image probe (``own[i]`` is its greedy completion for ``probe_rows[i]``;
    ``changed[i]``: whether its answer changes with the image ``roll`` rows on), and criteria 2
    and 3 for every arm's dev answers."""
    from laviplan.eval.image_use import image_use
    from laviplan.reproduce.gate import arm_verdict, class_stats, gate_verdict

    probe = [{**r, "completion": [{"role": "assistant", "content": text}]} for r, text in zip(probe_rows, own)]
    image = image_use(model, probe, roll=cfg.gate.roll)
    image["answer_change_rate"] = round(sum(changed) / len(changed), 4) if changed else None
    stats = {arm: class_stats(a, truth, cfg.gate.support) for arm, a in answered.items()}
    gate = gate_verdict(image, stats[gated_arm], cfg.gate.min_gap, cfg.gate.min_recall)
    gate["arms"] = {arm: arm_verdict(c, cfg.gate.min_recall) for arm, c in stats.items()}
    gate["dev_scenes"] = len(truth)
    return gate


def _rolled(items: list, roll: int) -> list:
    return items[roll:] + items[:roll]


def run_laviplan(cfg: ReproduceConfig, seed: int, folder: Path, data_dir: Path) -> dict[str, Any]:
    """LaViPlan: SFT, then RFT and SFT + same samples; per-scene ADE%/FDE% on the test scenes (also
    penalised); the gate on the dev scenes (the val file's scenes after the test scenes)."""
    import dataclasses

    from laviplan.answers import parse_trajectory
    from laviplan.config import ConfigError
    from laviplan.data.prompts import sample_to_row
    from laviplan.data.roadwork import load_roadwork
    from laviplan.eval.generate import GenerationConfig, predict_roadwork, prompt_config_for
    from laviplan.eval.roadwork import load_predictions, score_rows, straight_baseline
    from laviplan.pipeline import laviplan as stage

    t0 = time.perf_counter()
    clock.reset()
    n, n_dev = cfg.laviplan.test_scenes, cfg.laviplan.dev_scenes
    own = {"stage": {"data_dir": str(data_dir), "eval_samples": n, "rft_set_seed": cfg.data_seed}}
    block = stage.run(stage_config("laviplan", cfg.laviplan.setup, own), folder, seed)
    _, val_ann = synth_road_files(data_dir)
    val = load_roadwork(val_ann, images_root=data_dir)
    test, dev = val[:n], val[n : n + n_dev]
    if len(dev) < n_dev:
        raise ConfigError(f"laviplan.dev_scenes={n_dev}: the val file has {len(val) - n} scenes after the test scenes")
    pred_dir = Path(block["models"]["predictions"])
    preds = {arm: load_predictions(pred_dir / f"predictions_{arm}.jsonl") for arm in LAVIPLAN_ARMS}
    baseline = score_rows(test, straight_baseline(test))
    scenes = {arm: _penalised(score_rows(test, preds[arm]), baseline) for arm in LAVIPLAN_ARMS}

    def answer(line: dict[str, Any], s: Any) -> str | None:
        pts = parse_trajectory(line["completion"]) if "completion" in line else line["trajectory"]
        return _maneuver(pts, s.width, s.height)

    gen = GenerationConfig(batch_size=16, max_new_tokens=int(block["budget"]["max_completion_length"]))
    sft = block["models"]["sft"]
    models = {"sft": sft, "sft_same_samples": block["models"]["sft_same_samples"], "rft": block["models"]["rft"]}
    with clock.stage("gate"):
        dev_lines = {arm: predict_roadwork(m, dev, gen, progress=False, keep_text=arm == "sft")
                     for arm, m in models.items()}
        answered = {arm: [answer(line, s) for line, s in zip(lines, dev)] for arm, lines in dev_lines.items()}
        truth = [_maneuver(s.trajectory, s.width, s.height) for s in dev]
        probe = dev[: cfg.gate.probe_rows]
        images = _rolled([s.image_path for s in probe], cfg.gate.roll)
        swapped = [dataclasses.replace(s, image_path=p) for s, p in zip(probe, images)]
        other = predict_roadwork(sft, swapped, gen, progress=False)
        changed = [answer(x, s) != a for x, s, a in zip(other, probe, answered["sft"])]
        prompt = prompt_config_for(sft)
        gate = _dev_gate(cfg, sft, [sample_to_row(s, prompt) for s in probe], [x["text"] for x in dev_lines["sft"]],
                         changed, answered, truth, "sft")

    diagnostics = dict(block["rft_diagnostics"])
    diagnostics["distinct_answers"] = {  # on the test scenes: does an arm collapse to one manoeuvre?
        arm: len({_maneuver(preds[arm].get(s.id), s.width, s.height) for s in test} - {None}) for arm in LAVIPLAN_ARMS}
    diagnostics["parse_rate"] = {arm: block[arm]["all"]["parse_rate"] for arm in LAVIPLAN_ARMS}
    if cfg.laviplan.sample_prompts:
        g = int(block["budget"]["num_generations"])
        with clock.stage("sampling_diagnostic"):
            diagnostics["sft_sampling"] = _laviplan_sampling(sft, dev[: cfg.laviplan.sample_prompts], g, seed,
                                                             int(block["budget"]["max_completion_length"]))
    return {"system": "laviplan", "seed": seed, "scenes": scenes, "gate": gate, "diagnostics": diagnostics,
            "arms": block["arms"], "setup": block["setup"], "seconds": round(time.perf_counter() - t0, 1),
            "cpu_seconds": clock.cpu_seconds()}


# --------------------------------------------------------------------------- advisor


def _advisor_rows(scenes_path: Path, split: str) -> list[dict[str, Any]]:
    """DAG-style prompt rows of the synth-bev ``split`` (``test``: the claims; ``val``: the gate)."""
    from laviplan.data.advice import dag_prompt_rows, load_scene_split

    return dag_prompt_rows(*load_scene_split(SimpleNamespace(annotations=str(scenes_path), images_root=None), split))


def _advisor_sampling(model: str, rows: list[dict[str, Any]], generations: int, seed: int) -> dict[str, Any]:
    """Does the SIP policy ever sample the expert's primitive? pass@G against greedy accuracy."""
    from laviplan.actions import parse_action
    from laviplan.answers import read_action
    from laviplan.eval.advice import advise_scenes
    from laviplan.eval.generate import GenerationConfig

    greedy = advise_scenes(model, rows, GenerationConfig(batch_size=20, max_new_tokens=64))
    sampled = advise_scenes(model, [r for r in rows for _ in range(generations)],
                            GenerationConfig(batch_size=32, max_new_tokens=64, do_sample=True, temperature=1.0, seed=seed))
    gold = [parse_action(r["primitive"]) for r in rows]
    g_ok = [read_action(c) == t for c, t in zip(greedy, gold)]
    any_ok = [any(read_action(c) == gold[i] for c in sampled[i * generations : (i + 1) * generations])
              for i in range(len(rows))]
    wrong = [i for i, ok in enumerate(g_ok) if not ok]
    return {"prompts": len(rows), "generations": generations,
            "greedy_accuracy": round(sum(g_ok) / len(rows), 4),
            "pass_at_g": round(sum(any_ok) / len(rows), 4),
            "greedy_wrong_but_sampled_right": round(sum(any_ok[i] for i in wrong) / len(wrong), 4) if wrong else None}


def advisor_gate(cfg: ReproduceConfig, models: dict[str, str], scenes_path: Path) -> dict[str, Any]:
    """The advisor's gate on the first ``advisor.dev_scenes`` scenes of synth-bev's ``val`` split:
    every arm of ``models`` (arm -> model folder; ``sip`` is the gated one) answers them greedily,
    and the SIP model's own answers on the probe rows are scored with their own and with rolled
    images (:func:`_dev_gate`)."""
    from laviplan.actions import format_action, parse_action
    from laviplan.answers import read_action
    from laviplan.eval.advice import advise_scenes
    from laviplan.eval.generate import GenerationConfig

    def classes(completions: list[str]) -> list[str | None]:
        return [format_action(a) if (a := read_action(c)) is not None else None for c in completions]

    dev = _advisor_rows(scenes_path, "val")[: cfg.advisor.dev_scenes]
    gen = GenerationConfig(batch_size=20, max_new_tokens=64)
    own = {arm: advise_scenes(str(model), dev, gen) for arm, model in models.items()}
    answered = {arm: classes(c) for arm, c in own.items()}
    sip = str(models["sip"])
    probe = dev[: cfg.gate.probe_rows]
    images = _rolled([r["images"] for r in probe], cfg.gate.roll)
    other = classes(advise_scenes(sip, [{**r, "images": im} for r, im in zip(probe, images)], gen))
    changed = [x != a for x, a in zip(other, answered["sip"])]
    truth = [format_action(parse_action(r["primitive"])) for r in dev]
    return _dev_gate(cfg, sip, probe, own["sip"], changed, answered, truth, "sip")


def run_advisor(cfg: ReproduceConfig, seed: int, folder: Path, scenes_path: Path) -> dict[str, Any]:
    """The advisor: SIP, SIP + same steps, DAG-regex, DAG-BAR; per-scene all-match on the test
    split; the gate of the SIP model on the val split (dev scenes)."""
    from laviplan.actions import format_action, parse_action
    from laviplan.answers import read_action
    from laviplan.pipeline import advisor as stage

    t0 = time.perf_counter()
    clock.reset()
    block = stage.run(stage_config("advisor", cfg.advisor.setup), folder, seed, scenes_path)
    arms = [arm for arm in ADVISOR_ARMS if arm in block["models"]]
    rows = _advisor_rows(scenes_path, "test")
    gold = {r["id"]: parse_action(r["primitive"]) for r in rows}
    scenes, distinct = {}, {}
    for arm in arms:
        lines = [json.loads(x) for x in (Path(folder) / "advice" / f"predictions_{arm}.jsonl").read_text().splitlines() if x]
        comp = {x["token"]: x["completion"] for x in lines}
        pred = {t: read_action(comp[t]) for t in gold}
        scenes[arm] = [{"id": t, "match": float(pred[t] == gold[t]), "parsed": pred[t] is not None} for t in gold]
        distinct[arm] = len({format_action(a) for a in pred.values() if a is not None})

    with clock.stage("gate"):
        gate = advisor_gate(cfg, {arm: block["models"][arm] for arm in arms}, scenes_path)
    diagnostics = {"dag": block["diagnostics"], "distinct_answers": distinct,  # on the test scenes
                   "parse_rate": {arm: block[arm]["parse_rate"] for arm in arms}}
    if cfg.advisor.sample_prompts:
        g = int(block["budget"]["num_generations"])
        with clock.stage("sampling_diagnostic"):
            diagnostics["sip_sampling"] = _advisor_sampling(block["models"]["sip"], rows[: cfg.advisor.sample_prompts], g, seed)
    budgets = {**block["budget"], **(block.get("arms") or {})}
    return {"system": "advisor", "seed": seed, "scenes": scenes, "gate": gate, "diagnostics": diagnostics,
            "arms": budgets, "setup": block["setup"], "models": block["models"], "seconds": round(time.perf_counter() - t0, 1),
            "cpu_seconds": clock.cpu_seconds()}


# --------------------------------------------------------------------------- planner


def run_planner(cfg: ReproduceConfig, seed: int, folder: Path, scenes_path: Path, advisor_model: Path) -> dict[str, Any]:
    """The diffusion head: reference, BC-only control, GRPO; per-scene PDMS with the advisor's advice."""
    from laviplan.pipeline import planner as stage

    t0 = time.perf_counter()
    clock.reset()
    advice = {"advisor_model": str(advisor_model), "scenes": str(scenes_path)}
    block = stage.run(stage_config("planner", cfg.planner.setup), folder, seed, scenes_path, advice=advice)
    if "advisor" not in block["joint"]:
        raise RuntimeError(f"planner seed {seed}: the advisor {advisor_model} was not used")
    scenes = {}
    for arm in PLANNER_ARMS + OPTIONAL_PLANNER_ARMS:
        path = Path(block["eval_dir"]) / "advisor" / arm / "scenes.jsonl"
        if arm in OPTIONAL_PLANNER_ARMS and not path.is_file():
            continue
        lines = path.read_text().splitlines()
        scenes[arm] = [{"id": r["token"], "pdms": r["pdms"], "nc": r["nc"], "aligned": r.get("aligned")}
                       for r in map(json.loads, lines)]
    diag = dict(block["diagnostics"])
    diag.pop("reward_weights", None)
    return {"system": "planner", "seed": seed, "scenes": scenes, "gate": None, "diagnostics": diag,
            "joint": block["joint"], "arms": {"updates_per_arm": diag.get("updates_per_arm")},
            "seconds": round(time.perf_counter() - t0, 1), "cpu_seconds": clock.cpu_seconds()}
