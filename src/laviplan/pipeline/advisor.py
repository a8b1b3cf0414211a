"""Demo stage ``advice``: the motion advisor of Driving with Advice, in miniature, on the CPU.

The demo's shared synth-bev scenes (:func:`laviplan.pipeline.reuse.shared_scenes`, also the planner
stage's) -> template-teacher QA labels (the SIP pool) -> tiny Qwen2-VL -> (optionally) a text-free
curriculum on one question the picture answers -> SIP (QA SFT on the SIP pool, the shipped
``configs/advice/tiny_sip.yaml``) -> DAG on the DAG pool (train scenes SIP never
saw, :func:`laviplan.data.advice.scene_pool`) with the binary alignment reward (``tiny_dag.yaml``)
and, as the paper's ablation, DAG with the partial regex reward (``tiny_regex_dag.yaml``), both
from the same SIP model for the same number of GRPO steps. Each model is evaluated greedily on
the held-out test scenes. The shipped configs run with path and size overrides only.

Returns ``summary["advice"]``::

    {"sip": {"all_match", "direction_acc", "speed_acc", "parse_rate"}, "dag_regex": {...},
     "dag_bar": {...}, "diagnostics": {...}, "setup": {...}}

and writes ``<out>/advice/`` (QA, runs, predictions, confusion PNGs, ``table.md``). A re-run
reuses the stage's results only when seed, sizes and code match (and says so); the DAG-BAR advisor
(``advisor_model``) is what the planner stage's joint table asks for advice.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

#: Sizes of the miniature. Every number is copied into the summary.
SETUP: dict[str, Any] = {
    "model": {},  # TinyVLMConfig fields of the advisor's tiny model
    "sip_epochs": 2,
    "sip_max_steps": None,  # at most this many SIP steps (None: the epochs decide)
    "dag_steps": 30,
    "dag_prompts_per_step": 2,
    "num_generations": 8,
    "dag_steps_per_generation": 4,  # one generate call for 4 optimiser steps (64 completions); each step 2 prompts x 8
    "dag_lr": 3e-4,
    "beta": 0.04,
    "temperature": 1.0,
    "eval_split": "test",
    "sip_same_steps": False,  # also train the equal-budget control of DAG (see _train_same_steps)
    # Curriculum before SIP: optimiser steps of SIP-pool QA rows of these questions only, asked
    # without the ego-status line, so the picture is the only source of the answer (0: off). The
    # tiny twin does not learn to read synth-bev from the full SIP; this curriculum (at 64 image
    # tokens, then SIP with the tower frozen) makes it read. Too slow for the demo: off
    # (docs/notebook/2026-12-24_recipe_comments.md).
    "curriculum_steps": 0,
    "curriculum_questions": ["stop"],
    # Train the curriculum to a criterion instead (None: the fixed count): stop at the first check
    # at which a held-out slice of the SIP pool scores its stop answers under this mean NLL;
    # curriculum_steps is then the cap. The held-out NLL tells a seed that reads from a blind one
    # (docs/notebook/2026-12-24_recipe_comments.md).
    "curriculum_stop_loss": None,
    "curriculum_check_every": 100,
    "curriculum_holdout": 0.1,  # the share of SIP-pool scenes the criterion's curriculum holds out
    "curriculum_holdout_rows": 200,  # at most this many of their rows are scored at each check
    # regexes of parameters frozen in SIP and in every stage after it (DAG and its control alike),
    # e.g. ["visual"]: keeps the tower the curriculum taught
    "freeze": [],
}


#: ``LAVIPLAN_DEMO_QUICK=1`` (set by the test suite): the same pipeline in seconds.
QUICK: dict[str, Any] = {"sip_epochs": 1, "dag_steps": 2, "num_generations": 4, "dag_steps_per_generation": 1,
                         "freeze": ["visual"], "curriculum_steps": 6, "curriculum_stop_loss": 1e3,
                         "curriculum_check_every": 2, "curriculum_holdout": 0.3, "curriculum_holdout_rows": 4}


def _setup() -> dict[str, Any]:
    import os

    quick = os.environ.get("LAVIPLAN_DEMO_QUICK", "") not in ("", "0")
    return {**SETUP, **(QUICK if quick else {})}


def _configs_dir() -> Path:
    here = Path(__file__).resolve().parents[3] / "configs"
    return here if here.is_dir() else Path("configs")


def _freeze(setup: dict[str, Any]) -> list[str]:
    return [f"model.freeze={json.dumps(list(setup['freeze']))}"] if setup.get("freeze") else []


def _sip_config(model: Path, scenes: Path, qa: Path, out: Path, seed: int, overrides: list[str]):
    """The shipped ``tiny_sip.yaml`` with this stage's paths and seed, then ``overrides``."""
    from laviplan.config import load_config
    from laviplan.train.sft_config import SFTRunConfig

    return load_config(SFTRunConfig, _configs_dir() / "advice" / "tiny_sip.yaml", [
        f"seed={seed}", f"output_dir={out}", f"model.name_or_path={model}", f"data.annotations={scenes}",
        f"data.options.qa={qa}", "train.save_steps=100000", *overrides,
    ])


def _sft_on_sip_config(model: Path, scenes: Path, qa: Path, out: Path, seed: int, overrides: list[str]) -> Path:
    """``laviplan sft`` on :func:`_sip_config`; returns the final model folder."""
    from laviplan.train.sft import run_sft

    return run_sft(_sip_config(model, scenes, qa, out, seed, overrides)) / "final"


def _train_curriculum(model: Path, scenes: Path, qa: Path, out: Path, seed: int,
                      setup: dict[str, Any]) -> tuple[Path, dict[str, Any]]:
    """Stage 0: SIP's own rows, recipe and pool, cut to the QA rows of ``curriculum_questions``
    asked without the ego-status line (no decision rows), for ``curriculum_steps`` steps; nothing
    frozen, so the tower learns to see. Returns the final model and what the stage did.

    With ``curriculum_stop_loss`` the stage trains on the SIP pool less a ``curriculum_holdout``
    share of its scenes, and stops at the first check (every ``curriculum_check_every`` steps) at
    which those scenes' rows score a mean NLL under ``curriculum_stop_loss``;
    ``curriculum_steps`` is then the cap. The held-out scenes are SIP-pool scenes, never the
    gate's (val) or the test scenes; SIP itself trains on the whole pool afterwards."""
    from laviplan.data.advice import AdviceDataOptions
    from laviplan.eval.heldout import HeldOutLoss
    from laviplan.train.rows import build_rows
    from laviplan.train.sft import run_sft

    overrides = [
        "data.options.decision_rows=false", "data.options.qa_status=false",
        f"data.options.qa_questions={json.dumps(list(setup['curriculum_questions']))}",
        "train.epochs=1", f"train.max_steps={setup['curriculum_steps']}",
    ]
    stop = setup.get("curriculum_stop_loss")
    if stop is None:
        final = _sft_on_sip_config(model, scenes, qa, out, seed, overrides)
        return final, {"steps": setup["curriculum_steps"], "stop_loss": None}
    from laviplan.models.vlm import load_processor

    full = _sip_config(model, scenes, qa, out, seed, overrides)
    fraction = AdviceDataOptions.model_validate(full.data.options or {}).sip_fraction * (1.0 - float(setup["curriculum_holdout"]))
    cfg = _sip_config(model, scenes, qa, out, seed, [*overrides, f"data.options.sip_fraction={fraction}"])
    trained = {r["source_id"] for r in build_rows(cfg.data, seed, with_completion=True)}
    held = [r for r in build_rows(full.data, seed, with_completion=True) if r["source_id"] not in trained]
    if not held:
        raise ValueError(f"curriculum_holdout={setup['curriculum_holdout']} holds out no SIP-pool scene")
    check = HeldOutLoss(held[: setup["curriculum_holdout_rows"]], load_processor(str(model)),
                        every=setup["curriculum_check_every"], stop_below=float(stop))
    run_dir = run_sft(cfg, extra_callbacks=[check])
    steps = int(json.loads((run_dir / "metrics.json").read_text())["train/steps"])
    return run_dir / "final", {"steps": steps, "cap": setup["curriculum_steps"], "stop_loss": stop,
                               "stopped_at": check.stopped_at, "heldout_rows": len(check.rows),
                               "heldout_scenes": sorted({r["source_id"] for r in check.rows}), "heldout": check.history}


def _train_sip(model: Path, scenes: Path, qa: Path, out: Path, seed: int, setup: dict[str, Any]) -> Path:
    return _sft_on_sip_config(model, scenes, qa, out, seed, [
        f"train.epochs={setup['sip_epochs']}",
        *([f"train.max_steps={setup['sip_max_steps']}"] if setup.get("sip_max_steps") else []), *_freeze(setup),
    ])


def _train_same_steps(sip: Path, scenes: Path, qa: Path, out: Path, seed: int, setup: dict[str, Any]) -> Path:
    """The equal-budget control of DAG: the SIP model trained on, instead of GRPO, the *decision
    rows* (the template rationale and the expert primitive) of exactly the DAG-pool prompts that
    DAG-BAR visited, in its order (``data.visits``), for the same optimiser steps,
    ``dag_prompts_per_step`` rows per step at DAG's lr (constant)."""
    return _sft_on_sip_config(sip, scenes, qa, out, seed, [
        "data.options.scene_split=dag", "data.options.qa_rows=false",
        f"data.visits={out.parent / 'dag_bar'}",  # the prompts DAG-BAR visited, in its order
        "train.epochs=1", f"train.max_steps={setup['dag_steps']}",
        f"train.per_device_batch_size={setup['dag_prompts_per_step']}", f"train.lr={setup['dag_lr']}",
        "train.lr_scheduler=constant", "train.warmup_ratio=0.0", "train.logging_steps=1", *_freeze(setup),
    ])


def _budgets(root: Path, setup: dict[str, Any]) -> dict[str, Any]:
    """Measured steps and DAG-pool samples seen of DAG-BAR and of its same-steps control."""
    dag_steps = _diagnostics(root / "dag_bar")["steps"]
    p = setup["dag_prompts_per_step"]
    arms: dict[str, Any] = {"dag_bar": {"steps": dag_steps, "prompts_per_step": p, "samples_seen": dag_steps * p,
                                        "completions": dag_steps * p * setup["num_generations"]}}
    if (root / "sip_same_steps" / "metrics.json").is_file():
        steps = int(json.loads((root / "sip_same_steps" / "metrics.json").read_text())["train/steps"])
        arms["sip_same_steps"] = {"steps": steps, "batch": p, "samples_seen": steps * p}
        from laviplan.train.rows import read_visits

        arms["dag_bar"]["prompts_visited"] = len(read_visits(root / "dag_bar"))  # the control's rows, in order
        arms["equal"] = steps == dag_steps and arms["dag_bar"]["prompts_visited"] >= steps * p
        if not arms["equal"]:
            log.warning("the compared arms differ: %s", arms)
    return arms


def _train_dag(config: str, model: Path, scenes: Path, out: Path, seed: int, setup: dict[str, Any]) -> Path:
    from laviplan.config import load_config
    from laviplan.train.rft import run_rft
    from laviplan.train.rft_config import RFTConfig

    g = setup["num_generations"]
    cfg = load_config(RFTConfig, _configs_dir() / "advice" / config, [
        f"seed={seed}", f"output_dir={out}", f"model.name_or_path={model}", f"data.annotations={scenes}",
        f"train.max_steps={setup['dag_steps']}", f"train.per_device_batch_size={g * setup['dag_prompts_per_step']}",
        f"train.lr={setup['dag_lr']}", f"grpo.num_generations={g}", f"grpo.beta={setup['beta']}",
        f"grpo.temperature={setup['temperature']}", f"grpo.steps_per_generation={setup['dag_steps_per_generation']}",
        "train.save_steps=100000", *_freeze(setup),
    ])
    run_rft(cfg)
    return out / "final"


def _evaluate(model: Path, scenes: Path, out: Path, name: str, setup: dict[str, Any]) -> dict[str, Any]:
    from types import SimpleNamespace

    from laviplan.actions import parse_action
    from laviplan.data.advice import dag_prompt_rows, load_scene_split
    from laviplan.eval.advice import advise_scenes, draw_confusion, score_advice
    from laviplan.eval.generate import GenerationConfig

    rows = dag_prompt_rows(*load_scene_split(SimpleNamespace(annotations=str(scenes), images_root=None),
                                             setup["eval_split"]))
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
        "frac_reward_zero_std_mean": mean("train/frac_reward_zero_std"),
        "kl_mean": mean("train/kl"),
        "well_formed_second_half": mean("train/completions/well_formed", slice(half, None)),
    }


def run(out: Path, seed: int, summary: dict[str, Any], setup: dict[str, Any] | None = None,
        scenes: Path | None = None) -> dict[str, Any]:
    """The advisor stage; ``setup`` overrides :data:`SETUP` key by key and ``scenes`` replaces the
    demo's shared scene set (``laviplan reproduce`` passes both)."""
    from laviplan.data.advice import ego_status_text, select_scenes, template_qa
    from laviplan.data.scenes import read_scenes
    from laviplan.data.teacher import TeacherConfig, label_scenes
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm
    from laviplan.pipeline.clock import stage
    from laviplan.pipeline.reuse import reusable, shared_scenes, write_stamp

    setup = {**_setup(), **(setup or {})}
    scenes = Path(scenes) if scenes is not None else shared_scenes(out, seed)
    root = Path(out) / "advice"
    sizes = {**setup, "scenes": str(scenes)}
    if reusable(root, seed, sizes, "the advisor stage") and (root / "result.json").is_file():
        result = json.loads((root / "result.json").read_text())
        print("\n" + (root / "table.md").read_text())
        return result
    root.mkdir(parents=True, exist_ok=True)
    qa = root / "qa_template.jsonl"
    with stage("data"):
        sip_scenes = select_scenes(read_scenes(scenes), "sip")  # SIP's pool; DAG prompts come from the other one
        label_scenes(sip_scenes, TeacherConfig(kind="perceived", seed=seed), qa, lambda s: None, ego_status_text,
                     template_qa=template_qa)
        if setup.get("sip_same_steps"):  # the control's decision rows: the template teacher on the DAG pool
            qa_dag = root / "qa_template_dag.jsonl"
            label_scenes(select_scenes(read_scenes(scenes), "dag"), TeacherConfig(kind="template"), qa_dag,
                         lambda s: None, ego_status_text, template_qa=template_qa)

    tiny = root / "tiny"
    build_tiny_vlm(TinyVLMConfig(seed=seed, **setup.get("model", {})), tiny)

    start, curriculum = tiny, None
    if setup.get("curriculum_steps"):
        with stage("curriculum"):
            start, curriculum = _train_curriculum(tiny, scenes, qa, root / "curriculum", seed, setup)
    with stage("sip"):
        sip = _train_sip(start, scenes, qa, root / "sip", seed, setup)
    with stage("eval"):
        results = {"sip": _evaluate(sip, scenes, root, "sip", setup)}
    diagnostics = {}
    for key, config in (("dag_regex", "tiny_regex_dag.yaml"), ("dag_bar", "tiny_dag.yaml")):
        with stage(key):
            final = _train_dag(config, sip, scenes, root / key, seed, setup)
        with stage("eval"):
            results[key] = _evaluate(final, scenes, root, key, setup)
        diagnostics[key] = _diagnostics(root / key)
    models = {"sip": str(sip), "dag_regex": str(root / "dag_regex" / "final"), "dag_bar": str(root / "dag_bar" / "final")}
    if start != tiny:
        models["curriculum"] = str(start)
    if setup.get("sip_same_steps"):
        with stage("control"):
            same = _train_same_steps(sip, scenes, qa_dag, root / "sip_same_steps", seed, setup)
        with stage("eval"):
            results["sip_same_steps"] = _evaluate(same, scenes, root, "sip_same_steps", setup)
        models["sip_same_steps"] = str(same)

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
            f"runs start from the SIP model with {setup['dag_steps']} GRPO steps of {setup['dag_prompts_per_step']} "
            "prompts from the DAG pool, scenes SIP never trained on"
            + (f"; the control trains the SIP model on those scenes' decision rows for the same steps, "
               f"{setup['dag_prompts_per_step']} rows per step" if "sip_same_steps" in results else "") + ".\n")
    (root / "table.md").write_text(text)
    print("\n" + text)
    result = {**results, "diagnostics": diagnostics, "setup": setup, "scenes": str(scenes), "curriculum": curriculum,
              "advisor_model": str(root / "dag_bar" / "final"), "models": models, "arms": _budgets(root, setup)}
    (root / "result.json").write_text(json.dumps(result, indent=2))
    write_stamp(root, seed, sizes)
    return result
