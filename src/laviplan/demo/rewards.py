"""Demo stage ``rewards``: the LaViPlan rewards on a built-in set of near-miss completions."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)


def _demo_completions(width: int, height: int) -> tuple[np.ndarray, list[tuple[str, str]]]:
    """A ground-truth path (a gentle right curve, near-to-far) and completions that near-miss it."""
    s = np.linspace(0.0, 1.0, 20)
    gt = np.stack([width * (0.5 + 0.12 * s**2), height * (1.0 - 0.55 * s)], axis=1).round(1)

    def answer(points) -> str:
        return json.dumps([[round(float(x), 1), round(float(y), 1)] for x, y in points])

    think = "<think>The right lane is closed by cones; keep the lane and follow the curve.</think>"
    cases = [
        ("exact", f"{think}<answer>{answer(gt)}</answer>"),
        ("off by 4 px", f"{think}<answer>{answer(gt + [4.0, 0.0])}</answer>"),
        ("off by 20 px", f"{think}<answer>{answer(gt + [20.0, 0.0])}</answer>"),
        ("drifts right", f"{think}<answer>{answer(gt + np.outer(s, [40.0, 0.0]))}</answer>"),
        ("tuple style", think + "<answer>[" + ", ".join(f"({x}, {y})" for x, y in gt) + "]</answer>"),
        ("19 points", f"{think}<answer>{answer(gt[:19])}</answer>"),
        ("no think", f"<answer>{answer(gt)}</answer>"),
        ("NaN", f"{think}<answer>{answer(gt).replace('[', '[NaN, ', 1)[:-1]}]</answer>"),
        ("garbage", "I would drive forward carefully."),
    ]
    return gt, cases


def run(out: Path, seed: int, summary: dict[str, Any]) -> dict[str, Any]:
    from laviplan.rewards import format_reward, parse_trajectory, planning_reward

    width, height = 320, 192
    gt, cases = _demo_completions(width, height)
    texts = [c for _, c in cases]
    n = len(texts)
    fmt = format_reward(texts)
    plan = planning_reward(texts, trajectory=[gt.tolist()] * n, width=[width] * n, height=[height] * n)
    rows = []
    print(f"\nLaViPlan rewards on built-in completions ({width}x{height} image, 20 points)")
    print(f"{'case':<14} {'format':>6} {'planning':>9} {'total':>8} {'ADE px':>8}")
    for (name, text), f, p in zip(cases, fmt, plan):
        pred = parse_trajectory(text)
        ade = float(np.linalg.norm(pred - gt, axis=1).mean()) if pred is not None and pred.shape == gt.shape else None
        rows.append({"case": name, "format": f, "planning": p, "total": f + p, "ade_px": ade})
        ade_s = f"{ade:8.2f}" if ade is not None else f"{'-':>8}"
        print(f"{name:<14} {f:6.1f} {p:9.3f} {f + p:8.3f} {ade_s}")
    return {"cases": rows}
