# Tiny mllama twin (the mllama code path): same code path, CPU-sized. After
#   laviplan data synth-road --out data/synth_road
#   laviplan model tiny --family mllama --out models/tiny_mllama
# run:
#   laviplan sft --config configs/laviplan/tiny_mllama_sft.yaml
# then: laviplan eval roadwork --data data/synth_road/annotations/trajectories_val_equidistant.json --images-root data/synth_road --model <run>/final
# The tiny model is random, so it is fully fine-tuned (lora.enabled=false) at a large learning rate.
name: tiny_mllama_sft
seed: 0
model:
  name_or_path: models/tiny_mllama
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
  prompt:   # laviplan.data.prompts.DEFAULT_INSTRUCTION, the paper recipes' instruction
    instruction: >-
      You are the planner of the ego vehicle. The front-camera image is {width} x {height} pixels
      (origin top-left, x to the right, y down). Predict the ego vehicle's future trajectory as
      {num_points} points [[x, y], ...] in these pixel coordinates, ordered from near to far.
      First reason about the scene inside <think></think>, then give only the points inside
      <answer></answer>.
train:
  epochs: 1   # unused: max_steps > 0
  max_steps: 600   # batch 8: 3.7 epochs of the 1,291-row SFT pool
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
