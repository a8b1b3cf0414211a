# laviplan demo's advice stage (laviplan.pipeline.advisor; laviplan reproduce's advisor jobs start
# from it, with configs/reproduce.yaml's advisor.setup over it): the shipped recipes with these
# overrides, in the CLI's dotted key names (as `laviplan sft --config configs/advice/tiny_sip.yaml
# train.epochs=2`). A value here differs from the recipe's; the recipe holds every other one.
recipes:
  sip: advice/tiny_sip.yaml             # the curriculum, SIP and the equal-budget control
  dag_bar: advice/tiny_dag.yaml         # DAG with the binary alignment reward
  dag_regex: advice/tiny_regex_dag.yaml # the paper's ablation: DAG with the partial regex reward
stage:
  model: {}               # TinyVLMConfig fields of the advisor's tiny model
  eval_split: test
  sip_same_steps: false   # also train the equal-budget control of DAG (the control section)
  control_lr: null        # the control's lr, chosen on dev scenes (null: DAG-BAR's lr)
  curriculum: false       # train the curriculum section before SIP
  # regexes of parameters frozen in SIP and in every stage after it (DAG and its control alike),
  # e.g. [visual]: keeps the tower the curriculum taught
  freeze: []
  # Train the curriculum to a criterion instead (null: its fixed train.max_steps): stop at the first
  # check at which a held-out slice of the SIP pool scores its stop answers under this mean NLL;
  # the curriculum's train.max_steps is then the cap. The held-out NLL tells a seed that reads from
  # a blind one (docs/notebook/2026-12-24_recipe_comments.md).
  curriculum_stop_loss: null
  curriculum_check_every: 100
  curriculum_holdout: 0.1       # the share of SIP-pool scenes the criterion's curriculum holds out
  curriculum_holdout_rows: 200  # at most this many of their rows are scored at each check
# Curriculum before SIP: optimiser steps of SIP-pool QA rows of these questions only, asked
# without the ego-status line, so the picture is the only source of the answer (stage.curriculum
# turns it on). The tiny twin does not learn to read synth-bev from the full SIP; this curriculum (at 64
# image tokens, then SIP with the tower frozen) makes it read. Too slow for the demo: off
# (docs/notebook/2026-12-24_recipe_comments.md).
curriculum:
  data.options.decision_rows: false
  data.options.qa_status: false
  data.options.qa_questions: [stop]
  train.epochs: 1
  train.save_steps: 100000
sip:
  train.save_steps: 100000
dag:                      # both DAG runs, from the same SIP model for the same steps
  train.lr: 3.0e-4
  train.save_steps: 100000
control:                  # SIP + the DAG-pool decision rows DAG-BAR visited, in its order, at DAG's steps (lr: stage.control_lr)
  data.options.scene_split: dag
  data.options.qa_rows: false
  train.epochs: 1
  train.lr_scheduler: constant
  train.warmup_ratio: 0.0
  train.logging_steps: 1
  train.save_steps: 100000
