# Curriculum stage of the tiny LaViPlan SFT: short questions the image decides ("Which way do we
# drive?" -> the manoeuvre clause of the reasoning target; "Where does our path end?" -> the last
# path point), on the same SFT pool, before tiny_sft.yaml. After
#   laviplan data synth-road --out data/synth_road
#   laviplan model tiny --out models/tiny
# run:
#   laviplan sft --config configs/laviplan/tiny_questions_sft.yaml
#   laviplan sft --config configs/laviplan/tiny_sft.yaml model.name_or_path=outputs/sft/<stamp>_tiny_questions_sft/final
# It raised the parse rate but not the manoeuvre accuracy, so the demo and reproduce run without it
# (stage.questions in configs/demo/laviplan.yaml turns the demo's on; docs/notebook/2026-12-24_more_recipe_comments.md).
name: tiny_questions_sft
seed: 0
model:
  name_or_path: models/tiny
  dtype: float32
lora:
  enabled: false
data:
  builder: roadwork_questions
  annotations: data/synth_road/annotations/trajectories_train_equidistant.json
  val_annotations: data/synth_road/annotations/trajectories_val_equidistant.json   # the held-out test set: never a training row
  images_root: data/synth_road
  split: sft   # the same SFT pool as tiny_sft.yaml
  options:
    questions: [maneuver, path_end]
  prompt:   # laviplan.data.prompts.DEFAULT_INSTRUCTION, the paper recipes' instruction
    instruction: >-
      You are the planner of the ego vehicle. The front-camera image is {width} x {height} pixels
      (origin top-left, x to the right, y down). Predict the ego vehicle's future trajectory as
      {num_points} points [[x, y], ...] in these pixel coordinates, ordered from near to far.
      First reason about the scene inside <think></think>, then give only the points inside
      <answer></answer>.
train:             # tiny_sft.yaml's optimiser; the rows are short (about 50 tokens with the image)
  epochs: 1   # unused: max_steps > 0
  max_steps: 600
  per_device_batch_size: 8
  gradient_accumulation_steps: 1
  lr: 2.0e-3
  weight_decay: 0.0
  warmup_ratio: 0.03
  lr_scheduler: cosine
  precision: fp32
  logging_steps: 10
  save_steps: 10000
  save_total_limit: 1
sft:
  max_length: null
