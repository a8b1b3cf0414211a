"""Demo stage ``planner``: the advice-following diffusion head, end to end on synthetic BEV scenes.

synth-bev (small) -> ``diffusion pretrain`` (the reference head) -> ``diffusion rft`` (GRPO over
denoising chains) -> the joint evaluation on the test split with the expert primitive as advice:
constant velocity, reference, RFT and expert rows of the PDMS table, plus the collision rate and
the alignment with the advice. Writes ``<out>/planner/`` (scenes, runs, PNGs) and
``<out>/planner_report.md``; returns the ``summary["planner"]`` block.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)



def _sizes() -> tuple[int, int, int]:
    """(scenes, pretraining steps, GRPO steps): about 3-4 minutes on 2 CPU cores by default.

    ``LAVIPLAN_DEMO_QUICK=1`` (set by the test suite) shrinks the stage to seconds;
    ``LAVIPLAN_DEMO_PLANNER_SCENES`` / ``_PRETRAIN_STEPS`` / ``_RFT_STEPS`` override each size.
    """
    quick = os.environ.get("LAVIPLAN_DEMO_QUICK", "") not in ("", "0")
    env = os.environ.get
    return (int(env("LAVIPLAN_DEMO_PLANNER_SCENES", 60 if quick else 600)),
            int(env("LAVIPLAN_DEMO_PLANNER_PRETRAIN_STEPS", 20 if quick else 600)),
            int(env("LAVIPLAN_DEMO_PLANNER_RFT_STEPS", 3 if quick else 100)))

ROWS = ("constant_velocity", "reference", "rft", "expert")
LABELS = {"constant_velocity": "Constant velocity", "reference": "Reference (pretrained DiT)",
          "rft": "RFT (GRPO-refined DiT)", "expert": "Expert (rule-based driver)"}


def _configs(work: Path, seed: int, pretrain_steps: int, rft_steps: int):
    from laviplan.models.diffusion_config import DiTConfig, SamplerConfig
    from laviplan.train.diffusion_config import DiffusionPretrainConfig, DiffusionRFTConfig

    data = {"scenes": str(work / "scenes"), "train_split": "train", "val_split": "val"}
    pre = DiffusionPretrainConfig.model_validate({
        "name": "demo", "seed": seed, "output_dir": str(work / "pretrain"), "data": data,
        "model": DiTConfig(d_model=64, n_layers=2, n_heads=4, raster_size=64, encoder_channels=[16, 32, 64]).model_dump(),
        "train": {"steps": pretrain_steps, "batch_size": 64, "lr": 2e-3, "warmup_steps": 30, "log_every": 25,
                  "eval_every": max(pretrain_steps // 2, 1), "save_every": pretrain_steps},
    })
    rft = DiffusionRFTConfig.model_validate({
        "name": "demo", "seed": seed, "output_dir": str(work / "rft"), "data": data,
        "init_from": str(work / "pretrain" / "model"),
        "sampler": SamplerConfig(num_steps=10, eta=0.5).model_dump(),
        "reward": {"align": 1.0, "safe": 5.0, "smooth": 0.2, "pdms": 1.0},  # safe 5 chosen on val
        "train": {"steps": rft_steps, "scenes_per_step": 8, "group_size": 8, "ppo_epochs": 2, "lr": 3e-4,
                  "kl_coef": 0.05, "bc_coef": 0.1, "log_every": 5, "eval_every": max(rft_steps // 2, 1),
                  "eval_scenes": 60, "save_every": rft_steps},
    })
    return pre, rft


def _draw(scenes, trajs: dict[str, np.ndarray], path: Path, n: int = 6, size: int = 224) -> None:
    """A row of BEV rasters with the trajectories drawn: expert white, reference yellow, RFT magenta."""
    import cv2

    from laviplan.data.scenes import render_bev, world_to_pixels

    colours = {"expert": (255, 255, 255), "reference": (255, 220, 0), "rft": (255, 0, 255)}
    tiles = []
    for i in range(min(n, len(scenes))):
        img = np.ascontiguousarray(render_bev(scenes[i], size=size))
        for name, colour in colours.items():
            pts = world_to_pixels(np.vstack([[0.0, 0.0], trajs[name][i][:, :2]]), size)
            cv2.polylines(img, [np.round(pts).astype(np.int32)], False, colour, 1, lineType=cv2.LINE_AA)
            for p in np.round(pts[1:]).astype(np.int32):
                cv2.circle(img, (int(p[0]), int(p[1])), 2, colour, -1)
        cv2.putText(img, str(scenes[i].primitive), (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
        tiles.append(np.pad(img, ((2, 2), (2, 2), (0, 0))))
    cv2.imwrite(str(path), np.concatenate(tiles, axis=1)[..., ::-1])


def _curve(rows: list[dict], keys: list[str], path: Path, w: int = 480, h: int = 240) -> None:
    """Line plot of metrics.jsonl ``keys`` over steps, each series scaled to its own range (cv2)."""
    import cv2

    img = np.full((h, w, 3), 255, np.uint8)
    colours = [(200, 30, 30), (30, 130, 30), (30, 30, 200), (160, 100, 0), (120, 0, 160)]
    series = [(k, [(r["step"], r[k]) for r in rows if k in r]) for k in keys]
    series = [(k, s) for k, s in series if len(s) > 1]
    if not series:
        return
    xs = [p[0] for _, s in series for p in s]
    x0, x1 = min(xs), max(xs)
    for j, (k, s) in enumerate(series):
        y0, y1 = min(p[1] for p in s), max(p[1] for p in s)
        y1 = y1 if y1 > y0 else y0 + 1
        pts = np.array([[30 + (x - x0) / max(x1 - x0, 1) * (w - 40), h - 20 - (y - y0) / (y1 - y0) * (h - 60)] for x, y in s])
        cv2.polylines(img, [np.round(pts).astype(np.int32)], False, colours[j % 5], 1, lineType=cv2.LINE_AA)
        cv2.putText(img, f"{k}: {y0:.2f} .. {y1:.2f}", (35, 15 + 13 * j), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colours[j % 5], 1)
    cv2.putText(img, f"GRPO steps {x0}..{x1}", (w - 150, h - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1)
    cv2.imwrite(str(path), img[..., ::-1])


def _table(results: dict[str, dict[str, float]]) -> str:
    head = "| Method | NC | DAC | TTC | EP | C | PDMS | collision rate | alignment |\n|---|---|---|---|---|---|---|---|---|\n"
    body = ""
    for name in ROWS:
        m = results[name]
        body += f"| {LABELS[name]} | " + " | ".join(f"{100 * m[k]:.1f}" for k in ("nc", "dac", "ttc", "ep", "c", "pdms"))
        body += f" | {100 * m['collision_rate']:.1f}% | {100 * m.get('alignment', float('nan')):.1f}% |\n"
    return head + body


def run(out: Path, seed: int, summary: dict[str, Any]) -> dict[str, Any]:
    import torch

    from laviplan.config import MetricsLogger, write_text_atomic
    from laviplan.data.synth.bev import synth_bev
    from laviplan.eval.planner import evaluate_planners
    from laviplan.models.diffusion_inputs import load_scenes
    from laviplan.train.diffusion import run_diffusion_pretrain, run_diffusion_rft

    work = Path(out) / "planner"
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # 2 shared cores: one thread is much faster than two here
    try:
        n_scenes, pretrain_steps, rft_steps = _sizes()
        if not (work / "scenes" / "scenes.jsonl").is_file():
            synth_bev(work / "scenes", n=n_scenes, seed=seed, image_size=128, progress=False)
        pre_cfg, rft_cfg = _configs(work, seed, pretrain_steps, rft_steps)
        for cfg, run_stage, folder in ((pre_cfg, run_diffusion_pretrain, "pretrain"), (rft_cfg, run_diffusion_rft, "rft")):
            if (work / folder / "model" / "config.json").is_file() and (work / folder / "metrics.json").is_file():
                continue  # a finished stage of an earlier demo run in the same folder
            if (work / folder).exists():
                cfg = cfg.model_copy(update={"resume": True})
            print(f"\nplanner: diffusion {folder} ({cfg.train.steps} steps)")
            run_stage(cfg)

        # The joint pipeline, as `laviplan eval navsim --split test --planner ... --advice expert`.
        planners = ["constant_velocity", f"reference={work / 'pretrain'}", f"rft={work / 'rft'}", "expert"]
        results = evaluate_planners(work / "scenes", planners, advice="expert", output=work / "eval", split="test", seed=seed)
        test = load_scenes(work / "scenes", split="test")
        trajs = {name: np.stack([np.asarray(json.loads(line)["trajectory"]) for line in
                                 (work / "eval" / name / "predictions.jsonl").read_text().splitlines()])
                 for name in ROWS}
    finally:
        torch.set_num_threads(threads)

    rft_rows = MetricsLogger.read(work / "rft" / "metrics.jsonl")
    train_rows = [r for r in rft_rows if "train/reward" in r]
    diag = {
        "reward_std_in_group": float(np.mean([r["train/reward_std_in_group"] for r in train_rows])),
        "kl_final": float(train_rows[-1]["train/kl"]),
        "train_reward_first": float(train_rows[0]["train/reward"]),
        "train_reward_last": float(train_rows[-1]["train/reward"]),
        "train_collision_share_mean": float(np.mean([r.get("train/collision_share", 0.0) for r in train_rows])),
        "rft_steps": rft_cfg.train.steps, "pretrain_steps": pre_cfg.train.steps,
        "test_scenes": len(test), "reward_weights": rft_cfg.reward.model_dump(),
    }
    _draw(test, trajs, work / "test_scenes.png")
    _curve(rft_rows, ["train/reward", "train/align", "train/pdms", "train/kl", "eval/pdms"], work / "rft_curves.png")

    table = _table(results)
    print(f"\nDriving with Advice planner on {len(test)} synthetic test scenes (advice = expert primitive), in %")
    print(table)
    print(f"RFT diagnostics: mean in-group reward std {diag['reward_std_in_group']:.3f}, final KL "
          f"{diag['kl_final']:.3f}, train reward {diag['train_reward_first']:.3f} -> {diag['train_reward_last']:.3f}")
    write_text_atomic(Path(out) / "planner_report.md", (
        "# Driving with Advice: the diffusion planner\n\n"
        f"{n_scenes} synth-bev scenes (seed {seed}); pretraining {pre_cfg.train.steps} steps, GRPO "
        f"{rft_cfg.train.steps} steps (G = {rft_cfg.train.group_size}, T = {rft_cfg.sampler.num_steps}, "
        f"eta = {rft_cfg.sampler.eta}, reward weights {rft_cfg.reward.model_dump()}); evaluated with eta = 0 on the "
        f"{len(test)} test scenes, advice = the expert primitive.\n\n## PDMS (in %)\n\n" + table +
        "\n## GRPO diagnostics\n\n| quantity | value |\n|---|---|\n" +
        "".join(f"| {k} | {v:.4f} |\n" for k, v in diag.items() if isinstance(v, float)) +
        "\n## Figures\n\n![test scenes: expert white, reference yellow, RFT magenta](planner/test_scenes.png)\n\n"
        "![GRPO curves](planner/rft_curves.png)\n"
    ))
    return {**{name: {k: round(v, 4) if isinstance(v, float) else v for k, v in results[name].items()} for name in ROWS},
            "diagnostics": diag, "report": str(Path(out) / "planner_report.md")}
