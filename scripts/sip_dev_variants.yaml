# Curriculum / SIP variants for scripts/sweep_sip_dev.py: each is a set of dotted overrides, section by
# section (stage, curriculum, sip), of the reproduce recipe (configs/demo/advisor.yaml +
# configs/reproduce.yaml advisor.setup). `current` is the shipped recipe: the curriculum's stop rows
# (batch 16, lr 2e-3 cosine over its 1,200-step cap, stopped at held-out NLL 0.10), then SIP 600 steps
# of batch 16 over the SIP pool's decision rows, a rarer primitive's rows twice. Every variant
# starts from the seed's own tiny model and labels and is scored on synth-bev's val split, never test.
# Each variant below names every key in which it differs from the shipped recipe, so it still means
# what it meant when it was run (most were run against `sip900_mixed`, the recipe shipped before).
current: {}
# the recipe shipped until 2026-12-25: curriculum cap 2,400, then SIP 900 steps over the SIP pool's
# decision, traffic_ahead and stop rows (a third each)
sip900_mixed:
  curriculum: {train.max_steps: 2400}
  sip: {data.options.qa_rows: true, data.options.decision_balance: 0.0, data.options.decision_max_repeat: 8, train.max_steps: 900}
# the curriculum's cosine ends at 1,200 steps (the criterion still stops it earlier)
cap1200:
  curriculum: {train.max_steps: 1200}
  sip: {data.options.qa_rows: true, data.options.decision_balance: 0.0, data.options.decision_max_repeat: 8, train.max_steps: 900}
# + SIP on the decision rows only (its rationale keeps the traffic_ahead answer): 450 steps see 7,200
# decision rows, 1.5 x what sip900_mixed sees, at about half its tokens
cap1200_decisions_450:
  curriculum: {train.max_steps: 1200}
  sip: {data.options.qa_rows: false, data.options.decision_balance: 0.0, data.options.decision_max_repeat: 8, train.max_steps: 450}
# + SIP on the decision and stop rows (half each): 600 steps see as many decision rows as sip900_mixed
cap1200_stop_600:
  curriculum: {train.max_steps: 1200}
  sip: {data.options.qa_rows: true, data.options.qa_questions: [stop], data.options.decision_balance: 0.0, data.options.decision_max_repeat: 8, train.max_steps: 600}
# the twin's tower at 112 px, 14 px patches, no 2 x 2 merge: 64 image tokens from 64 patches instead of
# 256 (the 224 px upscale), the same pixels per token (the curriculum trains the tower: it costs less),
# with the cheaper curriculum and SIP above
merge1_cap1200_decisions_450:
  stage: {model: {spatial_merge_size: 1, image_min_pixels: 12544, image_max_pixels: 12544}}
  curriculum: {train.max_steps: 1200}
  sip: {data.options.qa_rows: false, data.options.decision_balance: 0.0, data.options.decision_max_repeat: 8, train.max_steps: 450}
# + the decision rows of rarer teacher primitives repeated round(sqrt(n_max / n_c)) times (lane changes
# about 3 x): the same 450 steps see the classes the gate's recall floor fails on more often
cap1200_decisions_450_bal05:
  curriculum: {train.max_steps: 1200}
  sip: {data.options.qa_rows: false, data.options.decision_balance: 0.5, data.options.decision_max_repeat: 8, train.max_steps: 450}
# the same with every primitive about as often as the most common (at most 8 copies of a row)
cap1200_decisions_450_bal1:
  curriculum: {train.max_steps: 1200}
  sip: {data.options.qa_rows: false, data.options.decision_balance: 1.0, data.options.decision_max_repeat: 8, train.max_steps: 450}
# a milder balance: every rarer primitive's decision rows at most twice (round((n_max / n_c) ** 0.25),
# capped at 2: lane changes 2 x, the four straight primitives once), so the common classes keep most
# of their share of the rows
cap1200_decisions_450_bal025:
  curriculum: {train.max_steps: 1200}
  sip: {data.options.qa_rows: false, data.options.decision_balance: 0.25, data.options.decision_max_repeat: 2, train.max_steps: 450}
# the milder balance with a third more SIP steps (600: 9,600 decision rows, 2 x what sip900_mixed sees):
# shipped since 2026-12-25, so the same as `current`
cap1200_decisions_600_bal025:
  curriculum: {train.max_steps: 1200}
  sip: {data.options.qa_rows: false, data.options.decision_balance: 0.25, data.options.decision_max_repeat: 2, train.max_steps: 600}
