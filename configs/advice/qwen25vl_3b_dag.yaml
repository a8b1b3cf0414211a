# Driving with Advice, stage 2 (DAG): GRPO of the SIP advisor with the binary alignment reward.
# laviplan rft --config configs/advice/qwen25vl_3b_dag.yaml model.name_or_path=<sip run>/final   (one process)
# 8 GPUs:  accelerate launch --config_file configs/accelerate/multi_gpu_ddp.yaml -m laviplan.cli rft --config configs/advice/qwen25vl_3b_dag.yaml model.name_or_path=<sip run>/final
# The paper gives BAR (1 iff direction AND speed match the expert); group size, KL, lr and sampling
# are our choices, commented. Use configs/advice/tiny_regex_dag.yaml's reward list for the regex ablation.
name: qwen25vl_3b_dag
seed: 0
model:
  name_or_path: outputs/sft/qwen25vl_3b_sip/final   # the SIP output (merged or adapter folder)
  dtype: bfloat16
  attn_implementation: sdpa
  gradient_checkpointing: true
lora:
  enabled: true            # a new adapter on top of the SIP weights; the reference is the SIP model
  r: 64
  alpha: 16
data:
  builder: advice_dag
  annotations: data/navsim/navtrain_scenes.jsonl
  split: all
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
train:
  epochs: 1
  per_device_batch_size: 16    # completions (2 prompts x 8 generations) per device
  gradient_accumulation_steps: 4
  lr: 1.0e-6
  lr_scheduler: constant
  precision: auto
  logging_steps: 1
  save_steps: 200
  save_total_limit: 2
  report_to: [tensorboard]
