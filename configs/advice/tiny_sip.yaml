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
  options:
    qa: data/synth_bev/qa_template.jsonl
    scene_split: sip        # the SIP pool: train scenes with sha256(token) < sip_fraction 0.8; DAG gets the rest
    rationale: [traffic_ahead]
    qa_questions: [traffic_ahead, stop]   # CPU budget: two QA families' rows plus the decision rows
train:
  epochs: 2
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
