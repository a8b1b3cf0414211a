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
  eta: 0.5
  sigma_min: 0.04     # every stochastic step samples AND is scored with max(eta * sigma_DDIM, 0.04)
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
  kl_coef: 0.05
  bc_coef: 0.1
  lr: 0.0003
  eval_every: 50
  eval_scenes: 60
  save_every: 50
