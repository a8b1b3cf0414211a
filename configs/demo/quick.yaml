# LAVIPLAN_DEMO_QUICK=1 (set by the test suite): every demo stage in seconds. Each section
# overrides its stage's configs/demo/<stage>.yaml, section by section, key by key.
scenes:
  stage: {n: 60, image_size: 56}
planner:
  pretrain:
    train.steps: 20
  arms:
    train.steps: 3
advisor:
  stage:
    curriculum: true
    freeze: [visual]
    curriculum_stop_loss: 1000.0
    curriculum_check_every: 2
    curriculum_holdout: 0.3
    curriculum_holdout_rows: 4
  curriculum:
    train.max_steps: 6
  sip:
    train.epochs: 1
  dag:
    train.max_steps: 2
    train.per_device_batch_size: 8   # completions: 2 prompts x 4
    grpo.num_generations: 4
    grpo.steps_per_generation: 1
laviplan:
  stage:
    scenes: 60
    questions: true
    eval_samples: 8
  questions:
    train.max_steps: 2
  sft:
    train.epochs: 1
  rft:
    train.max_steps: 2
    grpo.max_completion_length: 48
    grpo.steps_per_generation: 1
