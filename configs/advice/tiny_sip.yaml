# Driving with Advice, stage 1 (SIP), tiny twin of qwen25vl_3b_sip.yaml. After
#   laviplan data synth-bev --out data/synth_bev --image-size 112
#   laviplan advisor label --scenes data/synth_bev/scenes.jsonl --teacher template --out data/synth_bev/qa_template.jsonl
#   laviplan model tiny --out models/tiny
# run:
#   laviplan sft --config configs/advice/tiny_sip.yaml
# then: laviplan eval advice --scenes data/synth_bev/scenes.jsonl --model <run>/final
name: tiny_sip
seed: 0
model:
  name_or_path: models/tiny
  dtype: float32
lora:
  enabled: false          # the tiny model is random: full fine-tuning
data:
  builder: advice_sip
  annotations: data/synth_bev/scenes.jsonl
  split: all
  images_root: null      # null: image paths are relative to the scene file's folder
  val_annotations: null  # no held-out file: the scene_split option picks the pool
  prompt:   # unread by the advice_sip builder (it writes its own prompts); SFT states one: DEFAULT_INSTRUCTION
    instruction: >-
      You are the planner of the ego vehicle. The front-camera image is {width} x {height} pixels
      (origin top-left, x to the right, y down). Predict the ego vehicle's future trajectory as
      {num_points} points [[x, y], ...] in these pixel coordinates, ordered from near to far.
      First reason about the scene inside <think></think>, then give only the points inside
      <answer></answer>.
  options:
    qa: data/synth_bev/qa_template.jsonl
    scene_split: sip        # the SIP pool: train scenes with sha256(token) < sip_fraction 0.8; DAG gets the rest
    rationale: [traffic_ahead]
    qa_questions: [traffic_ahead, stop]   # CPU budget: two QA families' rows plus the decision rows
train:
  epochs: 2
  max_steps: -1   # train.epochs decides the length
  per_device_batch_size: 16
  lr: 2.0e-3
  warmup_ratio: 0.03
  lr_scheduler: cosine
  precision: fp32
  logging_steps: 10
  save_steps: 200
  save_total_limit: 1
sft:
  max_length: null
