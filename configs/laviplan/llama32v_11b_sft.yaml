# LaViPlan phase 1 (SFT) on Llama-3.2-11B-Vision-Instruct, the paper's recipe
# (LoRA r=64, alpha=16, 1 epoch, lr 1e-5, weight decay 0.1, global batch 128).
# laviplan sft --config configs/laviplan/llama32v_11b_sft.yaml   (one process; 8 GPUs below)
# 8 GPUs, ZeRO-3:  accelerate launch --config_file configs/accelerate/deepspeed_zero3.yaml -m laviplan.cli sft --config configs/laviplan/llama32v_11b_sft.yaml
# Global batch 128 = per_device_batch_size 4 x gradient_accumulation_steps 4 x 8 processes.
# Image tokens: a 1920x1080 ROADWork frame is 4 tiles of 560x560 = 6,404 vision tokens, which the text cross-attends
# to through one <|image|> token (model.processor.max_image_tiles 4, the model's maximum; 2 tiles: 3,202).
# Check it first, in seconds and without loading weights: laviplan check --config configs/laviplan/llama32v_11b_sft.yaml --launch configs/accelerate/deepspeed_zero3.yaml
name: llama32v_11b_sft
seed: 0
model:
  name_or_path: meta-llama/Llama-3.2-11B-Vision-Instruct
  dtype: bfloat16
  attn_implementation: sdpa
  gradient_checkpointing: true
  processor:               # the image budget (saved with the model in final/; rft and eval reuse it)
    max_image_tiles: 4     # a 1920x1080 ROADWork frame -> 4 tiles of 560x560 (6,404 vision tokens, cross-attended)
lora:
  enabled: true
  r: 64
  alpha: 16
  dropout: 0.05
data:
  builder: roadwork
  # Held-out test = the official val file (2,313 samples, gps split). The official train file
  # (3,117) is split by a sha256 of each id: SFT pool = ids below sft_fraction 0.8 (about 2,494),
  # RFT pool = the rest (about 623); the same pools for every seed and RFT ratio.
  # The paper's protocol (train + val pooled, 4,344 / 1,086, NO held-out test): data.protocol=pooled.
  protocol: official
  annotations: data/roadwork/pathways/annotations/trajectories_train_equidistant.json
  val_annotations: data/roadwork/pathways/annotations/trajectories_val_equidistant.json
  images_root: data/roadwork/pathways
  split: sft
  options: {}   # the roadwork builder takes none
  prompt:   # laviplan.data.prompts.DEFAULT_INSTRUCTION, the paper recipes' instruction
    instruction: >-
      You are the planner of the ego vehicle. The front-camera image is {width} x {height} pixels
      (origin top-left, x to the right, y down). Predict the ego vehicle's future trajectory as
      {num_points} points [[x, y], ...] in these pixel coordinates, ordered from near to far.
      First reason about the scene inside <think></think>, then give only the points inside
      <answer></answer>.
train:
  epochs: 1
  max_steps: -1   # train.epochs decides the length
  per_device_batch_size: 4
  gradient_accumulation_steps: 4
  lr: 1.0e-5
  weight_decay: 0.1
  warmup_ratio: 0.03
  lr_scheduler: cosine
  precision: auto
  logging_steps: 5
  save_steps: 10
  save_total_limit: 2
  report_to: [tensorboard]
  dataloader_num_workers: 4
sft:
  max_length: null
