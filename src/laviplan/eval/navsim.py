"""``laviplan eval navsim``: PDM scores of planner predictions (or built-in baselines) on BEV scenes.

Predictions are JSONL lines ``{"token": str, "trajectory": [[x, y, heading] x 8]}`` (ego frame at
t=0, poses at 0.5 .. 4 s). Every scene needs exactly one prediction: a missing or extra token, or a trajectory of the
wrong shape, is a :class:`~laviplan.config.ConfigError` that names the token.

Built-in planners: ``expert`` (the scene's expert), ``constant_velocity`` (the ego keeps its
initial velocity and heading) and ``stop`` (stays at the origin).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from laviplan.config import ConfigError, iter_jsonl, write_json_atomic, write_text_atomic

__all__ = ["PLANNERS", "METRIC_KEYS", "baseline_trajectory", "read_predictions", "evaluate_navsim", "format_table"]

METRIC_KEYS = ("nc", "dac", "ttc", "ep", "c", "pdms")
PLANNERS = ("expert", "constant_velocity", "stop")


def baseline_trajectory(scene, planner: str) -> np.ndarray:
    """(8, 3) trajectory of a built-in planner for one scene."""
    t = np.arange(1, 9) * 0.5
    if planner == "expert":
        return scene.expert_array.copy()
    if planner == "constant_velocity":
        vx, vy = scene.ego.velocity
        return np.stack([vx * t, vy * t, np.zeros(8)], 1)
    if planner == "stop":
        return np.zeros((8, 3))
    raise ConfigError(f"unknown planner '{planner}' (choose from {', '.join(PLANNERS)})")


def read_predictions(path: str | os.PathLike, tokens: list[str]) -> dict[str, np.ndarray]:
    """Read a predictions JSONL and check it against the scene ``tokens`` (errors name the token)."""
    path = Path(path)
    preds: dict[str, np.ndarray] = {}
    for no, obj in iter_jsonl(path, what="predictions file"):
        token = obj.get("token")
        if not isinstance(token, str):
            raise ConfigError(f"{path} line {no}: missing string 'token'")
        if token in preds:
            raise ConfigError(f"{path} line {no}: duplicate prediction for token '{token}'")
        try:
            traj = np.asarray(obj.get("trajectory"), dtype=np.float64)
        except (TypeError, ValueError):
            traj = np.zeros((0,))
        if traj.shape != (8, 3) or not np.isfinite(traj).all():
            raise ConfigError(
                f"{path} line {no}: token '{token}': trajectory must be 8 finite [x, y, heading] "
                f"poses, got shape {traj.shape}"
            )
        preds[token] = traj
    known = set(tokens)
    extra = [t for t in preds if t not in known]
    if extra:
        raise ConfigError(f"{path}: prediction for unknown token '{extra[0]}' ({len(extra)} extra)")
    missing = [t for t in tokens if t not in preds]
    if missing:
        raise ConfigError(f"{path}: no prediction for token '{missing[0]}' ({len(missing)} missing)")
    return preds


def evaluate_navsim(
    scenes_path: str | os.PathLike,
    predictions: str | os.PathLike | None = None,
    planner: str | None = None,
    output: str | os.PathLike | None = None,
    simulate: bool = True,
    progress: bool = False,
) -> dict[str, Any]:
    """Score every scene; returns ``{"count", "nc", ..., "pdms"}`` (means), writes files if ``output``.

    ``output/metrics.json`` holds the means and count; ``output/scenes.jsonl`` one line per scene
    with its token and the six scores.
    """
    from tqdm import tqdm

    from laviplan.data.scenes import SceneError, read_scenes
    from laviplan.metrics.pdms import score_scene

    if (predictions is None) == (planner is None):
        raise ConfigError("give exactly one of --predictions or --planner")
    try:
        scenes = read_scenes(scenes_path)
    except SceneError as exc:
        raise ConfigError(str(exc)) from None
    if not scenes:
        raise ConfigError(f"{scenes_path}: no scenes")
    if predictions is not None:
        preds = read_predictions(predictions, [s.token for s in scenes])
    else:
        preds = {s.token: baseline_trajectory(s, planner) for s in scenes}
    rows = []
    for s in tqdm(scenes, desc="eval navsim", disable=not progress):
        r = score_scene(s, preds[s.token][None], simulate=simulate)
        rows.append({"token": s.token, **{k: float(r[k][0]) for k in METRIC_KEYS}})
    metrics: dict[str, Any] = {k: float(np.mean([r[k] for r in rows])) for k in METRIC_KEYS}
    metrics["count"] = len(rows)
    metrics["source"] = str(predictions) if predictions is not None else f"planner:{planner}"
    metrics["simulate"] = simulate
    if output is not None:
        out = Path(output)
        write_json_atomic(out / "metrics.json", metrics)
        write_text_atomic(out / "scenes.jsonl", "".join(json.dumps(r) + "\n" for r in rows))
    return metrics


def format_table(metrics: dict[str, Any], name: str = "method") -> str:
    """The paper's NAVSIM table layout: Method | NC | DAC | TTC | Comf. | EP | PDMS (percent)."""
    head = f"| {'Method':<24} | {'NC':>5} | {'DAC':>5} | {'TTC':>5} | {'Comf.':>5} | {'EP':>5} | {'PDMS':>5} |"
    sep = "|" + "-" * 26 + "|" + "|".join(["-" * 7] * 6) + "|"
    vals = [metrics[k] * 100 for k in ("nc", "dac", "ttc", "c", "ep", "pdms")]
    row = f"| {name[:24]:<24} | " + " | ".join(f"{v:5.1f}" for v in vals) + " |"
    return "\n".join([head, sep, row, f"({metrics['count']} scenes)"])
