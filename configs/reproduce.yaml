# laviplan reproduce --config configs/reproduce.yaml   (make reproduce)
# The claims, 5 seeds, 300 test scenes per system, on 2 CPU cores (2 jobs of one torch thread each).
# Seeds vary model init, data order and sampling; the datasets and the RFT set (data_seed), and so
# the SFT / RFT / test / dev membership, are the same for every seed. Each claim's 95 % interval is
# about the training procedure: a crossed seed x scene t interval (seed variance and the shared
# test scenes); the gate runs on development scenes, disjoint from training and test.
# Why each size, measured: docs/notebook/ (the entries this file's comments name).
seeds: [5, 6, 7, 8, 9]     # the confirmatory run: seeds and data never used for a recipe choice
data_seed: 1              # datasets and the 6:4 RFT set's draw
dev_seeds: [0, 1, 2, 3, 4]  # every recipe value was chosen on the dev scenes of these seeds and dev_data_seed;
dev_data_seed: 0          # exploratory runs and the dev sweeps use them (laviplan reproduce seeds=[0,1,2,3,4] data_seed=0)
jobs: 2
n_boot: 10000
bev_scenes: 3000          # synth-bev: 10 % test scenes (300, the claims), 10 % val (300, the gate)
bev_image_size: 112
laviplan:
  scenes: 2200            # synth-road: the first 1,600 are the train split (80/20 by id hash); the val file is the
                          # last 600, exactly the 300 test + 300 dev scenes
  test_scenes: 300
  dev_scenes: 300         # the gate's scenes: the val file's scenes after the test scenes; 300, not 100, so the
                          # accuracy's lower bound sits close enough to it (2026-12-21_reproduce_laviplan_300_dev_scenes.md)
  sample_prompts: 24      # dev scenes: does the SFT policy sample a better answer?
  pct_cap: 100.0          # each scene's ADE % / FDE % capped here in every claim (set before the run; uncapped beside)
  setup:                  # overrides of configs/demo/laviplan.yaml (its sections, in its dotted key names)
    sft:
      train.epochs: 16    # the tiny SFT reads the manoeuvre late: more epochs, within the time budget
                          # (2026-12-20_laviplan_sft_epochs.md)
    rft:
      train.max_steps: 40
      train.per_device_batch_size: 8  # completions: 2 prompts x 4
      grpo.num_generations: 4
advisor:
  sample_prompts: 32      # test prompts: does the SIP policy ever sample the expert's primitive?
  dev_scenes: 300         # the gate's scenes: synth-bev's val split
  setup:                  # overrides of configs/demo/advisor.yaml (its sections, in its dotted key names)
    stage:
      model:              # 112-px scenes upscaled to 224 px: 64 image tokens, not 16, at which the twin never
        image_min_pixels: 50176   # read this picture (2026-12-20_reproduce_5_seeds.md)
        image_max_pixels: 50176
      curriculum: true
      curriculum_stop_loss: 0.10  # between the held-out NLL of seeds that read and of a blind one (2026-12-24_recipe_comments.md)
      freeze: [visual]    # SIP, DAG and its control keep the tower the curriculum taught (SIP collapses it)
      sip_same_steps: true  # the equal-budget control: SIP + 24 steps x 2 DAG-pool decision rows
      control_lr: 3.0e-5  # the control's own lr, chosen on dev like DAG's: at DAG's 3e-4 it fell below SIP by up to
                          # 23 points (2026-12-25_dag_control_lr.md)
    curriculum:
      train.max_steps: 1200  # text-free stop-question rows first (batch 16), at most this many steps (the cosine's
                          # length): the stage stops at the first check (every 100 steps) at which 200 stop rows of
                          # held-out SIP-pool scenes score a mean NLL under curriculum_stop_loss; a fixed count left
                          # a seed blind (2026-12-21_reproduce_advisor_curriculum_first_run.md)
      data.options.qa_questions: [stop]
    sip:
      train.epochs: 1
      train.max_steps: 600  # batch 16 on the SIP pool's decision rows only, a rarer primitive's rows twice: the one
      data.options.qa_rows: false  # recipe of 9 tried whose SIP model passes the gate in all 5 seeds, at 0.65 of the
      data.options.decision_balance: 0.25  # CPU time of the one before (2,400 / 900 steps with the QA rows)
      data.options.decision_max_repeat: 2  # (2026-12-25_advisor_sip_milder_balance.md)
    dag:
      train.max_steps: 24
      train.per_device_batch_size: 16  # completions: 2 prompts x 8
      grpo.num_generations: 8
planner:
  setup:                  # overrides of configs/demo/planner.yaml (its sections, in its dotted key names)
    pretrain:
      train.steps: 6000   # at most: pretraining stops at the val loss's plateau (patience 4 evaluations of 100 steps)
      train.lr_schedule: plateau  # lr 2e-3 held, halved at each of the first 3 val plateaus; the 4th stops it, so every
                          # reference stops at its plateau (2026-12-21_planner_plateau_references.md)
    arms:
      train.steps: 100    # per arm: the DwA head's fixed-scene reward rises within it; longer levels off
                          # (2026-12-22_diffusion_per_component_advantages.md)
gate:
  probe_rows: 64          # dev rows of the own-completion image probe
  roll: 7
  min_gap: 0.01           # nats/token: the own-completion NLL gap's 95 % lower bound must exceed it; above every
                          # placebo bound measured, below the sighted models' (2026-12-20_gate_minimum_effect.md)
  support: 0.05
  min_recall: 0.10
primary:                  # one primary claim per system, named before any run; Holm adjusts the family
  laviplan: laviplan.ade_hard
  advisor: advisor.bar_vs_sip_same_steps
  planner: planner.rft_vs_same_steps
