# Tiny twin of qwen2vl_2b_sft.yaml: same code path, CPU-sized. After
#   laviplan data synth-road --out data/synth_road
#   laviplan model tiny --out models/tiny
# run:
#   laviplan sft --config configs/laviplan/tiny_sft.yaml
# then: laviplan eval roadwork --data data/synth_road/annotations/trajectories_val_equidistant.json --images-root data/synth_road --model <run>/final
# The tiny model is random, so it is fully fine-tuned (lora.enabled=false) at a large learning rate.
# The image is read late (docs/notebook/2026-12-14_tiny_sft_recipe.md).
name: tiny_sft
seed: 0
model:
  name_or_path: models/tiny
  dtype: float32
lora:
  enabled: false
data:
  builder: roadwork
  annotations: data/synth_road/annotations/trajectories_train_equidistant.json
  val_annotations: data/synth_road/annotations/trajectories_val_equidistant.json   # the held-out test set: never a training row
  images_root: data/synth_road
  split: sft   # the SFT pool (sha256 of the id < 0.8): 1,291 of the 1,600 train scenes; RFT draws from the rest
  options: {}   # the roadwork builder takes none
  prompt:
    # shorter than the default instruction (fewer tokens per step on a CPU); same facts: image
    # size, point count and order, answer format
    instruction: "Image {width}x{height} px, origin top-left. Plan {num_points} points [[x, y], ...] near to far: <think>reason</think><answer>points</answer>."
train:
  epochs: 1   # unused: max_steps > 0
  max_steps: 2000   # batch 8: 12.4 epochs of the 1,291-row SFT pool
  per_device_batch_size: 8
  gradient_accumulation_steps: 1
  lr: 2.0e-3
  weight_decay: 0.0
  warmup_ratio: 0.03
  lr_scheduler: cosine
  precision: fp32
  logging_steps: 10
  save_steps: 400
  save_total_limit: 1
sft:
  max_length: null
