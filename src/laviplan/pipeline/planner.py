"""Stage ``planner``: the advice-following diffusion head and the joint advisor -> planner table.

Its settings (:class:`~laviplan.pipeline.stage_config.PlannerStage`, ``configs/demo/planner.yaml``):
the shipped recipes ``configs/advice/tiny_dpretrain.yaml``, ``tiny_drft.yaml`` (the DwA arm) and
``tiny_pdms_drft.yaml`` (the PDMS arm) with the stage's overrides.

Synth-bev scenes (the advice stage's) -> ``diffusion pretrain`` to the plateau of
its val loss (early stopping on the val split; the reference head) -> three arms with the same
extra budget from it: ``diffusion rft`` with the Driving-with-Advice reward (alignment + collision
+ smoothness + PDMS), ``diffusion rft`` with the PDM score alone (the ``rft_pdms`` recipe, as
ReCogDrive's DiffGRPO) and ``reference_same_steps`` (the same number of updates with the same
supervised BC term and no policy gradient) -> the joint evaluation on the test split: planner
{reference, reference_same_steps, rft, rft_pdms} x advice {none, advisor (the advice stage's DAG-BAR
model answers each test scene), expert (the expert's own primitive: an oracle upper bound)}, plus
constant-velocity and expert baselines. ``joint[advice][planner]`` (``summary["joint"]`` in the
demo) holds NC, DAC, TTC, EP, C, PDMS, the collision rate and the alignment with the advice.

What the stage measures besides the table (``diagnostics``):

- the trend of each arm's fixed-scene training reward: the per-step slope with its 95 % interval
  over the tracked training scenes (same scenes and noise at every evaluation), under the
  training sampler and at eta 0, and the denoiser's epsilon error against the reference's;
- the control against the converged reference (held-out PDMS, paired over test scenes), which is
  level when the reference has converged;
- the claims: each GRPO arm against the control on held-out PDMS, paired over the test scenes
  (:func:`arm_scenes` gives the per-scene values), and each GRPO head's PDMS under its training
  sampler beside eta 0.

Writes ``<out>/planner/`` (runs, evals, PNGs) and ``<out>/planner_report.md``. Each run is reused
only when seed, sizes and code match.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from laviplan.pipeline.stage_config import PlannerStage, configs_dir, recipe

log = logging.getLogger(__name__)

__all__ = ["run", "arm_scenes", "HEADS", "GRPO_ARMS"]


HEADS = ("reference", "reference_same_steps", "rft", "rft_pdms")
#: The GRPO arms; each is compared with the equal-budget control ``reference_same_steps``.
GRPO_ARMS = ("rft", "rft_pdms")
ADVICE = ("none", "advisor", "expert")
JOINT_KEYS = ("nc", "dac", "ttc", "ep", "c", "pdms", "collision_rate", "alignment")
LABELS = {"constant_velocity": "Constant velocity", "reference": "Reference (pretrained DiT)",
          "reference_same_steps": "Reference + same steps, BC only", "rft": "RFT, DwA reward (GRPO-refined DiT)",
          "rft_pdms": "RFT, PDMS reward (GRPO-refined DiT)", "expert": "Log (human-like driver)"}
ADVICE_LABELS = {"none": "no advice", "advisor": "advisor (DAG-BAR)", "expert": "expert primitive (oracle)"}

#: The shipped recipes of each run, relative to ``configs/`` (the stage config's ``recipes`` names them).
RUNS = ("pretrain", *GRPO_ARMS, "reference_same_steps")


def _every(steps: int, base: int) -> int:
    """The reference's evaluation interval: the recipe's ``base`` when the run holds 5 such
    intervals, else half the run (a short run still stops on its val plateau)."""
    return base if steps >= 5 * base else max(steps // 2, 1)


def _configs(work: Path, scenes: Path, seed: int, cfg: PlannerStage):
    """The reference's and the three arms' configs: each shipped recipe with the stage's overrides.

    The GRPO arms evaluate at the half and the end of their steps and save at the end; the
    equal-budget control (``reference_same_steps``) is the DwA arm's recipe and overrides, then the
    ``control`` section (no policy-gradient or KL term), replaying the per-step lr the DwA arm took
    (its trust region's included)."""
    from laviplan.train.diffusion_config import DiffusionPretrainConfig, DiffusionRFTConfig

    root = configs_dir()
    common = [f"seed={seed}", f"data.scenes={scenes}"]
    pre = recipe(DiffusionPretrainConfig, root / cfg.recipes["pretrain"], cfg.pretrain,
                 paths=[*common, f"output_dir={work / 'pretrain'}"])
    pre.train.eval_every = _every(pre.train.steps, pre.train.eval_every)
    arms = {}
    for arm, sections in (("rft", (cfg.arms, cfg.rft)), ("rft_pdms", (cfg.arms, cfg.rft_pdms)),
                          ("reference_same_steps", (cfg.arms, cfg.rft, cfg.control))):
        paths = [*common, f"output_dir={work / arm}", f"init_from={work / 'pretrain' / 'model'}"]
        if arm == "reference_same_steps":
            paths.append(f"train.lr_replay={work / 'rft'}")
        rft = recipe(DiffusionRFTConfig, root / cfg.recipes["rft_pdms" if arm == "rft_pdms" else "rft"], *sections,
                     paths=paths)
        rft.train.eval_every, rft.train.save_every = max(rft.train.steps // 2, 1), rft.train.steps
        arms[arm] = rft
    return pre, arms


def _draw(scenes, trajs: dict[str, np.ndarray], path: Path, n: int = 6, size: int = 224) -> None:
    """A row of BEV rasters with the trajectories drawn: expert white, reference yellow, RFT magenta."""
    import cv2

    from laviplan.data.raster import render_bev, world_to_pixels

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


def _train_heads(work: Path, scenes: Path, seed: int, cfg: PlannerStage):
    """Pretrain the reference, then the three equal-budget arms (each reused only if stamped)."""
    from laviplan.pipeline.clock import stage
    from laviplan.pipeline.reuse import reusable, write_stamp
    from laviplan.train.diffusion import run_diffusion_pretrain, run_diffusion_rft

    pre_cfg, arms = _configs(work, scenes, seed, cfg)
    for folder, cfg in (("pretrain", pre_cfg), *arms.items()):
        sizes = {"config": cfg.model_dump(mode="json"), "scenes": str(scenes)}
        if folder != "pretrain":  # the arms depend on the reference they start from
            sizes["reference"] = json.loads((work / "pretrain" / "stamp.json").read_text())
        if getattr(cfg.train, "lr_replay", None):  # ... and the control on the arm whose lr it replays
            sizes["lr_replay"] = json.loads((Path(cfg.train.lr_replay) / "stamp.json").read_text())
        if reusable(work / folder, seed, sizes, f"diffusion {folder}"):
            continue
        print(f"\nplanner: diffusion {folder} (at most {cfg.train.steps} steps)")
        with stage(folder):
            (run_diffusion_pretrain if folder == "pretrain" else run_diffusion_rft)(cfg)
        write_stamp(work / folder, seed, sizes)
    return pre_cfg, arms


def arm_scenes(eval_dir: str | os.PathLike, advice: str, arms=HEADS) -> dict[str, list[dict[str, Any]]]:
    """Per-scene values of each arm for one advice source, in test-scene order:
    ``{arm: [{"id", "pdms", "nc", "aligned"}]}`` (what a paired claim over seeds pools)."""
    out = {}
    for arm in arms:
        lines = (Path(eval_dir) / advice / arm / "scenes.jsonl").read_text(encoding="utf-8").splitlines()
        out[arm] = [{"id": r["token"], "pdms": r["pdms"], "nc": r["nc"], "aligned": r.get("aligned")}
                    for r in map(json.loads, lines)]
    return out


def _paired(scenes: dict[str, list[dict[str, Any]]], base: str, method: str, seed: int) -> dict[str, Any]:
    """Held-out PDMS of ``method`` against ``base`` on the same test scenes (paired bootstrap)."""
    from laviplan.metrics.bootstrap import paired_bootstrap

    a, b = ([r["pdms"] for r in scenes[arm]] for arm in (base, method))
    claim = paired_bootstrap({seed: (a, b)}, better="higher")
    return {k: claim[k] for k in ("a", "b", "diff", "ci95", "n", "holds")}


def _arm_trend(run_dir: Path) -> dict[str, Any]:
    """The fixed-scene trend of one arm: slopes with intervals and the denoiser error against the
    reference's (the same head at step 0)."""
    from laviplan.config import MetricsLogger
    from laviplan.train.diffusion import track_trend

    out: dict[str, Any] = {}
    for key in ("track/reward", "track_eta0/reward"):
        tr = track_trend(run_dir, key)
        out[key] = {"slope": tr["slope"], "ci95": tr["ci95"], "first": tr["first"], "last": tr["last"],
                    "rises": bool(tr["ci95"][0] > 0)}
    rows = MetricsLogger.read(run_dir / "track.jsonl")
    eps = sorted(k for k in rows[0] if k.startswith("track/eps_mse/"))
    out["eps_ratio"] = {k.rsplit("/", 1)[1]: float(np.mean(rows[-1][k]) / max(np.mean(rows[0][k]), 1e-12)) for k in eps}
    out["eps_within_2x"] = bool(all(v <= 2.0 for v in out["eps_ratio"].values()))
    metrics = json.loads((run_dir / "metrics.json").read_text())
    out.update({k.split("/", 1)[1]: metrics[k] for k in ("train/kl", "train/kl_update", "train/lr") if k in metrics})
    first = next((r for r in MetricsLogger.read(run_dir / "metrics.jsonl") if "train/grad_norm/pg" in r), {})
    # each loss term's gradient norm at the first step (its share of the policy gradient's: norm / pg)
    out["grad_norms_first_step"] = {k.rsplit("/", 1)[1]: v for k, v in first.items() if k.startswith("train/grad_norm/")}
    return out


def _fmt_ci(d: dict[str, Any], scale: float = 1.0) -> str:
    lo, hi = d["ci95"]
    return f"{scale * d['slope']:+.2f} [{scale * lo:+.2f}, {scale * hi:+.2f}]"


def _trend_table(trends: dict[str, dict[str, Any]]) -> str:
    rows = ("| Arm | reward: training sampler, x1e-3 / step [95 % CI] | eta 0, x1e-3 / step | tracked at step 0 -> last "
            "| epsilon error / reference's |\n|---|---|---|---|---|\n")
    for arm, tr in trends.items():
        a, b = tr["track/reward"], tr["track_eta0/reward"]
        eps = ", ".join(f"{k} {v:.2f}x" for k, v in tr["eps_ratio"].items())
        rows += (f"| {LABELS[arm]} | {_fmt_ci(a, 1e3)} | {_fmt_ci(b, 1e3)} | {a['first']:.3f} -> {a['last']:.3f} "
                 f"| {eps} |\n")
    return rows


def _claims_table(claims: dict[str, dict[str, Any]]) -> str:
    rows = "| Comparison (held-out PDMS, %) | baseline | method | difference [95 % CI] | n | holds |\n|---|---|---|---|---|---|\n"
    for name, c in claims.items():
        lo, hi = c["ci95"]
        rows += (f"| {name} | {100 * c['a']:.1f} | {100 * c['b']:.1f} | {100 * c['diff']:+.1f} "
                 f"[{100 * lo:+.1f}, {100 * hi:+.1f}] | {c['n']} | {c['holds']} |\n")
    return rows


def run(cfg: PlannerStage, out: Path, seed: int, scenes: Path, advice: dict[str, Any] | None = None) -> dict[str, Any]:
    """The planner stage on the synth-bev ``scenes``: the reference and the three arms of ``cfg``
    (:func:`_configs`), then the joint table. ``advice``: the advisor stage's block (its
    ``advisor_model`` answers the test scenes when it was trained on these ``scenes``)."""
    import torch

    from laviplan.config import write_text_atomic
    from laviplan.eval.planner import evaluate_planners, load_advice, plan_scenes, score_planner
    from laviplan.models.diffusion_inputs import load_scenes
    from laviplan.pipeline.clock import stage
    from laviplan.viz.plots import plot_runs

    work = Path(out) / "planner"
    work.mkdir(parents=True, exist_ok=True)
    scenes = Path(scenes)
    advisor = (advice or {}).get("advisor_model")
    if advisor and ((advice or {}).get("scenes") != str(scenes) or not Path(advisor).is_dir()):
        advisor = None  # trained on other scenes (or gone): not this scene set's advisor
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # 2 shared cores: one thread is much faster than two here
    try:
        pre_cfg, arms = _train_heads(work, scenes, seed, cfg)
        heads = [f"reference={work / 'pretrain'}"] + [f"{arm}={work / arm}" for arm in HEADS[1:]]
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
            with stage("eval"):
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
        # The claims use the system's advice (the advisor's) where there is one, else the oracle's.
        claim_advice = "advisor" if "advisor" in joint else "expert"
        per_scene = arm_scenes(work / "eval", claim_advice)
        # Each GRPO head also under the sampler it was trained with (its eta), beside eta 0.
        actions, _ = load_advice(sources[claim_advice], test, scenes_path=scenes)
        sampler_pdms = {}
        for arm in GRPO_ARMS:
            with stage("eval"):
                sampled = plan_scenes(work / arm, test, actions, seed=seed, eta=arms[arm].sampler.eta)
            sampler_pdms[arm] = {"eta0": joint[claim_advice][arm]["pdms"], "eta": arms[arm].sampler.eta,
                                 "training_sampler": round(score_planner(test, sampled, actions)["metrics"]["pdms"], 4)}
    finally:
        torch.set_num_threads(threads)

    trends = {arm: _arm_trend(work / arm) for arm in (*GRPO_ARMS, "reference_same_steps")}
    claims = {"reference_same_steps vs reference": _paired(per_scene, "reference", "reference_same_steps", seed)}
    claims.update({f"{arm} vs reference_same_steps": _paired(per_scene, "reference_same_steps", arm, seed)
                   for arm in GRPO_ARMS})
    pre_metrics = json.loads((work / "pretrain" / "metrics.json").read_text())
    rft_cfg = arms["rft"]
    diag = {
        "pretrain": {k: pre_metrics.get(k) for k in ("best_step", "best_val_loss", "stopped_step", "plateau")},
        "trends": trends, "claims": claims, "claims_advice": claim_advice, "sampler_pdms": sampler_pdms,
        "control_level_with_reference": bool(claims["reference_same_steps vs reference"]["ci95"][0] <= 0
                                             <= claims["reference_same_steps vs reference"]["ci95"][1]),
        "rft_steps": rft_cfg.train.steps, "pretrain_max_steps": pre_cfg.train.steps,
        "updates_per_arm": rft_cfg.train.steps * rft_cfg.train.ppo_epochs,
        "test_scenes": len(test), "reward_weights": {arm: arms[arm].reward.model_dump() for arm in GRPO_ARMS},
    }
    _draw(test, trajs, work / "test_scenes.png")
    plot_runs([work / arm for arm in (*GRPO_ARMS, "reference_same_steps")], work / "rft_curves.png",
              keys=["track/reward", "track_eta0/reward", "track/align", "track/pdms", "track/eps_mse/t899",
                    "train/kl", "train/kl_update", "train/lr"],
              title="Diffusion head: GRPO arms vs the same BC updates without the policy gradient (fixed scenes)")

    table = _joint_table(joint, baselines)
    print(f"\nDriving with Advice, advisor -> planner on {len(test)} synthetic test scenes, in %")
    print(table)
    trend_md, claims_md = _trend_table(trends), _claims_table(claims)
    print(f"Fixed-scene trend ({rft_cfg.train.track_scenes} training scenes x {rft_cfg.train.track_chains} chains, "
          f"fixed noise):\n{trend_md}\nHeld-out PDMS, advice {claim_advice}:\n{claims_md}")
    pre_d = diag["pretrain"]
    write_text_atomic(Path(out) / "planner_report.md", (
        "# Driving with Advice: advisor -> planner\n\n"
        f"Scenes {scenes} (seed {seed}). The reference pretrained to the plateau of its val loss: best step "
        f"{pre_d['best_step']} (val epsilon-MSE {pre_d['best_val_loss']:.4f}), stopped at {pre_d['stopped_step']} "
        f"(plateau: {pre_d['plateau']}). Then three arms with {diag['updates_per_arm']} updates each from it: GRPO with "
        f"the DwA reward {arms['rft'].reward.model_dump()}, GRPO with the PDM score alone (step discount "
        f"{arms['rft_pdms'].train.step_discount}), and the same BC updates without the policy gradient. GRPO: "
        f"{rft_cfg.train.steps} steps, G = {rft_cfg.train.group_size}, T = {rft_cfg.sampler.num_steps}, eta = "
        f"{rft_cfg.sampler.eta}, lr {rft_cfg.train.lr} under a KL trust region of {rft_cfg.train.kl_target} per step. "
        f"Evaluated with eta = 0 on the {len(test)} test scenes. The expert-primitive row is an oracle upper bound; the "
        "advisor row is the system.\n\n## PDMS (in %)\n\n" + table +
        f"\n## The trend of the training reward\n\n{rft_cfg.train.track_scenes} fixed training scenes x "
        f"{rft_cfg.train.track_chains} chains with fixed noise, every {rft_cfg.train.track_every} steps; the slope is "
        "the mean of per-scene least-squares slopes with its t interval over the scenes.\n\n" + trend_md +
        f"\n## Held-out PDMS (advice: {claim_advice}), paired over the test scenes\n\n" + claims_md +
        "\nEach GRPO head under its training sampler beside eta 0 (PDMS, %): " +
        ", ".join(f"{arm} {100 * v['training_sampler']:.1f} at eta {v['eta']} vs {100 * v['eta0']:.1f} at eta 0"
                  for arm, v in sampler_pdms.items()) + ".\n"
        "\n## Figures\n\n![test scenes: expert white, reference yellow, RFT magenta](planner/test_scenes.png)\n\n"
        "![GRPO curves](planner/rft_curves.png)\n"
    ))
    verdict = None
    if "advisor" in joint:
        c = claims["rft vs reference_same_steps"]
        verdict = {"rft_pdms": c["b"], "reference_same_steps_pdms": c["a"], "rft_beats_same_steps": c["holds"]}
    return {"joint": joint, "baselines": baselines, "advisor_vs_same_steps": verdict, "diagnostics": diag,
            "report": str(Path(out) / "planner_report.md"), "eval_dir": str(work / "eval")}
