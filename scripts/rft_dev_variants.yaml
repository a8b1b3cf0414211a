# LaViPlan RFT (GRPO) variants for scripts/sweep_rft_dev.py: each is a set of dotted overrides of the
# reproduce LaViPlan stage's rft section (configs/laviplan/tiny_rft.yaml + configs/demo/laviplan.yaml `rft`
# + configs/reproduce.yaml `laviplan.setup.rft`). `current` is the shipped RFT: 40 steps x 2 prompts x 4
# completions (train.per_device_batch_size 8 completions per step), lr 1e-4 constant, KL beta 0.04, one
# generate call per 4 steps, format + planning rewards summed before one normalisation within each group.
# Every variant starts from the seed's SFT model (one per seed, shared), gets its own equal-budget control
# (SFT + the same prompts it visited, in its order, for its steps at its lr) and is scored on synth-road's
# dev scenes (the val file's scenes after the test scenes), never a test scene.
current: {}
# 4x the steps (160 x 2 prompts = 320 prompt visits), the RL budget a 90-minute `make reproduce` should
# have room for: does the reward's rise over 40 steps carry on into dev ADE %?
steps160: {train.max_steps: 160}
# + GDPO: each reward normalised within its group first, then summed weighted, so the format reward
# (constant once every completion is well formed) cannot mask the planning reward's spread
steps160_gdpo: {train.max_steps: 160, grpo.multi_objective_aggregation: normalize_then_sum}
# + group size 8 at the same 8 completions per step (1 prompt x 8; per_device_batch_size stays the shipped
# 8): fewer groups without reward spread (frac_reward_zero_std) at the same generation cost, half the
# prompt visits (160). The generation batch, 8 x 4 steps per generation = 32 completions, holds 4 whole
# groups of 8, which RFTConfig's check, the preflight and trl all require.
steps160_group8: {train.max_steps: 160, grpo.num_generations: 8, train.per_device_batch_size: 8}
