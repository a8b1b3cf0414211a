# Driving with Advice, stage 2 (DAG): GRPO of the SIP advisor with the binary alignment reward.
# laviplan rft --config configs/advice/qwen25vl_3b_dag.yaml   (one process)
# 8 GPUs:  accelerate launch --config_file configs/accelerate/multi_gpu_ddp.yaml -m laviplan.cli rft --config configs/advice/qwen25vl_3b_dag.yaml
# The paper gives BAR (1 iff direction AND speed match the expert); group size, KL, lr and sampling
# are our choices, commented. Use configs/advice/tiny_regex_dag.yaml's reward list for the regex ablation.
# Image tokens: the converted 224x224 BEV image (render_bev's default size) is upscaled to 448x448 px = 256 image
# tokens, one per 4 m x 4 m of the 64 m view (model.processor min_pixels = max_pixels = 448 x 448; at its own
# size it would be 64 tokens of 8 m x 8 m). Our choice: the tiny advisor twin did not read a stop cause at 16 tokens
# and began to at 64.
# Check it first, in seconds and without loading weights: laviplan check --config configs/advice/qwen25vl_3b_dag.yaml --launch configs/accelerate/multi_gpu_ddp.yaml
name: qwen25vl_3b_dag
seed: 0
model:
  name_or_path: outputs/sft/qwen25vl_3b_sip/latest/final   # the newest complete SIP run (merged or adapter folder)
  dtype: bfloat16
  attn_implementation: sdpa
  gradient_checkpointing: true
  processor:               # the image-token budget (the SIP run's; check refuses another)
    min_pixels: 200704     # 448 x 448: the 224x224 BEV image -> 448x448 px = 256 image tokens
    max_pixels: 200704
lora:
  enabled: true            # a new adapter on top of the SIP weights; the reference is the SIP model
  r: 64
  alpha: 16
data:
  builder: advice_dag
  annotations: data/navsim/navtrain_scenes.jsonl
  split: all
  images_root: null      # null: image paths are relative to the scene file's folder
  val_annotations: null  # no held-out file: the scene_split option picks the pool
  options:
    scene_split: dag        # the other 20 %: scenes the SIP model never saw (rft checks its train_ids.json)
rewards:
  - {name: advice_format, weight: 1.0}
  - {name: binary_alignment, weight: 1.0}
monitor:
  well_formed: {name: advice_format}
grpo:
  num_generations: 8       # choice: G = 8 as in ReCogDrive's GRPO
  beta: 0.04               # choice: trl's classic KL coefficient
  loss_type: grpo
  scale_rewards: group
  temperature: 1.0
  top_p: 0.95
  repetition_penalty: 1.0
  max_completion_length: 256   # the rationale is short; the answer is one primitive
  steps_per_generation: null   # kept: trl's default (gradient_accumulation_steps), not the tiny twin's 4
train:
  epochs: 1
  max_steps: -1   # train.epochs decides the length
  per_device_batch_size: 16    # completions (2 prompts x 8 generations) per device
  gradient_accumulation_steps: 4
  lr: 1.0e-6
  lr_scheduler: constant
  precision: auto
  logging_steps: 1
  save_steps: 200
  save_total_limit: 2
  report_to: [tensorboard]
