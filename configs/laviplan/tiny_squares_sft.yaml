# The vision-path check: tiny_sft.yaml's optimiser on the text-free square task (one square on a
# 112 x 112 image; the prompt is always the same, so only the image tells the answer). After
#   laviplan model tiny --out models/tiny [--family qwen2_5_vl|mllama]
# run:
#   laviplan sft --config configs/laviplan/tiny_squares_sft.yaml                      # quadrant, 400 steps
#   laviplan sft --config configs/laviplan/tiny_squares_sft.yaml data.options.task=colour train.max_steps=100
# or, for every family with steps-to-90 % held-out: python scripts/check_vision_path.py
name: tiny_squares_sft
seed: 0
model:
  name_or_path: models/tiny
  dtype: float32
lora:
  enabled: false
data:
  builder: squares
  annotations: squares        # a label only: the builder draws its images in memory
  images_root: null           # the images are drawn in memory
  val_annotations: null
  split: sft
  options:
    task: quadrant            # quadrant (where) or colour (what)
    n: 1024                   # training rows; the held-out rows come from another random stream
  prompt:   # unread by the squares builder (it writes its own prompts); SFT states one: DEFAULT_INSTRUCTION
    instruction: >-
      You are the planner of the ego vehicle. The front-camera image is {width} x {height} pixels
      (origin top-left, x to the right, y down). Predict the ego vehicle's future trajectory as
      {num_points} points [[x, y], ...] in these pixel coordinates, ordered from near to far.
      First reason about the scene inside <think></think>, then give only the points inside
      <answer></answer>.
train:                        # tiny_sft.yaml's optimiser
  epochs: 1   # unused: max_steps > 0
  max_steps: 400
  per_device_batch_size: 8
  gradient_accumulation_steps: 1
  lr: 2.0e-3
  weight_decay: 0.0
  warmup_ratio: 0.03
  lr_scheduler: cosine
  precision: fp32
  logging_steps: 25
  save_steps: 10000
  save_total_limit: 1
  progress_bar: false
sft:
  max_length: null
