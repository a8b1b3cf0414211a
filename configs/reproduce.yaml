# laviplan reproduce --config configs/reproduce.yaml   (make reproduce)
# The three claims, 3 seeds, at least 300 test scenes per system, on 2 CPU cores (2 jobs of one
# torch thread each). Seeds vary model init, data order and sampling; the datasets (data_seed) and
# so the SFT / RFT / test membership are the same for every seed.
seeds: [0, 1, 2]
data_seed: 0
jobs: 2
n_boot: 10000
bev_scenes: 3000          # synth-bev: 10 % test scenes -> 300 test scenes
bev_image_size: 112
laviplan:
  scenes: 2000            # synth-road: 400 val scenes (the test file); 1,600 train split 80/20 by id hash
  test_scenes: 300
  sample_prompts: 24      # val scenes after the first 300: does the SFT policy sample a better answer?
  setup:                  # overrides of the demo's miniature (laviplan.demo.laviplan.SETUP)
    sft_epochs: 6         # SFT pool of about 1,280 rows at batch 8
    rft_steps: 40
    rft_prompts_per_step: 2
    num_generations: 4
advisor:
  sample_prompts: 32      # test prompts: does the SIP policy ever sample the expert's primitive?
  setup:                  # overrides of laviplan.demo.advice.SETUP
    sip_epochs: 1
    sip_max_steps: 120    # batch 16: 1,920 rows of the SIP pool's QA and decision rows
    dag_steps: 24
    dag_prompts_per_step: 2
    num_generations: 8
planner:
  pretrain_steps: 600
  rft_steps: 100
gate:
  probe_rows: 64
  roll: 7
  support: 0.05
