# DAG-BAR variants for scripts/sweep_dag_dev.py: each is a set of dotted overrides of the
# reproduce recipe's dag section (configs/advice/tiny_dag.yaml + configs/demo/advisor.yaml `dag`
# + configs/reproduce.yaml `advisor.setup.dag`). `current` is the shipped recipe: lr 3e-4
# constant, KL beta 0.04, group size 8, 24 steps of 2 prompts. Every variant starts from the same
# per-seed SIP model and is scored on synth-bev's val split (development scenes), never test.
current: {}
lr_1e-4: {train.lr: 1.0e-4}
lr_3e-5: {train.lr: 3.0e-5}
lr_3e-4_warmup_cosine: {train.lr: 3.0e-4, train.lr_scheduler: cosine, train.warmup_ratio: 0.1}
lr_1e-4_warmup_cosine: {train.lr: 1.0e-4, train.lr_scheduler: cosine, train.warmup_ratio: 0.1}
beta_0.2: {grpo.beta: 0.2}
lr_1e-4_48_steps: {train.lr: 1.0e-4, train.max_steps: 48}
# The RL budget a 90-minute `make reproduce` should have room for (4 x 24 steps), then at that budget:
# GDPO (each reward, format and BAR, normalised within its group before the weighted sum) and group
# size 4 at the same 16 completions per step (4 prompts x 4). Compared with steps96, not current.
steps96: {train.max_steps: 96}
steps96_gdpo: {train.max_steps: 96, grpo.multi_objective_aggregation: normalize_then_sum}
steps96_group4: {train.max_steps: 96, grpo.num_generations: 4}
# GDPO at 96 steps fell 3.0 points below SIP in seed 4 (the only seed it fell in): the same with the
# KL to the SIP model 5 x stronger, and with a third of the lr (steps that move the policy less)
steps96_gdpo_beta0.2: {train.max_steps: 96, grpo.multi_objective_aggregation: normalize_then_sum, grpo.beta: 0.2}
steps96_gdpo_lr1e-4: {train.max_steps: 96, grpo.multi_objective_aggregation: normalize_then_sum, train.lr: 1.0e-4}
