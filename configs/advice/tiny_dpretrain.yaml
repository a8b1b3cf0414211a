# laviplan diffusion pretrain --config configs/advice/tiny_dpretrain.yaml
# Tiny twin of dit_dpretrain.yaml: about 2 minutes on 2 CPU cores.
# Scenes first: laviplan data synth-bev --out outputs/synth-bev --n 2000 --seed 0
name: tiny
seed: 0
output_dir: outputs/diffusion-pretrain/tiny
data:
  scenes: outputs/synth-bev
  train_split: train
  val_split: val
model:
  d_model: 64
  n_layers: 2
  n_heads: 4
  raster_size: 64
  encoder_channels: [16, 32, 64]
  num_train_timesteps: 1000
  beta_schedule: cosine
  sampler:
    num_steps: 10
    eta: 0.0
train:
  steps: 3000          # at most: early stopping ends it at the val plateau
  batch_size: 64
  lr: 0.001
  warmup_steps: 50
  log_every: 25
  eval_every: 100
  eval_repeats: 8        # noise draws per val trajectory: a val loss precise enough to stop on
  patience: 4            # stop after 4 evaluations without a 1 % gain: the reference is converged, so an
  min_improvement: 0.01  # equal-budget BC-only control from it measures GRPO, not more supervised training
  save_every: 250
