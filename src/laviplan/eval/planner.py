"""The joint advisor -> planner pipeline: advice for each scene goes into the diffusion head, whose
trajectory the PDM scorer judges (``laviplan eval navsim --planner DIR --advice none|expert|advisor:DIR|FILE``).

- :func:`load_advice`: ``"none"``, ``"expert"`` (each scene's expert primitive: an oracle),
  ``"advisor:DIR"`` (a saved advisor answers first) or a predictions file of
  ``laviplan eval advice`` (JSONL; one record per scene, keyed by ``token`` or ``id``, advice text
  under ``advice`` / ``prediction`` / ``primitive`` / ``completion``, e.g. ``"<Left, Acc>"`` or a
  full ``<think>..</think><answer><Left, Acc></answer>`` completion). Unparseable advice becomes
  "no advice" (the head was pretrained with advice dropout for that) and is counted.
- :func:`plan_scenes`: deterministic (eta = 0) DDIM trajectories of a head for scenes and advice.
- :func:`score_planner` / :func:`score_planners`: PDMS means, the collision rate and the alignment
  with the advice (several planners on the same scenes: each scene scored once for all of them).
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from laviplan.config import ConfigError, iter_jsonl

log = logging.getLogger(__name__)

__all__ = [
    "ADVICE_SOURCES",
    "advice_kind",
    "advise_with_model",
    "load_advice",
    "plan_scenes",
    "score_planner",
    "score_planners",
    "evaluate_planners",
    "format_rows",
    "ADVICE_TEXT_KEYS",
    "PDMS_KEYS",
]

ADVICE_TEXT_KEYS = ("advice", "prediction", "primitive", "completion")
PDMS_KEYS = ("nc", "dac", "ttc", "ep", "c", "pdms")


#: Advice sources of the joint table, in its order; ``expert`` is an oracle (the expert's own primitive).
ADVICE_SOURCES = ("none", "advisor", "expert")


def advice_kind(spec: str | os.PathLike) -> str:
    """``none``, ``expert`` (an oracle), ``advisor`` (a live advisor folder, ``advisor:DIR``) or ``file``."""
    spec = str(spec)
    if spec in ("none", "expert"):
        return spec
    return "advisor" if spec.startswith("advisor:") else "file"


def advise_with_model(model_dir: str | os.PathLike, scenes: Sequence[Any], scenes_path: str | os.PathLike,
                      batch_size: int = 16, key: str = "--advice") -> list[str]:
    """Completions of a saved advisor (``laviplan sft``/``rft`` folder) for the scenes, greedy, with
    the DAG prompt (scene image + ego status + command; nothing of the expert's future)."""
    from types import SimpleNamespace

    from laviplan.data.advice import dag_prompt_rows, load_scene_split
    from laviplan.eval.advice import advise_scenes
    from laviplan.eval.generate import GenerationConfig

    folder = Path(model_dir)
    if not (folder / "config.json").is_file() and not (folder / "adapter_config.json").is_file():
        raise ConfigError(f"{key}: advisor folder not found or not a saved model: {folder}")
    data = SimpleNamespace(annotations=str(scenes_path), images_root=None)
    by_id = {r["id"]: r for r in dag_prompt_rows(*load_scene_split(data, "all"))}
    rows = [{k: v for k, v in by_id[str(sc.token)].items() if k != "primitive"} for sc in scenes]
    return advise_scenes(str(folder), rows, GenerationConfig(batch_size=batch_size, max_new_tokens=64))


def load_advice(
    spec: str | os.PathLike, scenes: Sequence[Any], key: str = "--advice", scenes_path: str | os.PathLike | None = None
) -> tuple[list[Any], dict[str, int]]:
    """The advice (``Action`` or None) for each scene, and counts ``{"parsed": n, "unparseable": m}``.

    ``spec``: ``none`` (no advice: the head plans unconditioned, as trained with advice dropout),
    ``expert`` (each scene's expert primitive: an oracle upper bound, never a result of the system),
    ``advisor:DIR`` (a saved advisor runs on the scenes first; needs ``scenes_path`` for the images)
    or a predictions FILE of ``laviplan eval advice``.
    """
    from laviplan.answers import read_action
    from laviplan.models.diffusion_inputs import scene_advice

    kind = advice_kind(spec)
    if kind == "none":
        return [None] * len(scenes), {"parsed": 0, "unparseable": 0}
    if kind == "expert":
        return [scene_advice(sc) for sc in scenes], {"parsed": len(scenes), "unparseable": 0}
    if kind == "advisor":
        if scenes_path is None:
            raise ConfigError(f"{key}: advisor:DIR needs the scenes file (for the advisor's images)")
        texts = advise_with_model(str(spec)[len("advisor:"):], scenes, scenes_path, key=key)
        actions = [read_action(t) for t in texts]
        bad = sum(a is None for a in actions)
        if bad:
            log.warning("%d of %d advisor answers are unparseable; the head plans without advice for them", bad, len(actions))
        return actions, {"parsed": len(actions) - bad, "unparseable": bad}
    path = Path(spec)
    if not path.is_file():
        raise ConfigError(f"{key}: advice file not found: {path} (expected none, expert, advisor:DIR or a JSONL predictions file)")
    by_token: dict[str, str] = {}
    for n, rec in iter_jsonl(path, what="advice file"):
        token = rec.get("token", rec.get("id"))
        if token is None:
            raise ConfigError(f"{path} line {n}: record has no 'token' (or 'id')")
        text = next((rec[k] for k in ADVICE_TEXT_KEYS if rec.get(k) is not None), None)
        if text is None:
            raise ConfigError(f"{path} line {n}: record '{token}' has none of {', '.join(ADVICE_TEXT_KEYS)}")
        by_token[str(token)] = text
    missing = [str(sc.token) for sc in scenes if str(sc.token) not in by_token]
    if missing:
        raise ConfigError(f"{path}: no advice for scene token '{missing[0]}' ({len(missing)} missing)")
    actions = [read_action(by_token[str(sc.token)]) for sc in scenes]
    bad = sum(a is None for a in actions)
    if bad:
        log.warning("%d of %d advice records are unparseable; the head plans without advice for them", bad, len(actions))
    return actions, {"parsed": len(actions) - bad, "unparseable": bad}


def plan_scenes(
    model_dir: str | os.PathLike,
    scenes: Sequence[Any],
    advice: Sequence[Any],
    seed: int = 0,
    batch_size: int = 256,
    num_steps: int | None = None,
    eta: float = 0.0,
) -> np.ndarray:
    """(N, 8, 3) trajectories of the head in ``model_dir`` for the scenes: deterministic (eta = 0)
    by default, or with a GRPO head's training ``eta`` (its saved sampler's grid and sigma floor).

    ``num_steps`` defaults to the head's saved sampler (the T it was refined with). The noise
    comes from ``seed``, batch by batch, so results do not depend on the machine.
    """
    import torch

    from laviplan.models.diffusion import DiffusionPlanner
    from laviplan.models.diffusion_inputs import SceneTensors
    from laviplan.train.diffusion import resolve_model_dir

    model = DiffusionPlanner.from_pretrained(resolve_model_dir(model_dir)).eval()
    data = SceneTensors.from_scenes(list(scenes), model.config.raster_size, advice=list(advice))
    out = []
    for start in range(0, len(data), batch_size):
        idx = np.arange(start, min(start + batch_size, len(data)))
        gen = torch.Generator().manual_seed(seed * 1_000_003 + start)
        res = model.sample(data.condition(idx), num_steps=num_steps, eta=eta, generator=gen)
        out.append(res.trajectory.double().numpy())
    return np.concatenate(out, axis=0)


def score_planners(scenes: Sequence[Any], trajectories: dict[str, np.ndarray],
                   advice: Sequence[Any] | None = None) -> dict[str, dict[str, Any]]:
    """:func:`score_planner` of several planners' ``(N, 8, 3)`` trajectories on the same scenes,
    ``{label: {"metrics", "scenes"}}``. Each scene is scored once with every planner's candidate
    (the scene's reference and agents are prepared once), all scenes in one
    :func:`laviplan.metrics.pdm.score_scenes` call; each candidate's sub-scores depend on itself
    and the scene only, so the numbers equal one call per planner."""
    from laviplan.metrics.pdm import score_scenes
    from laviplan.rewards.diffusion import scene_alignment_reward

    labels = list(trajectories)
    for label, traj in trajectories.items():
        if len(traj) != len(scenes):
            raise ConfigError(f"planner {label!r}: {len(traj)} trajectories for {len(scenes)} scenes")
    rows: dict[str, list[dict[str, Any]]] = {label: [] for label in labels}
    cands = [np.stack([trajectories[label][i] for label in labels]) for i in range(len(scenes))]
    for i, (sc, s) in enumerate(zip(scenes, score_scenes(list(scenes), cands))):  # every scene in one call
        cand = cands[i]
        aligned = (scene_alignment_reward(sc, cand, advice[i]) if advice is not None and advice[i] is not None
                   else None)
        for j, label in enumerate(labels):
            row = {"token": str(sc.token), **{k: float(s[k][j]) for k in PDMS_KEYS}}
            if aligned is not None:
                row["aligned"] = float(aligned[j])
            rows[label].append(row)
    out = {}
    for label, scored in rows.items():
        means = {k: float(np.mean([r[k] for r in scored])) for k in PDMS_KEYS}
        means["collision_rate"] = float(np.mean([r["nc"] < 1 for r in scored]))
        aligned = [r["aligned"] for r in scored if "aligned" in r]
        if aligned:
            means["alignment"] = float(np.mean(aligned))
        means["count"] = len(scored)
        out[label] = {"metrics": means, "scenes": scored}
    return out


def score_planner(scenes: Sequence[Any], trajectories: np.ndarray, advice: Sequence[Any] | None = None) -> dict[str, Any]:
    """Means of ``nc, dac, ttc, ep, c, pdms``, ``collision_rate`` (share of scenes with an at-fault
    collision, NC < 1), ``alignment`` (share whose trajectory's primitive equals the advice, when
    given) and per-scene rows."""
    return score_planners(scenes, {"planner": trajectories}, advice)["planner"]


def _planner_label(spec: str) -> tuple[str, str]:
    """``"label=DIR"`` -> (label, DIR); a bare built-in name or folder labels itself."""
    if "=" in spec:
        label, _, target = spec.partition("=")
        return label.strip(), target.strip()
    p = Path(spec)
    if p.name == "model" and p.parent.name:
        return p.parent.name, spec
    return (p.name or spec), spec


def evaluate_planners(
    scenes_path: str | os.PathLike,
    planners: Sequence[str],
    advice: str = "expert",
    output: str | os.PathLike | None = None,
    split: str | None = None,
    seed: int = 0,
) -> dict[str, dict[str, Any]]:
    """Score several planners on the same scenes: built-in baselines (``expert``,
    ``constant_velocity``, ``stop``) and diffusion heads (a folder, optionally ``label=DIR``) fed
    with ``advice``. Returns ``{label: metrics}``; with ``output`` writes ``<output>/<label>/``
    (``predictions.jsonl``, ``metrics.json``, ``scenes.jsonl``) and ``<output>/metrics.json`` +
    ``<output>/table.md`` with all rows.
    """
    from laviplan.config import write_json_atomic, write_text_atomic
    from laviplan.eval.navsim import PLANNERS, baseline_trajectory
    from laviplan.models.diffusion_inputs import load_scenes

    scenes = load_scenes(scenes_path, split=split, key="--scenes")
    if not scenes:
        raise ConfigError(f"--scenes: no scenes{f' with split {split!r}' if split else ''} in {scenes_path}")
    targets = dict(_planner_label(spec) for spec in planners)
    for spec, target in zip(planners, targets.values()):
        if target not in PLANNERS and not Path(target).is_dir():
            raise ConfigError(
                f"--planner '{spec}': neither a built-in planner ({', '.join(PLANNERS)}) nor a diffusion head folder"
            )
    # baselines ignore the advice; alignment is measured against it
    actions, counts = load_advice(advice, scenes, scenes_path=scenes_path)
    trajs = {label: (np.stack([baseline_trajectory(sc, target) for sc in scenes]) if target in PLANNERS
                     else plan_scenes(target, scenes, actions, seed=seed)) for label, target in targets.items()}
    scored_all = score_planners(scenes, trajs, actions)
    results: dict[str, dict[str, Any]] = {}
    for label, target in targets.items():
        scored, traj = scored_all[label], trajs[label]
        results[label] = {**scored["metrics"], "source": target, "advice": str(advice),
                          "advice_oracle": advice_kind(advice) == "expert", "split": split,
                          "advice_unparseable": counts["unparseable"]}
        if output is not None:
            folder = Path(output) / label
            write_text_atomic(folder / "predictions.jsonl", "".join(
                json.dumps({"token": str(sc.token), "trajectory": np.round(t, 4).tolist()}) + "\n"
                for sc, t in zip(scenes, traj)))
            write_json_atomic(folder / "metrics.json", results[label])
            write_text_atomic(folder / "scenes.jsonl", "".join(json.dumps(r) + "\n" for r in scored["scenes"]))
    if output is not None:
        write_json_atomic(Path(output) / "metrics.json", results)
        write_text_atomic(Path(output) / "table.md", format_rows(results) + "\n")
        draw_summary(results, Path(output) / "summary.png")
    return results


def draw_summary(results: dict[str, dict[str, Any]], path: str | os.PathLike) -> Path:
    """The NAVSIM sub-scores and PDMS of every planner as grouped bars, in %."""
    from laviplan.viz.plots import bars_figure, save_figure

    names = {"nc": "NC", "dac": "DAC", "ttc": "TTC", "c": "Comf.", "ep": "EP", "pdms": "PDMS"}
    values = {label: {names[k]: 100 * m[k] for k in names if m.get(k) is not None} for label, m in results.items()}
    first = next(iter(results.values()), {})
    oracle = " (advice: the expert's primitive, an oracle)" if first.get("advice_oracle") else ""
    fig = bars_figure(values, f"PDM score and sub-scores on {first.get('count', 0)} scenes{oracle}", "score (%)",
                      metrics=list(names.values()))
    return save_figure(fig, path)[0]


def format_rows(results: dict[str, dict[str, Any]]) -> str:
    """The paper's NAVSIM table (Method | NC | DAC | TTC | Comf. | EP | PDMS, in %) with one row per
    planner, plus the collision rate and the alignment with the advice."""
    cols = ("nc", "dac", "ttc", "c", "ep", "pdms")
    head = (f"| {'Method':<24} | {'NC':>5} | {'DAC':>5} | {'TTC':>5} | {'Comf.':>5} | {'EP':>5} | {'PDMS':>5} "
            f"| {'Coll.%':>6} | {'Align%':>6} |")
    sep = "|" + "-" * 26 + "|" + "|".join(["-" * 7] * 6) + "|" + "|".join(["-" * 8] * 2) + "|"
    lines = [head, sep]
    for name, m in results.items():
        vals = " | ".join(f"{100 * m[k]:5.1f}" for k in cols)
        align = f"{100 * m['alignment']:6.1f}" if "alignment" in m else f"{'-':>6}"
        lines.append(f"| {name[:24]:<24} | {vals} | {100 * m['collision_rate']:6.1f} | {align} |")
    first = next(iter(results.values())) if results else {}
    note = f"({first.get('count', 0)} scenes"
    if first.get("advice_oracle"):
        note += "; advice = the expert's own primitive: an oracle upper bound, not the system's result"
    return "\n".join(lines + [note + ")"])
