# Driving with Advice, stage 2 (DAG: GRPO with the binary alignment reward), tiny twin of
# qwen25vl_3b_dag.yaml. After the SIP run (configs/advice/tiny_sip.yaml), run:
#   laviplan rft --config configs/advice/tiny_dag.yaml
# then: laviplan eval advice --scenes data/synth_bev/scenes.jsonl --model outputs/rft/tiny_dag/latest/final
name: tiny_dag
seed: 0
model:
  name_or_path: outputs/sft/tiny_sip/latest/final   # the newest complete run of tiny_sip.yaml
  dtype: float32
lora:
  enabled: false
data:
  builder: advice_dag
  annotations: data/synth_bev/scenes.jsonl
  split: all
  images_root: null      # null: image paths are relative to the scene file's folder
  val_annotations: null  # no held-out file: the scene_split option picks the pool
  options:
    scene_split: dag        # the DAG pool: train scenes the SIP model never saw (sha256(token) >= 0.8)
rewards:
  - {name: advice_format, weight: 1.0}       # <think>..</think><answer><D, S></answer>
  - {name: binary_alignment, weight: 1.0}    # BAR: 1 iff direction AND speed match the expert
monitor:
  well_formed: {name: advice_format}
grpo:
  num_generations: 8
  steps_per_generation: 4   # one generate call serves 4 optimiser steps (same prompts and completions per step): 1.28x faster per step on one CPU thread (scripts/bench_rft.py --settings 1,4)
  beta: 0.04
  loss_type: grpo
  scale_rewards: group
  temperature: 1.0
  top_p: 1.0
  repetition_penalty: 1.0
  max_completion_length: 48
train:
  max_steps: 30
  per_device_batch_size: 16        # completions: 2 prompts x 8 generations
  lr: 5.0e-4
  lr_scheduler: constant
  precision: fp32
  logging_steps: 1
  save_steps: 50
  save_total_limit: 1
