# Driving with Advice, stage 1 (SIP): QA SFT of Qwen2.5-VL-3B-Instruct with LoRA on teacher answers.
# Teacher labels first, e.g. InternVL3-78B served by vLLM (OpenAI-compatible):
#   laviplan advisor label --scenes data/navsim/navtrain_scenes.jsonl --split sip --teacher endpoint:http://localhost:8000/v1@OpenGVLab/InternVL3-78B --out data/navsim/qa_internvl3.jsonl
# (--split sip: only the SIP pool is labelled; the DAG pool, sha256(token) >= 0.8, is kept for GRPO)
# laviplan sft --config configs/advice/qwen25vl_3b_sip.yaml   (one process)
# 8 GPUs:  accelerate launch --config_file configs/accelerate/multi_gpu_ddp.yaml -m laviplan.cli sft --config configs/advice/qwen25vl_3b_sip.yaml
# The paper gives the model, LoRA and the two query families; lr, epochs and batch are our choices
# (the LaViPlan SFT settings: global batch 128 = 4 x 4 x 8 processes, lr 1e-5 -> 2e-5 for LoRA r=64).
# Image tokens: the converted 224x224 BEV image (render_bev's default size) is upscaled to 448x448 px = 256 image
# tokens, one per 4 m x 4 m of the 64 m view (model.processor min_pixels = max_pixels = 448 x 448; at its own
# size it would be 64 tokens of 8 m x 8 m). Our choice: the tiny advisor twin did not read a stop cause at 16 tokens
# and began to at 64.
# Check it first, in seconds and without loading weights: laviplan check --config configs/advice/qwen25vl_3b_sip.yaml --launch configs/accelerate/multi_gpu_ddp.yaml
name: qwen25vl_3b_sip
seed: 0
model:
  name_or_path: Qwen/Qwen2.5-VL-3B-Instruct
  dtype: bfloat16
  attn_implementation: sdpa
  gradient_checkpointing: true
  processor:               # the image-token budget (saved with the model in final/; DAG and eval reuse it)
    min_pixels: 200704     # 448 x 448: the 224x224 BEV image -> 448x448 px = 256 image tokens
    max_pixels: 200704
lora:
  enabled: true
  r: 64
  alpha: 16
  dropout: 0.05
data:
  builder: advice_sip
  annotations: data/navsim/navtrain_scenes.jsonl     # `laviplan data convert-navsim` output, with BEV images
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
    qa: data/navsim/qa_internvl3.jsonl
    scene_split: sip        # sha256(token) < sip_fraction 0.8; scenes marked val / test are never used
    rationale: [traffic_ahead, stop]
train:
  epochs: 1
  max_steps: -1   # train.epochs decides the length
  per_device_batch_size: 4
  gradient_accumulation_steps: 4
  lr: 2.0e-5
  weight_decay: 0.1
  warmup_ratio: 0.03
  lr_scheduler: cosine
  precision: auto
  logging_steps: 10
  save_steps: 500
  save_total_limit: 2
  report_to: [tensorboard]
  dataloader_num_workers: 4
sft:
  max_length: null
