# PDMS-reward head variants for scripts/sweep_planner_dev.py: each is a set of dotted overrides of
# the reproduce planner's rft_pdms section (configs/advice/tiny_pdms_drft.yaml + configs/demo/planner.yaml
# + configs/reproduce.yaml planner.setup). `current` is the shipped arm: the PDM score alone, one
# normalisation of the total in each group of 8 chains, BC weight 3 on its own 32 scenes, 100 steps.
# Every variant starts from the seed's reference head and is scored on synth-bev's val split, never test.
current: {}
# DiffusionDriveV2's advantages: the group advantage kept only where positive and at least the
# scene's logged trajectory's PDMS, -1 for a chain at fault in a collision or off the drivable area
truncated: {train.advantages: truncated}
# + its per-scene BC weight: BC on the step's own scenes, 1 where no chain beat the log, 0.1 where one did
truncated_bc_weight: {train.advantages: truncated, train.bc_weight_beaten: 0.1}
# group filtering: the policy-gradient loss averaged over the groups whose PDMS varies (DAPO)
drop_constant_groups: {train.drop_constant_groups: true}
