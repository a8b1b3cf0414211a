# laviplan demo's LaViPlan stage (laviplan.pipeline.laviplan; laviplan reproduce's LaViPlan jobs
# start from it, with configs/reproduce.yaml's laviplan.setup over it): the shipped recipes with
# these overrides, in the CLI's dotted key names (as `laviplan sft --config
# configs/laviplan/tiny_sft.yaml train.epochs=16`). A value here differs from the recipe's; the
# recipe holds every other one. Sizes of the miniature: minutes on 2 free cores (the summary
# records the seconds); every number is in the summary.
recipes:
  sft: laviplan/tiny_sft.yaml
  rft: laviplan/tiny_rft.yaml
stage:
  scenes: 1000            # synth-road scenes, 20 % of them held out as the val (test) file
  width: 256
  height: 144
  model: {hidden_size: 64, num_layers: 2, num_heads: 4, num_kv_heads: 2, intermediate_size: 128,
          vision_hidden_size: 32, vision_layers: 1, vision_heads: 2, image_max_pixels: 28224}  # 224 x 126
  # curriculum: the questions section (short questions the image decides: the manoeuvre clause,
  # the path's end point; the roadwork_questions builder, same SFT pool) before the full SFT. Off:
  # it raised the parse rate, not the manoeuvre accuracy; more epochs did (docs/notebook/2026-12-24_recipe_comments.md)
  questions: false
  eval_samples: 96
  eval_max_new_tokens: 320
  rft_set_seed: null      # which RFT-pool rows fill the 6:4 RFT set; null: the run seed
sft:
  train.epochs: 16        # the image is read late, after many steps (docs/notebook/2026-12-20_laviplan_sft_epochs.md)
  train.max_steps: -1
  train.save_steps: 10000
  sft.lr_multipliers: {}  # regex over parameter names -> factor of train.lr (e.g. {visual: 10})
questions:                # with stage.questions: the short-questions SFT (its train.max_steps, when set, its steps)
  data.builder: roadwork_questions
  train.epochs: 1
same_samples:             # the same RFT prompts, for RFT's steps and samples, with their ground-truth completions
  train.epochs: 1
  train.lr_scheduler: constant
  train.warmup_ratio: 0.0
  sft.lr_multipliers: {}
rft:
  # One generate call serves 4 optimiser steps, each step still 2 prompts x 4 completions: faster per
  # step (scripts/bench_rft.py; docs/notebook/2026-12-21_cpu_benchmarks.md); the sampling policy then
  # lags the updated one by up to 3 steps (trl's importance ratio covers it).
  grpo.steps_per_generation: 4
  train.save_steps: 10000
