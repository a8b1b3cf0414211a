# Tiny twin of qwen2vl_2b_rft.yaml: same code path, CPU-sized (`make demo` runs it with configs/demo/laviplan.yaml's overrides).
#   laviplan data synth-road --out data/synth_road
#   laviplan model tiny --out models/tiny
#   laviplan sft --config configs/laviplan/tiny_sft.yaml     # SFT on the SFT pool only
# run:
#   laviplan rft --config configs/laviplan/tiny_rft.yaml
# then: laviplan eval roadwork --data data/synth_road/annotations/trajectories_val_equidistant.json --images-root data/synth_road --model <run>/final
# Deviations from the paper recipe, for the tiny model: full weights (no LoRA), lr 1e-4, group size 4,
# temperature 1.0 and repetition penalty 1.0 (its digit-per-token tokenizer repeats tokens in every answer,
# so a 1.2 penalty breaks the coordinate lists), completions capped at 320 tokens (20 points + reasoning).
name: tiny_rft
seed: 0
model:
  name_or_path: outputs/sft/tiny_sft/latest/final   # the newest complete run of tiny_sft.yaml
  dtype: float32
lora:
  enabled: false
data:
  builder: roadwork
  annotations: data/synth_road/annotations/trajectories_train_equidistant.json
  val_annotations: data/synth_road/annotations/trajectories_val_equidistant.json   # the held-out test set: never a training row
  images_root: data/synth_road
  split: rft
  rft_easy_hard: [6, 4]
  options: {}   # the roadwork builder takes none
  # data.prompt is inherited from the SFT folder (laviplan_data.json) unless set here
rewards:
  - {name: format, weight: 1.0, params: {num_points: 20}}
  - {name: planning, weight: 1.0, params: {units: px}}
monitor:
  well_formed: {name: format}   # the reward that counts a completion as well formatted
train:
  max_steps: 40
  per_device_batch_size: 8      # completions: 2 prompts x 4
  gradient_accumulation_steps: 1
  lr: 1.0e-4
  lr_scheduler: constant
  precision: fp32
  logging_steps: 1
  save_steps: 20
  save_total_limit: 1
grpo:
  num_generations: 4
  steps_per_generation: 4   # one generate call serves 4 optimiser steps (same prompts and completions per step): 1.28x faster per step on one CPU thread (scripts/bench_rft.py --settings 1,4)
  beta: 0.04
  loss_type: grpo
  scale_rewards: group
  temperature: 1.0
  top_p: 0.95
  repetition_penalty: 1.0
  max_completion_length: 320
