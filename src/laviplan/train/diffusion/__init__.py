"""Training loops of the diffusion trajectory head: epsilon-MSE pretraining and GRPO over chains.

Both are plain loops over ``accelerate``'s public API (``Accelerator.prepare``, ``backward``,
``clip_grad_norm_``), because no trainer fits a diffusion policy. Each reads top to bottom:
seed -> run folder -> data -> model -> resume -> loop (metrics JSONL, tqdm, atomic checkpoints)
-> final ``save_pretrained`` folder ``<run>/model`` -> ``<run>/metrics.json``.

Determinism and resume: the batch indices and the noise of step ``s`` come from generators seeded
by ``(seed, s)``, so a run resumed from a checkpoint at step ``s`` continues exactly as the
uninterrupted run would (model, AdamW state and step are in the checkpoint; no pickles).

Multi-process (``accelerate launch``, DDP; gloo on the CPU): rank 0 alone makes the run folder
and writes files; every rank draws the step's *global* batch and noise from the same ``(seed, s)``
generators and keeps its slice, so W processes x batch b train like 1 process x batch W*b, and the
logged metrics are averaged over the ranks. What "the same" means for each loop is in the
docstrings of :func:`epsilon_mse_pretrain` and :func:`diffusion_grpo`.

Modules: :mod:`~laviplan.train.diffusion.pretrain` (the pretraining loop),
:mod:`~laviplan.train.diffusion.grpo` (the GRPO loop and its advantages),
:mod:`~laviplan.train.diffusion.tracking` (val rewards and the fixed-scene trend),
:mod:`~laviplan.train.diffusion.checkpoint` (checkpoints and resume) and
:mod:`~laviplan.train.diffusion.loop` (what both loops share). The reward the GRPO loop calls on
scenes, :class:`~laviplan.rewards.diffusion.SceneRewarder`, lives with the rewards it sums.
"""

from laviplan.rewards.diffusion import RewardFn, SceneRewarder
from laviplan.train.diffusion.checkpoint import (
    checkpoint_state,
    latest_checkpoint,
    load_checkpoint,
    resolve_model_dir,
    save_checkpoint,
)
from laviplan.train.diffusion.grpo import (
    LR_FILE,
    component_advantages,
    diffusion_grpo,
    group_advantages,
    read_bc_weight_replay,
    read_lr_replay,
    run_diffusion_rft,
    truncated_advantages,
    varying_groups,
)
from laviplan.train.diffusion.pretrain import EarlyStopping, epsilon_mse_pretrain, eval_eps_mse, run_diffusion_pretrain
from laviplan.train.diffusion.tracking import FixedSceneTracker, evaluate_rewards, track_trend

__all__ = [
    "run_diffusion_pretrain",
    "run_diffusion_rft",
    "epsilon_mse_pretrain",
    "diffusion_grpo",
    "group_advantages",
    "component_advantages",
    "SceneRewarder",
    "FixedSceneTracker",
    "EarlyStopping",
    "track_trend",
    "save_checkpoint",
    "load_checkpoint",
    "checkpoint_state",
    "latest_checkpoint",
    "resolve_model_dir",
    "eval_eps_mse",
    "evaluate_rewards",
    "read_bc_weight_replay",
    "read_lr_replay",
    "truncated_advantages",
    "varying_groups",
    "LR_FILE",
    "RewardFn",
]
