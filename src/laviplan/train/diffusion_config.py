"""Configs of the two diffusion-head stages: ``laviplan diffusion pretrain`` (shipped as
``configs/advice/*_dpretrain.yaml``) and ``laviplan diffusion rft`` (``configs/advice/*_drft.yaml``).
Pydantic only; loading a config never imports torch.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from laviplan.config import StrictModel
from laviplan.models.diffusion_config import DiTConfig, SamplerConfig
from laviplan.train.sections import RunSection

__all__ = [
    "SceneDataConfig",
    "PretrainTrainConfig",
    "DiffusionPretrainConfig",
    "RewardWeights",
    "RFTTrainConfig",
    "DiffusionRFTConfig",
]


class SceneDataConfig(StrictModel):
    """Where the BEV scenes come from (scene JSONL, :mod:`laviplan.data.scenes`, e.g. from ``data synth-bev``)."""

    scenes: str = Field(description="scenes JSONL file, or a folder holding scenes.jsonl (synth-bev --out DIR)")
    train_split: str = Field("train", description="value of the scenes' 'split' key used for training")
    val_split: str | None = Field("val", description="split evaluated during training (null: none)")
    max_scenes: int | None = Field(None, ge=1, description="use at most this many training scenes")


class _SceneRunConfig(RunSection):
    name: str = Field("tiny", description="run name: <output_root>/<command>/<timestamp>_<name>/")
    data: SceneDataConfig = Field(description="scenes")


_OUTPUT_DIR = "explicit run folder (null: <output_root>/<command>/<timestamp>_<name>)"


class PretrainTrainConfig(StrictModel):
    steps: int = Field(3000, ge=1, description="optimizer steps (at most, with patience)")
    batch_size: int = Field(64, ge=1, description="scenes per step and process (global batch: batch_size x processes)")
    lr: float = Field(1e-3, gt=0.0, description="AdamW learning rate (peak, after warm-up)")
    lr_schedule: Literal["cosine", "plateau"] = Field(
        "cosine",
        description="after warm-up: 'cosine' decays the lr to 10% at train.steps; 'plateau' holds it and multiplies it "
        "by lr_decay at each val plateau (patience evaluations without a min_improvement gain), stopping at the "
        "plateau after max_decays decays, so the run ends both at its plateau and with an annealed lr",
    )
    lr_decay: float = Field(0.5, gt=0.0, lt=1.0, description="'plateau' schedule: lr factor at each plateau")
    max_decays: int = Field(3, ge=1, description="'plateau' schedule: decays before the next plateau stops the run")
    weight_decay: float = Field(1e-4, ge=0.0, description="AdamW weight decay")
    warmup_steps: int = Field(50, ge=0, description="linear warm-up steps")
    grad_clip: float = Field(1.0, gt=0.0, description="clip the gradient norm")
    log_every: int = Field(25, ge=1, description="write train metrics every N steps")
    eval_every: int = Field(100, ge=1, description="epsilon-MSE on the val split every N steps")
    eval_repeats: int = Field(
        8, ge=1, description="noise draws (timestep and noise) per val trajectory in that evaluation (fixed across "
        "evaluations), so that its steps can be compared"
    )
    patience: int | None = Field(
        4, ge=1,
        description="early stopping: stop after this many val evaluations without a relative improvement of "
        "min_improvement; the saved model is then the best val step's (null: run all steps, save the last)",
    )
    min_improvement: float = Field(0.01, ge=0.0, lt=1.0, description="relative val-loss gain that resets patience")
    save_every: int = Field(250, ge=1, description="atomic checkpoint every N steps (resume restarts from it)")
    keep_checkpoints: int = Field(2, ge=1, description="newest checkpoints kept")
    mixed_precision: Literal["no", "fp16", "bf16"] = Field("no", description="accelerate mixed precision")
    advice_dropout: float = Field(
        0.1, ge=0.0, lt=1.0, description="share of samples trained with 'no advice' (so unparseable advice has a meaning)"
    )


class DiffusionPretrainConfig(_SceneRunConfig):
    """``laviplan diffusion pretrain``: epsilon-MSE on expert trajectories, expert primitive as advice."""

    output_dir: str | None = Field("outputs/diffusion-pretrain/tiny", description=_OUTPUT_DIR)

    model: DiTConfig = Field(default_factory=DiTConfig, description="architecture and DDPM schedule")
    train: PretrainTrainConfig = Field(default_factory=PretrainTrainConfig, description="optimisation")

    @model_validator(mode="after")
    def _early_stopping_needs_val(self) -> "DiffusionPretrainConfig":
        if self.train.patience is not None and self.data.val_split is None:
            raise ValueError("train.patience (early stopping) needs data.val_split: it stops on the val loss")
        if self.train.lr_schedule == "plateau" and self.train.patience is None:
            raise ValueError("train.lr_schedule 'plateau' needs train.patience: it decays the lr at each val plateau")
        return self


class RewardWeights(StrictModel):
    """``w1 r_align + w2 r_safe + w3 r_smooth + w4 pdms`` (laviplan.rewards.diffusion)."""

    align: float = Field(1.0, description="w1: the primitive of x0 (read against the scene's route) == advice (0/1)")
    align_softness: float = Field(
        0.0, ge=0.0, description="0: r_align is the 0/1 match; > 0: sigmoid(margin / align_softness), the margin "
        "being how far x0 lies inside the advice's region in units of each threshold (continuous)")
    safe: float = Field(5.0, description="w2: minus the share of steps with ego-agent overlap (5 beat 1 on the val split)")
    smooth: float = Field(0.2, description="w3: minus mean |jerk| / jerk_scale")
    pdms: float = Field(1.0, description="w4: the PDM score itself (optional, slower; 0: off)")
    jerk_scale: float = Field(8.37, gt=0.0, description="jerk scale of r_smooth (m/s^3; NAVSIM comfort bound)")
    pdms_simulate: bool = Field(True, description="score the pdms reward on LQR-tracked states")
    pdms_version: Literal["v1.1", "v2"] = Field("v1.1", description="the pdms reward: NAVSIM v1.1 PDMS or v2 EPDMS")
    pdms_nuplan_speed_fit: bool = Field(False, description="fit the pdms reward's tracker speeds with nuPlan's intended "
                                        "jerk penalty instead of NAVSIM's banded matrix (off: NAVSIM's scores)")

    @model_validator(mode="after")
    def _some_weight(self) -> "RewardWeights":
        if not any((self.align, self.safe, self.smooth, self.pdms)):
            raise ValueError("at least one reward weight must be non-zero")
        return self


class RFTTrainConfig(StrictModel):
    steps: int = Field(100, ge=1, description="GRPO steps (each: sample, score, update)")
    scenes_per_step: int = Field(8, ge=1, description="scenes per step and process (each with its G chains)")
    group_size: int = Field(8, ge=2, description="G chains per scene (ReCogDrive: 8)")
    loss: Literal["ppo", "reinforce"] = Field("ppo", description="PPO-clip per denoising step, or REINFORCE")
    ppo_epochs: int = Field(2, ge=1, description="updates on each batch of chains (1 for REINFORCE)")
    clip_range: float = Field(0.2, gt=0.0, description="PPO ratio clip")
    step_discount: float = Field(
        1.0, gt=0.0, le=1.0, description="weight gamma^(T-1-i) of denoising step i (last step 1; ReCogDrive 0.6)"
    )
    kl_coef: float = Field(1.0, ge=0.0, description="exact per-step Gaussian KL to the frozen reference")
    kl_target: float | None = Field(
        2e-3, gt=0.0,
        description="trust region: target of the exact KL between the sampling policy and the policy after the "
        "step's updates (per chain, step-weighted as the loss). The lr is divided by 1.5 after a step whose KL "
        "exceeds 2x the target and multiplied by 1.5 (up to train.lr) after one below half of it. AdamW's step "
        "does not shrink with the loss weights or the gradient clip, and the PPO clip cannot act on the first "
        "epoch (ratio 1), so without this only the lr bounds an update (null: off)",
    )
    min_lr_scale: float = Field(0.01, gt=0.0, le=1.0, description="the trust region never takes the lr below this share of train.lr")
    bc_coef: float = Field(
        3.0, ge=0.0,
description="behaviour cloning: weight of the epsilon-MSE on expert trajectories; large enough that its "
        "gradient holds the denoiser beside the policy gradient's (train/grad_norm/* in metrics.jsonl; "
        "docs/notebook/2026-12-24_recipe_comments.md)",
    )
    bc_batch_size: int = Field(32, ge=1, description="expert trajectories per BC term and process")
    bc_advice_dropout: float = Field(
        0.1, ge=0.0, lt=1.0,
        description="share of BC samples trained with 'no advice', as pretraining's advice_dropout (keep them equal)",
    )
    policy_gradient: bool = Field(
        True,
        description="false: the equal-budget control (reference_same_steps): the same updates and BC batches "
        "(timesteps, noise and advice dropout drawn alike) from the same reference, without the policy-gradient and "
        "KL terms (no chains sampled); with lr_replay, the same per-step lr too",
    )
    lr_replay: str | None = Field(
        None,
        description="a finished GRPO run folder (or its lr.json) whose per-step lr this run takes step for step, "
        "instead of its own warm-up and trust region: the control arm follows the GRPO arm's lr schedule",
    )
    adv_eps: float = Field(1e-4, gt=0.0, description="added to the group std of the advantage")
    advantages: Literal["total", "per_component", "truncated"] = Field(
        "per_component",
        description="total: the weighted reward's (r - mean) / std within each group; per_component: each reward "
        "term normalised within its group, then weighted and summed (a binary term then cannot drown a continuous "
        "one's signal by its larger within-group variance); truncated: the total's group advantage kept only where "
        "positive and the sample scores at least the scene's logged trajectory, -1 for a sample that collides or "
        "leaves the drivable area (DiffusionDriveV2)",
    )
    bc_weight_beaten: float | None = Field(
        None, ge=0.0, le=1.0,
        description="per-scene BC weight (DiffusionDriveV2: 0.1): BC on the step's own scenes, each "
        "max(1, bc_batch_size // scenes_per_step) times with its own timestep and noise, weight 1 where no chain "
        "beats the scene's logged trajectory and this value where one does (needs advantages: truncated; the "
        "control arm replays the GRPO arm's weights from its lr.json via lr_replay). null: BC on its own draw of "
        "bc_batch_size scenes, weight 1",
    )
    drop_constant_groups: bool = Field(
        False,
        description="average the policy-gradient loss over the groups whose rewards vary only (a group whose "
        "chains all score alike has zero advantages; DAPO's dynamic sampling drops it)",
    )
    lr: float = Field(1e-4, gt=0.0, description="AdamW learning rate (constant after warm-up; the trust region may lower it)")
    weight_decay: float = Field(0.0, ge=0.0, description="AdamW weight decay")
    warmup_steps: int = Field(5, ge=0, description="linear warm-up steps")
    grad_clip: float = Field(1.0, gt=0.0, description="clip the gradient norm")
    log_every: int = Field(5, ge=1, description="write train metrics every N steps")
    eval_every: int = Field(50, ge=1, description="deterministic (eta=0) rewards on the val split every N steps")
    eval_scenes: int = Field(60, ge=1, description="val scenes used by that evaluation")
    track_every: int = Field(
        10, ge=1,
        description="every N steps (and at steps 0 and the last) score a fixed set of training scenes with fixed "
        "noise: the training sampler's and eta 0's rewards, and the denoiser's epsilon error at track_t "
        "(metrics.jsonl track/*, per scene in track.jsonl): the trend of what GRPO optimises",
    )
    track_scenes: int = Field(
        128, ge=0,
description="training scenes in that fixed set (0: no tracking); the slope's interval is over these scenes, "
        "so more of them narrow it (docs/notebook/2026-12-24_recipe_comments.md)",
    )
    track_chains: int = Field(8, ge=1, description="chains per tracked scene (fixed x_T and step noise)")
    track_t: list[float] = Field(
        default_factory=lambda: [0.1, 0.5, 0.9],
        description="timesteps of the tracked epsilon error, as shares of N (0.9 -> t = 899 of 1000)",
    )
    track_seed: int = Field(
        0, description="seed of the tracked scenes and noise; not the run seed, so arms and seeds share them"
    )
    save_every: int = Field(50, ge=1, description="atomic checkpoint every N steps")
    keep_checkpoints: int = Field(2, ge=1, description="newest checkpoints kept")
    mixed_precision: Literal["no", "fp16", "bf16"] = Field("no", description="accelerate mixed precision")

    @model_validator(mode="after")
    def _reinforce_one_epoch(self) -> "RFTTrainConfig":
        if self.loss == "reinforce" and self.ppo_epochs != 1:
            raise ValueError("loss 'reinforce' is on-policy: set ppo_epochs to 1")
        if not self.policy_gradient and self.bc_coef <= 0:
            raise ValueError("policy_gradient false (the control arm) trains by BC alone: bc_coef must be > 0")
        if self.bc_weight_beaten is not None:
            if self.bc_coef <= 0:
                raise ValueError("train.bc_weight_beaten weights the BC term: bc_coef must be > 0")
            if self.policy_gradient and self.advantages != "truncated":
                raise ValueError("train.bc_weight_beaten needs advantages: truncated (the logged trajectory's score "
                                 "decides which scenes a chain beat)")
            if not self.policy_gradient and self.lr_replay is None:
                raise ValueError("train.bc_weight_beaten in the control arm (policy_gradient false) replays the GRPO "
                                 "arm's per-scene weights: set train.lr_replay to that run")
        if any(not 0 < f <= 1 for f in self.track_t):
            raise ValueError(f"train.track_t: shares of N in (0, 1], got {self.track_t}")
        return self


class DiffusionRFTConfig(_SceneRunConfig):
    """``laviplan diffusion rft``: GRPO over DDIM denoising chains against the frozen pretrained head."""

    output_dir: str | None = Field("outputs/diffusion-rft/tiny", description=_OUTPUT_DIR)

    init_from: str = Field(description="pretrained head: a save_pretrained folder, or a pretrain run folder")
    sampler: SamplerConfig = Field(
        default_factory=lambda: SamplerConfig(num_steps=10, eta=1.0, stochastic_last_step=True),
        description="stochastic DDIM used for the chains (eta > 0; every step, the last included, a policy step); "
        "its num_steps is also the saved eval T",
    )
    reward: RewardWeights = Field(default_factory=RewardWeights, description="reward weights")
    train: RFTTrainConfig = Field(default_factory=RFTTrainConfig, description="optimisation")

    @model_validator(mode="after")
    def _stochastic(self) -> "DiffusionRFTConfig":
        if self.sampler.eta <= 0:
            raise ValueError("sampler.eta must be > 0 for RL (each denoising step must be a Gaussian policy step)")
        if self.sampler.num_steps < 2:
            raise ValueError("sampler.num_steps must be >= 2 for RL")
        return self
