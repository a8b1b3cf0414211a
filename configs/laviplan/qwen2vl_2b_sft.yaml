# LaViPlan phase 1 (SFT) on Qwen2-VL-2B-Instruct, the paper's recipe
# (LoRA r=64, alpha=16, 1 epoch, lr 1e-5, weight decay 0.1, global batch 128).
# 8 GPUs:  accelerate launch --config_file configs/accelerate/multi_gpu_ddp.yaml -m laviplan.cli sft --config configs/laviplan/qwen2vl_2b_sft.yaml
# 1 GPU:   laviplan sft --config configs/laviplan/qwen2vl_2b_sft.yaml train.gradient_accumulation_steps=32
# Global batch 128 = per_device_batch_size 4 x gradient_accumulation_steps 4 x 8 processes.
# Image tokens: a 1920x1080 ROADWork frame is resized to 1316x728 px = 1,222 image tokens (model.processor.max_pixels
# 1,003,520; the hub folder's own max_pixels of 12,845,056 keeps it at 1932x1092 = 2,691 tokens).
# Check it first, in seconds and without loading weights: laviplan check --config configs/laviplan/qwen2vl_2b_sft.yaml --launch configs/accelerate/multi_gpu_ddp.yaml
name: qwen2vl_2b_sft
seed: 0
model:
  name_or_path: Qwen/Qwen2-VL-2B-Instruct
  dtype: bfloat16
  attn_implementation: sdpa
  gradient_checkpointing: true
  processor:               # the image-token budget (saved with the model in final/; rft and eval reuse it)
    max_pixels: 1003520    # 1280 x 28 x 28: a 1920x1080 ROADWork frame -> 1316x728 px = 1,222 image tokens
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
  prompt:
    answer_frame: original
    instruction: >-   # laviplan.data.prompts.DEFAULT_INSTRUCTION, the paper recipes' instruction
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
  max_length: null   # never truncate: image tokens must survive
