# laviplan demo's planner stage (laviplan.pipeline.planner; laviplan reproduce's planner jobs
# start from it): the shipped diffusion recipes with these overrides, in the CLI's dotted key
# names (as `laviplan diffusion pretrain --config configs/advice/tiny_dpretrain.yaml train.lr=2e-3`).
# A value here differs from the recipe's; the recipe holds every other one. Each run's
# train.eval_every and train.save_every follow its steps (laviplan.pipeline.planner._configs).
# The reasons of the GRPO values: the recipes' comments (docs/notebook/2026-12-24_recipe_comments.md).
recipes:
  pretrain: advice/tiny_dpretrain.yaml
  rft: advice/tiny_drft.yaml            # the Driving-with-Advice reward (alignment + collision + smoothness + PDMS)
  rft_pdms: advice/tiny_pdms_drft.yaml  # the PDM score alone, as ReCogDrive's DiffGRPO
pretrain:
  name: demo
  train.lr: 2.0e-3
  train.warmup_steps: 30
  train.save_every: 500
arms:                     # both GRPO arms and the control
  train.eval_scenes: 40
rft:
  name: demo_rft
rft_pdms:
  name: demo_rft_pdms
control:                  # the equal-budget control: the DwA arm's updates and BC draws, no policy-gradient (or KL) term
  name: demo_reference_same_steps
  train.policy_gradient: false
