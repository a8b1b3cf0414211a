# Tiny qwen2_5_vl twin (the qwen2_5_vl code path): same code path, CPU-sized. After
#   laviplan data synth-road --out data/synth_road
#   laviplan model tiny --family qwen2_5_vl --out models/tiny_qwen25vl
# run:
#   laviplan sft --config configs/laviplan/tiny_qwen25vl_sft.yaml
# then: laviplan eval roadwork --data data/synth_road/annotations/trajectories_val_equidistant.json --images-root data/synth_road --model <run>/final
# The tiny model is random, so it is fully fine-tuned (lora.enabled=false) at a large learning rate.
name: tiny_qwen25vl_sft
seed: 0
model:
  name_or_path: models/tiny_qwen25vl
  dtype: float32
lora:
  enabled: false
data:
  builder: roadwork
  annotations: data/synth_road/annotations/trajectories_train_equidistant.json
  images_root: data/synth_road
  split: all
train:
  epochs: 3   # 600 steps of batch 8 on the 1,600 synthetic train scenes
  per_device_batch_size: 8
  gradient_accumulation_steps: 1
  lr: 2.0e-3
  weight_decay: 0.0
  warmup_ratio: 0.03
  lr_scheduler: cosine
  precision: fp32
  logging_steps: 10
  save_steps: 200
  save_total_limit: 1
sft:
  max_length: null
