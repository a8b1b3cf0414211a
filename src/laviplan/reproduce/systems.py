"""One seed of one system: train its arms, score them per test scene, measure the gate.

Each function runs the demo's stage code (:mod:`laviplan.demo`) at the sizes of
:class:`~laviplan.reproduce.config.ReproduceConfig` on the shared datasets, then returns a
JSON-ready dict::

    {"system", "seed", "scenes": {arm: [{"id", ...per-scene values}]}, "gate": {...} | None,
     "diagnostics": {...}, "arms": {...}, "seconds": ...}

The per-scene values are what :mod:`laviplan.reproduce.report` pairs across arms.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from laviplan.reproduce.config import ReproduceConfig

__all__ = ["run_laviplan", "run_advisor", "run_planner", "LAVIPLAN_ARMS", "ADVISOR_ARMS", "PLANNER_ARMS"]

LAVIPLAN_ARMS = ("sft", "sft_same_samples", "rft")
ADVISOR_ARMS = ("sip", "dag_regex", "dag_bar")
PLANNER_ARMS = ("reference", "reference_same_steps", "rft")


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


def run_laviplan(cfg: ReproduceConfig, seed: int, folder: Path, data_dir: Path) -> dict[str, Any]:
    """LaViPlan: SFT, then RFT and SFT + same samples; per-scene ADE%/FDE%; the SFT model's gate."""
    from laviplan.data.prompts import sample_to_row
    from laviplan.data.roadwork import load_roadwork
    from laviplan.demo import laviplan as stage
    from laviplan.eval.generate import prompt_config_for
    from laviplan.eval.image_use import image_use
    from laviplan.eval.roadwork import load_predictions, score_rows
    from laviplan.reproduce.gate import class_stats, gate_verdict

    t0 = time.perf_counter()
    n = cfg.laviplan.test_scenes
    setup = {**cfg.laviplan.setup, "data_dir": str(data_dir), "eval_samples": n}
    block = stage.run(folder, seed, {}, setup=setup)
    _, val_ann = synth_road_files(data_dir)
    val = load_roadwork(val_ann, images_root=data_dir)
    test = val[:n]
    pred_dir = Path(block["models"]["predictions"])
    preds = {arm: load_predictions(pred_dir / f"predictions_{arm}.jsonl") for arm in LAVIPLAN_ARMS}
    scenes = {arm: score_rows(test, preds[arm]) for arm in LAVIPLAN_ARMS}

    sft = block["models"]["sft"]
    prompt = prompt_config_for(sft)
    probe = [sample_to_row(s, prompt) for s in test[: cfg.gate.probe_rows]]
    truth = [_maneuver(s.trajectory, s.width, s.height) for s in test]
    answered = {arm: [_maneuver(preds[arm].get(s.id), s.width, s.height) for s in test] for arm in LAVIPLAN_ARMS}
    gate = gate_verdict(image_use(sft, probe, roll=cfg.gate.roll), class_stats(answered["sft"], truth, cfg.gate.support))

    diagnostics = dict(block["rft_diagnostics"])
    diagnostics["distinct_answers"] = {arm: len({a for a in answered[arm] if a is not None}) for arm in LAVIPLAN_ARMS}
    diagnostics["parse_rate"] = {arm: block[arm]["all"]["parse_rate"] for arm in LAVIPLAN_ARMS}
    extra = val[n : n + cfg.laviplan.sample_prompts] or test[: cfg.laviplan.sample_prompts]
    if cfg.laviplan.sample_prompts:
        g = int(block["setup"]["num_generations"])
        diagnostics["sft_sampling"] = _laviplan_sampling(sft, extra, g, seed, int(block["setup"]["max_completion_length"]))
    return {"system": "laviplan", "seed": seed, "scenes": scenes, "gate": gate, "diagnostics": diagnostics,
            "arms": block["arms"], "setup": block["setup"], "seconds": round(time.perf_counter() - t0, 1)}


# --------------------------------------------------------------------------- advisor


def _advisor_rows(scenes_path: Path) -> list[dict[str, Any]]:
    from laviplan.data.advice import dag_prompt_rows, load_scene_split

    return dag_prompt_rows(*load_scene_split(SimpleNamespace(annotations=str(scenes_path), images_root=None), "test"))


def _probe_rows(rows: list[dict[str, Any]], scenes_path: Path, rationale: list[str]) -> list[dict[str, Any]]:
    """Test rows with the SIP decision-row target: the template teacher's rationale, then the
    expert primitive (teacher-forced scoring only; test scenes are never training rows)."""
    from laviplan.answers import format_completion
    from laviplan.data.advice import template_qa
    from laviplan.data.scenes import read_scenes

    by_token = {s.token: s for s in read_scenes(scenes_path)}
    out = []
    for r in rows:
        qa = {q[0]: q[3] for q in template_qa(by_token[r["id"]])}
        think = " ".join(qa[q] for q in rationale if q in qa) or "The scene is clear."
        out.append({**r, "completion": [{"role": "assistant", "content": format_completion(think, r["primitive"])}]})
    return out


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


def run_advisor(cfg: ReproduceConfig, seed: int, folder: Path, scenes_path: Path) -> dict[str, Any]:
    """The advisor: SIP, DAG-regex, DAG-BAR; per-scene all-match; the SIP model's gate."""
    from laviplan.actions import format_action, parse_action
    from laviplan.answers import read_action
    from laviplan.demo import advice as stage
    from laviplan.eval.image_use import image_use
    from laviplan.reproduce.gate import class_stats, gate_verdict

    t0 = time.perf_counter()
    block = stage.run(folder, seed, {}, setup=cfg.advisor.setup, scenes=scenes_path)
    rows = _advisor_rows(scenes_path)
    gold = {r["id"]: parse_action(r["primitive"]) for r in rows}
    scenes, answered = {}, {}
    for arm in ADVISOR_ARMS:
        lines = [json.loads(x) for x in (Path(folder) / "advice" / f"predictions_{arm}.jsonl").read_text().splitlines() if x]
        comp = {x["token"]: x["completion"] for x in lines}
        pred = {t: read_action(comp[t]) for t in gold}
        scenes[arm] = [{"id": t, "match": float(pred[t] == gold[t]), "parsed": pred[t] is not None} for t in gold]
        answered[arm] = [format_action(pred[t]) if pred[t] is not None else None for t in gold]
    truth = [format_action(gold[t]) for t in gold]
    sip = block["models"]["sip"]
    from laviplan.data.advice import AdviceDataOptions
    from laviplan.train.trl_glue import read_data_section

    trained = read_data_section(sip)  # the probe's targets use the SIP run's own rationale questions
    rationale = AdviceDataOptions.model_validate(getattr(trained, "options", None) or {}).rationale
    probe = _probe_rows(rows[: cfg.gate.probe_rows], scenes_path, rationale)
    gate = gate_verdict(image_use(sip, probe, roll=cfg.gate.roll), class_stats(answered["sip"], truth, cfg.gate.support))
    diagnostics = {"dag": block["diagnostics"],
                   "distinct_answers": {arm: len({a for a in answered[arm] if a}) for arm in ADVISOR_ARMS},
                   "parse_rate": {arm: block[arm]["parse_rate"] for arm in ADVISOR_ARMS}}
    if cfg.advisor.sample_prompts:
        g = int(block["setup"]["num_generations"])
        diagnostics["sip_sampling"] = _advisor_sampling(sip, rows[: cfg.advisor.sample_prompts], g, seed)
    return {"system": "advisor", "seed": seed, "scenes": scenes, "gate": gate, "diagnostics": diagnostics,
            "arms": {"dag_steps": block["setup"]["dag_steps"], "dag_prompts_per_step": block["setup"]["dag_prompts_per_step"],
                     "num_generations": block["setup"]["num_generations"]},
            "setup": block["setup"], "models": block["models"], "seconds": round(time.perf_counter() - t0, 1)}


# --------------------------------------------------------------------------- planner


def run_planner(cfg: ReproduceConfig, seed: int, folder: Path, scenes_path: Path, advisor_model: Path) -> dict[str, Any]:
    """The diffusion head: reference, BC-only control, GRPO; per-scene PDMS with the advisor's advice."""
    from laviplan.demo import planner as stage

    t0 = time.perf_counter()
    summary = {"advice": {"advisor_model": str(advisor_model), "scenes": str(scenes_path)}}
    block = stage.run(folder, seed, summary, setup={"pretrain_steps": cfg.planner.pretrain_steps,
                                                    "rft_steps": cfg.planner.rft_steps}, scenes=scenes_path)
    if "advisor" not in block["joint"]:
        raise RuntimeError(f"planner seed {seed}: the advisor {advisor_model} was not used")
    scenes = {}
    for arm in PLANNER_ARMS:
        lines = (Path(block["eval_dir"]) / "advisor" / arm / "scenes.jsonl").read_text().splitlines()
        scenes[arm] = [{"id": r["token"], "pdms": r["pdms"], "nc": r["nc"], "aligned": r.get("aligned")}
                       for r in map(json.loads, lines)]
    diag = dict(block["diagnostics"])
    diag.pop("reward_weights", None)
    return {"system": "planner", "seed": seed, "scenes": scenes, "gate": None, "diagnostics": diag,
            "joint": block["joint"], "arms": {"updates_per_arm": diag.get("updates_per_arm")},
            "seconds": round(time.perf_counter() - t0, 1)}
