# LaViPlan phase 2 (RFT = GRPO with verifiable rewards) on Llama-3.2-11B-Vision, from the phase-1 SFT output.
# NOT RUNNABLE with trl 1.20: `laviplan rft` refuses mllama before loading, with the reason. trl's own
# GRPOTrainer passes the processor's cross_attention_mask, aspect_ratio_ids and aspect_ratio_mask to its
# log-prob forward, which takes none of them (TypeError at the first step; tests/test_grpo_logprobs.py
# runs trl itself to show it). The paper's settings are kept here for a trl that can run it; SFT works.
# 8 GPUs:  accelerate launch --config_file configs/accelerate/deepspeed_zero3.yaml -m laviplan.cli rft --config configs/laviplan/llama32v_11b_rft.yaml
# 1 GPU:   laviplan rft --config configs/laviplan/llama32v_11b_rft.yaml train.gradient_accumulation_steps=32
# With vLLM (pip install vllm): add grpo.vllm.enabled=true (colocate), or start `trl vllm-serve --model <merged SFT folder>`
# on spare GPUs and add grpo.vllm.enabled=true grpo.vllm.mode=server grpo.vllm.server_base_url=http://<host>:8000.
#
# Paper settings (LaViPlan): max response 1024 tokens, batch 128, GRPO mini-batch 4, top-p 0.95,
# temperature 1.2, repetition penalty 1.2, R = R_format + R_planning, KL to the frozen SFT model.
# Read here as: 128 completions per optimiser step = per_device_batch_size 4 ("mini-batch 4") x
# gradient_accumulation_steps 4 x 8 processes; with group size 8 that is 16 prompts per step: one epoch over the
# 6:4 set of the RFT pool (at most the pool's ~623 prompts; `laviplan data roadwork-info` prints the count) is
# about 35 steps (68 for the 1,086 prompts of the pooled protocol).
# Not given by the paper (lost in the source text), chosen here:
#   grpo.beta 0.04              the KL coefficient of DeepSeekMath's GRPO (and trl's former default)
#   grpo.num_generations 8      the usual GRPO group size; 4 gives too little reward spread per group
#   train.lr 1.0e-6             GRPO-typical for a LoRA/full policy that starts from SFT (10x below SFT's 1e-5)
# Image tokens: a 1920x1080 ROADWork frame is 4 tiles of 560x560 = 6,404 vision tokens, which the text cross-attends
# to through one <|image|> token (model.processor.max_image_tiles 4, the model's maximum; 2 tiles: 3,202).
name: llama32v_11b_rft
seed: 0
model:
  # the newest complete run of llama32v_11b_sft.yaml (its latest link): an adapter folder is merged into
  # its base first (<run>/policy_init)
  name_or_path: outputs/sft/llama32v_11b_sft/latest/final
  dtype: bfloat16
  attn_implementation: sdpa
  gradient_checkpointing: true
  processor:               # the image budget (the SFT run's; check refuses another)
    max_image_tiles: 4     # a 1920x1080 ROADWork frame -> 4 tiles of 560x560 (6,404 vision tokens, cross-attended)
lora:
  # a new adapter on top of the (merged) SFT weights; the reference is the same net, adapter off
  enabled: true
  r: 64
  alpha: 16
  dropout: 0.05
data:
  builder: roadwork
  # The same files, protocol and sft_fraction as the SFT recipe: the RFT set is drawn from the RFT
  # pool only, so no prompt is an SFT row (rft refuses an overlap with the SFT model's
  # final/train_ids.json unless data.allow_overlap=true). The official val file is the held-out test.
  protocol: official
  annotations: data/roadwork/pathways/annotations/trajectories_train_equidistant.json
  val_annotations: data/roadwork/pathways/annotations/trajectories_val_equidistant.json
  images_root: data/roadwork/pathways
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
  epochs: 1
  max_steps: -1   # train.epochs decides the length
  per_device_batch_size: 4
  gradient_accumulation_steps: 4
  lr: 1.0e-6
  weight_decay: 0.1
  lr_scheduler: constant
  precision: auto
  logging_steps: 1
  save_steps: 10
  save_total_limit: 2
  report_to: [tensorboard]
grpo:
  num_generations: 8
  beta: 0.04
  loss_type: grpo
  scale_rewards: group
  temperature: 1.2
  top_p: 0.95
  repetition_penalty: 1.2
  max_completion_length: 1024
  steps_per_generation: null   # kept: trl's default (gradient_accumulation_steps), not the tiny twin's 4
  vllm:
    enabled: false
    mode: colocate
    gpu_memory_utilization: 0.3
