# laviplan diffusion rft --config configs/advice/tiny_t20_drft.yaml
# Tiny twin (2 CPU cores, about 2 minutes). Denoising-step ablation: T = 20 (paper: 91.1 PDMS).
# Needs the pretrained head first: laviplan diffusion pretrain --config configs/advice/tiny_dpretrain.yaml
name: tiny_t20
seed: 0
output_dir: outputs/diffusion-rft/tiny_t20
init_from: outputs/diffusion-pretrain/tiny
data:
  scenes: outputs/synth-bev
  train_split: train
  val_split: val
sampler:
  num_steps: 20
  eta: 1.0            # DDPM-size noise at every step (ReCogDrive: eta 1): the policy's steps, not x_T, decide a chain
  sigma_min: 0.04     # every stochastic step samples AND is scored with max(eta * sigma_DDIM, 0.04)
  start: 0.9          # first step t = 899, not 999 (alpha_bar 2e-9 there: its predicted x0 is the clamp)
  stochastic_last_step: true  # the last step (to the clean sample) samples with sigma_min and is a policy step. Deterministic,
                      # the policy gradient never reaches the map that makes the output: on the tiny twin (converged
                      # 3,000-scene heads) the DwA reward at eta 0 rose in all 5 seeds with it, in 1 of 4 without
reward:
  align: 1.0
  safe: 5.0
  smooth: 0.2
  pdms: 1.0
train:
  steps: 100
  scenes_per_step: 8
  group_size: 8
  loss: ppo
  ppo_epochs: 2
  clip_range: 0.2
  # KL to the frozen reference at 1.0, not 0.05: from a converged reference (3,000 pretraining steps,
  # 3,000 scenes) the policy gradient of 8 scenes x 8 chains lowered the fixed-scene reward at every lr
  # tried (1e-5 to 1e-4); at 1.0 it stays level (a step along even a 256-scene gradient estimate of
  # norm 0.03 already lowers it: the reference sits on a sharp maximum of its own reward).
  kl_coef: 1.0
  # BC at 0.1 had 1.5 % of the policy gradient's norm at the first step (eta 1; 1/1700 at eta 0.5),
  # so it could not hold the denoiser; at 3.0 it has about 45 % (train/grad_share/bc in metrics.jsonl).
  bc_coef: 3.0
  advantages: per_component  # as the base recipe: each reward term normalised within its group
  # AdamW's step is set by the lr alone (not the loss weights or the gradient clip): the
  # policy gradient alone lowered alignment at 3e-4 and barely moved it at 3e-5. The trust region
  # lowers the lr whenever an update moves the policy by more than 2 x kl_target.
  lr: 0.0001
  kl_target: 0.002
  eval_every: 50
  eval_scenes: 60
  save_every: 50
