# laviplan demo's one synth-bev scene set (laviplan.pipeline.reuse.shared_scenes): the advice stage
# trains on its train split, the planner stage on its train split, the joint table reports its test split.
# LAVIPLAN_DEMO_SCENES=N sets n.
stage:
  n: 400
  image_size: 112
