"""Stage ``advice``: the motion advisor of Driving with Advice, in miniature, on the CPU.

Its settings (:class:`~laviplan.pipeline.stage_config.AdvisorStage`, ``configs/demo/advisor.yaml``):
the shipped recipes ``configs/advice/tiny_sip.yaml`` (the curriculum, SIP and the control),
``tiny_dag.yaml`` and ``tiny_regex_dag.yaml`` with the stage's overrides.

Synth-bev scenes (the demo's shared set, :func:`laviplan.pipeline.reuse.shared_scenes`, also the
planner stage's) -> template-teacher QA labels (the SIP pool) -> tiny Qwen2-VL -> (optionally) a text-free
curriculum on one question the picture answers -> SIP (QA SFT on the SIP pool, the shipped
``configs/advice/tiny_sip.yaml``) -> DAG on the DAG pool (train scenes SIP never
saw, :func:`laviplan.data.advice.scene_pool`) with the binary alignment reward (``tiny_dag.yaml``)
and, as the paper's ablation, DAG with the partial regex reward (``tiny_regex_dag.yaml``), both
from the same SIP model for the same number of GRPO steps. Each model is evaluated greedily on
the held-out test scenes.

Returns ``summary["advice"]``::

    {"sip": {"all_match", "direction_acc", "speed_acc", "parse_rate"}, "dag_regex": {...},
     "dag_bar": {...}, "diagnostics": {...}, "setup": {the stage config},
     "budget": {"dag_steps", "dag_prompts_per_step", "num_generations"}, ...}

and writes ``<out>/advice/`` (QA, runs, predictions, confusion PNGs, ``table.md``). A re-run
reuses the stage's results only when seed, sizes and code match (and says so); the DAG-BAR advisor
(``advisor_model``) is what the planner stage's joint table asks for advice.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from laviplan.pipeline.stage_config import AdvisorStage, configs_dir, recipe

log = logging.getLogger(__name__)

def _recipe(cfg: AdvisorStage, role: str, model: Path, scenes: Path, out: Path, seed: int, *sections, more=()):
    """The shipped recipe of ``role`` (``cfg.recipes``) with this run's paths and seed, then
    ``sections`` of dotted overrides, then ``more`` (``key=value``, derived by the stage)."""
    from laviplan.train.rft_config import RFTConfig
    from laviplan.train.sft_config import SFTRunConfig

    model_cls = RFTConfig if role in ("dag_bar", "dag_regex") else SFTRunConfig
    paths = [f"seed={seed}", f"output_dir={out}", f"model.name_or_path={model}", f"data.annotations={scenes}"]
    return recipe(model_cls, configs_dir() / cfg.recipes[role], *sections, paths=paths, after=more)


def _freeze(cfg: AdvisorStage) -> dict[str, Any]:
    return {"model.freeze": list(cfg.stage.freeze)} if cfg.stage.freeze else {}


def _sip_config(cfg: AdvisorStage, model: Path, scenes: Path, qa: Path, out: Path, seed: int, *sections, more=()):
    """The SIP recipe (``recipes.sip``) with this stage's paths, seed and QA file, then ``sections``."""
    return _recipe(cfg, "sip", model, scenes, out, seed, *sections, more=(f"data.options.qa={qa}", *more))


def _train_curriculum(cfg: AdvisorStage, model: Path, scenes: Path, qa: Path, out: Path,
                      seed: int) -> tuple[Path, dict[str, Any]]:
    """Stage 0 (``stage.curriculum``): SIP's own rows, recipe and pool, cut to the QA rows of the
    ``curriculum`` section's questions asked without the ego-status line (no decision rows), for its
    ``train.max_steps``;
    nothing frozen, so the tower learns to see. Returns the final model and what the stage did.

    With ``stage.curriculum_stop_loss`` the stage trains on the SIP pool less a
    ``curriculum_holdout`` share of its scenes, and stops at the first check (every
    ``curriculum_check_every`` steps) at which those scenes' rows score a mean NLL under
    ``curriculum_stop_loss``; ``train.max_steps`` is then the cap. The held-out scenes are SIP-pool
    scenes, never the gate's (val) or the test scenes; SIP itself trains on the whole pool afterwards."""
    from laviplan.data.advice import AdviceDataOptions
    from laviplan.eval.heldout import HeldOutLoss
    from laviplan.train.rows import build_rows
    from laviplan.train.sft import run_sft

    st = cfg.stage
    full = _sip_config(cfg, model, scenes, qa, out, seed, cfg.curriculum)
    cap = full.train.max_steps
    stop = st.curriculum_stop_loss
    if stop is None:
        return run_sft(full) / "final", {"steps": cap, "stop_loss": None}
    from laviplan.models.vlm import load_processor

    fraction = AdviceDataOptions.model_validate(full.data.options or {}).sip_fraction * (1.0 - float(st.curriculum_holdout))
    train = _sip_config(cfg, model, scenes, qa, out, seed, cfg.curriculum, more=(f"data.options.sip_fraction={fraction}",))
    trained = {r["source_id"] for r in build_rows(train.data, seed, with_completion=True)}
    held = [r for r in build_rows(full.data, seed, with_completion=True) if r["source_id"] not in trained]
    if not held:
        raise ValueError(f"curriculum_holdout={st.curriculum_holdout} holds out no SIP-pool scene")
    check = HeldOutLoss(held[: st.curriculum_holdout_rows], load_processor(str(model)),
                        every=st.curriculum_check_every, stop_below=float(stop))
    run_dir = run_sft(train, extra_callbacks=[check])
    steps = int(json.loads((run_dir / "metrics.json").read_text())["train/steps"])
    return run_dir / "final", {"steps": steps, "cap": cap, "stop_loss": stop,
                               "stopped_at": check.stopped_at, "heldout_rows": len(check.rows),
                               "heldout_scenes": sorted({r["source_id"] for r in check.rows}), "heldout": check.history}


def _train_sip(cfg: AdvisorStage, model: Path, scenes: Path, qa: Path, out: Path, seed: int) -> Path:
    from laviplan.train.sft import run_sft

    return run_sft(_sip_config(cfg, model, scenes, qa, out, seed, cfg.sip, _freeze(cfg))) / "final"


def _dag_config(cfg: AdvisorStage, role: str, model: Path, scenes: Path, out: Path, seed: int):
    """DAG (``recipes.dag_bar`` / ``dag_regex``) with the ``dag`` section's overrides."""
    return _recipe(cfg, role, model, scenes, out, seed, cfg.dag, _freeze(cfg))


def _train_same_steps(cfg: AdvisorStage, sip: Path, scenes: Path, qa: Path, out: Path, seed: int,
                      dag_dir: Path | None = None) -> Path:
    """The equal-budget control of DAG: the SIP model trained on, instead of GRPO, the *decision
    rows* (the template rationale and the expert primitive) of exactly the DAG-pool prompts that
    DAG-BAR visited, in its order (``data.visits``), for the same optimiser steps, DAG's prompts
    per step as rows per step, at ``stage.control_lr`` (None: DAG's lr; the ``control`` section:
    constant). ``dag_dir`` is the DAG-BAR run it matches (default: ``dag_bar`` beside ``out``);
    ``qa`` holds the DAG pool's template labels (:func:`label_dag_pool`)."""
    from laviplan.train.sft import run_sft

    dag_dir = dag_dir or out.parent / "dag_bar"
    dag = _dag_config(cfg, "dag_bar", sip, scenes, dag_dir, seed)
    same = (f"data.visits={dag_dir}",  # the prompts DAG-BAR visited, in its order
            f"train.max_steps={dag.train.max_steps}", f"train.lr={_control_lr(cfg, dag)}",
            f"train.per_device_batch_size={dag.train.per_device_batch_size // dag.grpo.num_generations}")
    return run_sft(_sip_config(cfg, sip, scenes, qa, out, seed, cfg.control, _freeze(cfg), more=same)) / "final"


def _control_lr(cfg: AdvisorStage, dag) -> float:
    """The control's lr: ``stage.control_lr``, else DAG-BAR's."""
    return dag.train.lr if cfg.stage.control_lr is None else cfg.stage.control_lr


def _budget(cfg: AdvisorStage, root: Path, scenes: Path, seed: int) -> dict[str, Any]:
    """DAG's steps, prompts per step and group size, as its recipe and overrides set them."""
    dag = _dag_config(cfg, "dag_bar", root / "sip" / "final", scenes, root / "dag_bar", seed)
    g = dag.grpo.num_generations
    return {"dag_steps": dag.train.max_steps, "dag_prompts_per_step": dag.train.per_device_batch_size // g,
            "num_generations": g, "dag_lr": dag.train.lr, "control_lr": _control_lr(cfg, dag)}


def _budgets(root: Path, budget: dict[str, Any]) -> dict[str, Any]:
    """Measured steps and DAG-pool samples seen of DAG-BAR and of its same-steps control."""
    dag_steps = _diagnostics(root / "dag_bar")["steps"]
    p = budget["dag_prompts_per_step"]
    arms: dict[str, Any] = {"dag_bar": {"steps": dag_steps, "prompts_per_step": p, "samples_seen": dag_steps * p,
                                        "completions": dag_steps * p * budget["num_generations"]}}
    if (root / "sip_same_steps" / "metrics.json").is_file():
        steps = int(json.loads((root / "sip_same_steps" / "metrics.json").read_text())["train/steps"])
        arms["sip_same_steps"] = {"steps": steps, "batch": p, "samples_seen": steps * p}
        from laviplan.train.rows import read_visits

        arms["dag_bar"]["prompts_visited"] = len(read_visits(root / "dag_bar"))  # the control's rows, in order
        arms["equal"] = steps == dag_steps and arms["dag_bar"]["prompts_visited"] >= steps * p
        if not arms["equal"]:
            log.warning("the compared arms differ: %s", arms)
    return arms


def _train_dag(cfg: AdvisorStage, role: str, model: Path, scenes: Path, out: Path, seed: int) -> Path:
    from laviplan.train.rft import run_rft

    run_rft(_dag_config(cfg, role, model, scenes, out, seed))
    return out / "final"


def _evaluate(model: Path, scenes: Path, out: Path, name: str, split: str) -> dict[str, Any]:
    from types import SimpleNamespace

    from laviplan.actions import parse_action
    from laviplan.data.advice import dag_prompt_rows, load_scene_split
    from laviplan.eval.advice import advise_scenes, draw_confusion, score_advice
    from laviplan.eval.generate import GenerationConfig

    rows = dag_prompt_rows(*load_scene_split(SimpleNamespace(annotations=str(scenes), images_root=None),
                                             split))
    comps = advise_scenes(str(model), rows, GenerationConfig(batch_size=20, max_new_tokens=64))
    preds = {r["id"]: c for r, c in zip(rows, comps)}
    (out / f"predictions_{name}.jsonl").write_text("".join(json.dumps({"token": k, "completion": v}) + "\n" for k, v in preds.items()))
    m = score_advice(preds, {r["id"]: parse_action(r["primitive"]) for r in rows})
    draw_confusion(m["confusion"], out / f"confusion_{name}.png", title=f"advice confusion, {name}")
    return {k: m[k] for k in ("n", "all_match", "direction_acc", "speed_acc", "parse_rate")}


def _diagnostics(run_dir: Path) -> dict[str, Any]:
    """What a DAG run did: reward spread within groups, KL, share well formatted, by half."""
    rows = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines() if x.strip()]
    rows = [r for r in rows if "train/loss" in r]

    def mean(key: str, part: slice = slice(None)) -> float | None:
        xs = [r[key] for r in rows[part] if r.get(key) is not None]
        return round(sum(xs) / len(xs), 4) if xs else None

    half = max(1, len(rows) // 2)
    return {
        "steps": len(rows),
        "reward_first_half": mean("train/reward", slice(None, half)),
        "reward_second_half": mean("train/reward", slice(half, None)),
        "reward_group_std_mean": mean("train/reward_group_std"),
        "frac_reward_zero_std_mean": mean("train/frac_reward_zero_std"),  # trl's
        "zero_spread_groups_mean": mean("train/reward_zero_spread_groups"),  # ours: alike for every option
        "kl_mean": mean("train/kl"),
        "well_formed_second_half": mean("train/completions/well_formed", slice(half, None)),
    }


def label_sip_pool(scenes: Path, qa: Path, seed: int) -> None:
    """The perceived teacher's QA (seeded by ``seed``) of the SIP pool's scenes, written to ``qa``:
    the curriculum's and SIP's rows. DAG's prompts come from the other pool."""
    from laviplan.data.advice import ego_status_text, select_scenes, template_qa
    from laviplan.data.scenes import read_scenes
    from laviplan.data.teacher import TeacherConfig, label_scenes

    label_scenes(select_scenes(read_scenes(scenes), "sip"), TeacherConfig(kind="perceived", seed=seed), qa,
                 lambda s: None, ego_status_text, template_qa=template_qa)


def label_dag_pool(scenes: Path, qa: Path) -> None:
    """The template teacher's QA of the DAG pool's scenes, written to ``qa``: the decision rows
    (template rationale, expert primitive) of DAG's same-steps control."""
    from laviplan.data.advice import ego_status_text, select_scenes, template_qa
    from laviplan.data.scenes import read_scenes
    from laviplan.data.teacher import TeacherConfig, label_scenes

    label_scenes(select_scenes(read_scenes(scenes), "dag"), TeacherConfig(kind="template"), qa,
                 lambda s: None, ego_status_text, template_qa=template_qa)


def run(cfg: AdvisorStage, out: Path, seed: int, scenes: Path) -> dict[str, Any]:
    """The advisor stage of ``cfg`` on the synth-bev ``scenes``; see the module docstring."""
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm
    from laviplan.pipeline.clock import stage
    from laviplan.pipeline.reuse import reusable, write_stamp

    scenes = Path(scenes)
    root = Path(out) / "advice"
    setup = cfg.model_dump(mode="json")
    sizes = {**setup, "scenes": str(scenes)}
    if reusable(root, seed, sizes, "the advisor stage") and (root / "result.json").is_file():
        result = json.loads((root / "result.json").read_text())
        print("\n" + (root / "table.md").read_text())
        return result
    root.mkdir(parents=True, exist_ok=True)
    qa = root / "qa_template.jsonl"
    control = cfg.stage.sip_same_steps
    with stage("data"):
        label_sip_pool(scenes, qa, seed)
        if control:  # the control's decision rows: the template teacher on the DAG pool
            qa_dag = root / "qa_template_dag.jsonl"
            label_dag_pool(scenes, qa_dag)

    tiny = root / "tiny"
    build_tiny_vlm(TinyVLMConfig(seed=seed, **cfg.stage.model), tiny)

    start, curriculum = tiny, None
    if cfg.stage.curriculum:
        with stage("curriculum"):
            start, curriculum = _train_curriculum(cfg, tiny, scenes, qa, root / "curriculum", seed)
    with stage("sip"):
        sip = _train_sip(cfg, start, scenes, qa, root / "sip", seed)
    split = cfg.stage.eval_split
    with stage("eval"):
        results = {"sip": _evaluate(sip, scenes, root, "sip", split)}
    diagnostics = {}
    for key in ("dag_regex", "dag_bar"):
        with stage(key):
            final = _train_dag(cfg, key, sip, scenes, root / key, seed)
        with stage("eval"):
            results[key] = _evaluate(final, scenes, root, key, split)
        diagnostics[key] = _diagnostics(root / key)
    models = {"sip": str(sip), "dag_regex": str(root / "dag_regex" / "final"), "dag_bar": str(root / "dag_bar" / "final")}
    if start != tiny:
        models["curriculum"] = str(start)
    if control:
        with stage("control"):
            same = _train_same_steps(cfg, sip, scenes, qa_dag, root / "sip_same_steps", seed)
        with stage("eval"):
            results["sip_same_steps"] = _evaluate(same, scenes, root, "sip_same_steps", split)
        models["sip_same_steps"] = str(same)
    budget = _budget(cfg, root, scenes, seed)

    table = [
        "| Method | all-match | direction | speed | parsed |",
        "|---|---|---|---|---|",
    ]
    labels = {"sip": "SIP only", "sip_same_steps": "SIP + DAG-pool decision rows, same steps (control)",
              "dag_regex": "SIP + DAG (regex reward)", "dag_bar": "SIP + DAG (BAR)"}
    for key, label in labels.items():
        if key not in results:
            continue
        r = results[key]
        table.append(f"| {label} | {100 * r['all_match']:.1f}% | {100 * r['direction_acc']:.1f}% | "
                     f"{100 * r['speed_acc']:.1f}% | {100 * r['parse_rate']:.1f}% |")
    n_test = results["sip"]["n"]
    text = (f"Motion advisor on {n_test} held-out synth-bev scenes (greedy)\n\n" + "\n".join(table) + "\n\n"
            f"Every row is scored on the same {n_test} test scenes (an unparsed answer counts as wrong); both DAG "
            f"runs start from the SIP model with {budget['dag_steps']} GRPO steps of {budget['dag_prompts_per_step']} "
            "prompts from the DAG pool, scenes SIP never trained on"
            + (f"; the control trains the SIP model on those scenes' decision rows for the same steps, "
               f"{budget['dag_prompts_per_step']} rows per step" if "sip_same_steps" in results else "") + ".\n")
    (root / "table.md").write_text(text)
    print("\n" + text)
    result = {**results, "diagnostics": diagnostics, "setup": setup, "budget": budget, "scenes": str(scenes),
              "curriculum": curriculum, "advisor_model": str(root / "dag_bar" / "final"), "models": models,
              "arms": _budgets(root, budget)}
    (root / "result.json").write_text(json.dumps(result, indent=2))
    write_stamp(root, seed, sizes)
    return result
