"""Demo stage ``planner``: the advice-following diffusion head and the joint advisor -> planner table.

The demo's shared synth-bev scenes (the advice stage's) -> ``diffusion pretrain`` (the reference
head) -> two arms with the same extra budget from it: ``diffusion rft`` (GRPO over denoising chains)
and ``reference_same_steps`` (the same number of updates with the same supervised BC term and no
policy gradient) -> the joint evaluation on the test split: planner {reference,
reference_same_steps, rft} x advice {none, advisor (the advice stage's DAG-BAR model answers each
test scene), expert (the expert's own primitive: an oracle upper bound)}, plus constant-velocity
and expert baselines. ``summary["joint"][advice][planner]`` holds NC, DAC, TTC, EP, C, PDMS, the
collision rate and the alignment with the advice. Writes ``<out>/planner/`` (runs, evals, PNGs) and
``<out>/planner_report.md``. Each run is reused only when seed, sizes and code match.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)



def _sizes() -> tuple[int, int]:
    """(pretraining steps, GRPO steps): a few minutes on 2 CPU cores by default.

    ``LAVIPLAN_DEMO_QUICK=1`` (set by the test suite) shrinks the stage to seconds;
    ``LAVIPLAN_DEMO_PLANNER_PRETRAIN_STEPS`` / ``_RFT_STEPS`` override each size.
    """
    quick = os.environ.get("LAVIPLAN_DEMO_QUICK", "") not in ("", "0")
    env = os.environ.get
    return (int(env("LAVIPLAN_DEMO_PLANNER_PRETRAIN_STEPS", 20 if quick else 600)),
            int(env("LAVIPLAN_DEMO_PLANNER_RFT_STEPS", 3 if quick else 100)))


HEADS = ("reference", "reference_same_steps", "rft")
ADVICE = ("none", "advisor", "expert")
JOINT_KEYS = ("nc", "dac", "ttc", "ep", "c", "pdms", "collision_rate", "alignment")
LABELS = {"constant_velocity": "Constant velocity", "reference": "Reference (pretrained DiT)",
          "reference_same_steps": "Reference + same steps, BC only", "rft": "RFT (GRPO-refined DiT)",
          "expert": "Expert (rule-based driver)"}
ADVICE_LABELS = {"none": "no advice", "advisor": "advisor (DAG-BAR)", "expert": "expert primitive (oracle)"}


def _configs(work: Path, scenes: Path, seed: int, pretrain_steps: int, rft_steps: int):
    from laviplan.models.diffusion_config import DiTConfig, SamplerConfig
    from laviplan.train.diffusion_config import DiffusionPretrainConfig, DiffusionRFTConfig

    data = {"scenes": str(scenes), "train_split": "train", "val_split": "val"}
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
    # The equal-budget control: the same updates, lr and BC batches, no policy-gradient (or KL) term.
    same = rft.model_copy(deep=True, update={"output_dir": str(work / "reference_same_steps")})
    same.train.policy_gradient = False
    return pre, rft, same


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


def _cell(m: dict[str, Any], key: str) -> str:
    v = m.get(key)
    return "-" if v is None else f"{100 * v:.1f}"


def _joint_table(joint: dict[str, dict[str, dict[str, Any]]], baselines: dict[str, dict[str, Any]]) -> str:
    head = ("| Advice | Planner | NC | DAC | TTC | EP | C | PDMS | collision % | alignment % |\n"
            "|---|---|---|---|---|---|---|---|---|---|\n")
    body = ""
    for advice in ADVICE:
        for planner in HEADS:
            m = joint.get(advice, {}).get(planner)
            if m is None:
                continue
            body += f"| {ADVICE_LABELS[advice]} | {LABELS[planner]} | " + " | ".join(_cell(m, k) for k in JOINT_KEYS) + " |\n"
    for name, m in baselines.items():
        body += f"| (baseline) | {LABELS[name]} | " + " | ".join(_cell(m, k) for k in JOINT_KEYS[:-1]) + " | - |\n"
    return head + body


def _train_heads(work: Path, scenes: Path, seed: int, setup: dict[str, Any] | None = None) -> tuple[Any, Any, Any]:
    """Pretrain the reference, then the two equal-budget arms (each reused only if stamped)."""
    from laviplan.demo.reuse import reusable, write_stamp
    from laviplan.train.diffusion import run_diffusion_pretrain, run_diffusion_rft

    pretrain_steps, rft_steps = _sizes()
    pretrain_steps = int((setup or {}).get("pretrain_steps", pretrain_steps))
    rft_steps = int((setup or {}).get("rft_steps", rft_steps))
    pre_cfg, rft_cfg, same_cfg = _configs(work, scenes, seed, pretrain_steps, rft_steps)
    for cfg, run_stage, folder in ((pre_cfg, run_diffusion_pretrain, "pretrain"), (rft_cfg, run_diffusion_rft, "rft"),
                                   (same_cfg, run_diffusion_rft, "reference_same_steps")):
        sizes = {"config": cfg.model_dump(mode="json"), "scenes": str(scenes)}
        if folder != "pretrain":  # the arms depend on the reference they start from
            sizes["reference"] = json.loads((work / "pretrain" / "stamp.json").read_text())
        if reusable(work / folder, seed, sizes, f"diffusion {folder}"):
            continue
        print(f"\nplanner: diffusion {folder} ({cfg.train.steps} steps)")
        run_stage(cfg)
        write_stamp(work / folder, seed, sizes)
    return pre_cfg, rft_cfg, same_cfg


def run(out: Path, seed: int, summary: dict[str, Any], setup: dict[str, Any] | None = None,
        scenes: Path | None = None) -> dict[str, Any]:
    """The planner stage; ``setup`` (``pretrain_steps``, ``rft_steps``) overrides the sizes and
    ``scenes`` replaces the demo's shared scene set (``laviplan reproduce`` passes both)."""
    import torch

    from laviplan.config import MetricsLogger, write_text_atomic
    from laviplan.demo.reuse import shared_scenes
    from laviplan.eval.planner import evaluate_planners
    from laviplan.models.diffusion_inputs import load_scenes
    from laviplan.viz.plots import plot_runs

    work = Path(out) / "planner"
    work.mkdir(parents=True, exist_ok=True)
    scenes = Path(scenes) if scenes is not None else shared_scenes(out, seed)
    advisor = (summary.get("advice") or {}).get("advisor_model")
    if advisor and (summary["advice"].get("scenes") != str(scenes) or not Path(advisor).is_dir()):
        advisor = None  # trained on other scenes (or gone): not this scene set's advisor
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # 2 shared cores: one thread is much faster than two here
    try:
        pre_cfg, rft_cfg, same_cfg = _train_heads(work, scenes, seed, setup)
        heads = [f"reference={work / 'pretrain'}", f"reference_same_steps={work / 'reference_same_steps'}",
                 f"rft={work / 'rft'}"]
        joint: dict[str, dict[str, dict[str, Any]]] = {}
        sources = {"none": "none", "expert": "expert"}
        if advisor:
            sources["advisor"] = f"advisor:{advisor}"
        else:
            print("planner: no advisor of this scene set (run the advice stage first): the advisor row is left out")
        baselines = {}
        for advice in ADVICE:
            if advice not in sources:
                continue
            extra = ["constant_velocity", "expert"] if advice == "expert" else []
            res = evaluate_planners(scenes, heads + extra, advice=sources[advice], output=work / "eval" / advice,
                                    split="test", seed=seed)
            joint[advice] = {h: {k: (round(res[h][k], 4) if res[h].get(k) is not None else None) for k in JOINT_KEYS}
                             for h in HEADS}
            for name in extra:
                baselines[name] = {k: round(res[name][k], 4) for k in JOINT_KEYS if k in res[name]}
        test = load_scenes(scenes, split="test")
        trajs = {name: np.stack([np.asarray(json.loads(line)["trajectory"]) for line in
                                 (work / "eval" / "expert" / name / "predictions.jsonl").read_text().splitlines()])
                 for name in ("expert", "reference", "rft")}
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
        "updates_per_arm": rft_cfg.train.steps * rft_cfg.train.ppo_epochs,
        "test_scenes": len(test), "reward_weights": rft_cfg.reward.model_dump(),
    }
    _draw(test, trajs, work / "test_scenes.png")
    plot_runs([work / "rft", work / "reference_same_steps"], work / "rft_curves.png",
              keys=["train/reward", "train/align", "train/safe", "train/smooth", "train/kl", "train/bc"],
              title="Diffusion head: GRPO (rft) vs the same BC updates without the policy gradient")

    table = _joint_table(joint, baselines)
    print(f"\nDriving with Advice, advisor -> planner on {len(test)} synthetic test scenes, in %")
    print(table)
    verdict = None
    if "advisor" in joint:
        a = joint["advisor"]
        verdict = {"rft_pdms": a["rft"]["pdms"], "reference_same_steps_pdms": a["reference_same_steps"]["pdms"],
                   "rft_beats_same_steps": a["rft"]["pdms"] > a["reference_same_steps"]["pdms"]}
    print(f"RFT diagnostics: mean in-group reward std {diag['reward_std_in_group']:.3f}, final KL "
          f"{diag['kl_final']:.3f}, train reward {diag['train_reward_first']:.3f} -> {diag['train_reward_last']:.3f}")
    write_text_atomic(Path(out) / "planner_report.md", (
        "# Driving with Advice: advisor -> planner\n\n"
        f"Scenes {scenes} (seed {seed}); pretraining {pre_cfg.train.steps} steps; then two arms with "
        f"{diag['updates_per_arm']} updates each from the reference: GRPO ({rft_cfg.train.steps} steps, "
        f"G = {rft_cfg.train.group_size}, T = {rft_cfg.sampler.num_steps}, eta = {rft_cfg.sampler.eta}, reward weights "
        f"{rft_cfg.reward.model_dump()}) and the same BC updates without the policy gradient. Evaluated with eta = 0 "
        f"on the {len(test)} test scenes. The expert-primitive row is an oracle upper bound; the advisor row is "
        "the system.\n\n## PDMS (in %)\n\n" + table +
        "\n## GRPO diagnostics\n\n| quantity | value |\n|---|---|\n" +
        "".join(f"| {k} | {v:.4f} |\n" for k, v in diag.items() if isinstance(v, float)) +
        "\n## Figures\n\n![test scenes: expert white, reference yellow, RFT magenta](planner/test_scenes.png)\n\n"
        "![GRPO curves](planner/rft_curves.png)\n"
    ))
    summary["joint"] = joint
    return {"joint": joint, "baselines": baselines, "advisor_vs_same_steps": verdict, "diagnostics": diag,
            "report": str(Path(out) / "planner_report.md"), "eval_dir": str(work / "eval")}
