# laviplan diffusion rft --config configs/advice/dit_collision_drft.yaml
# Paper-style recipe (GPU). Reward ablation 2/3: motion + collision (paper: 87.8 PDMS).
# Needs the pretrained head first: laviplan diffusion pretrain --config configs/advice/dit_dpretrain.yaml output_dir=outputs/diffusion-pretrain/dit
name: dit_collision
seed: 0
output_dir: outputs/diffusion-rft/dit_collision
init_from: outputs/diffusion-pretrain/dit
data:
  scenes: outputs/navsim-scenes
  train_split: train
  val_split: val
sampler:
  num_steps: 10
  eta: 0.5
  sigma_min: 0.04     # every stochastic step samples AND is scored with max(eta * sigma_DDIM, 0.04)
reward:
  align: 1.0
  safe: 5.0
  smooth: 0.0
  pdms: 0.0
train:
  steps: 5000
  scenes_per_step: 32
  group_size: 8
  loss: ppo
  ppo_epochs: 2
  clip_range: 0.2
  kl_coef: 0.05
  bc_coef: 0.1
  lr: 3e-05
  eval_every: 500
  eval_scenes: 512
  save_every: 500
