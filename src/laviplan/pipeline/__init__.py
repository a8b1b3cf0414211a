"""The systems' stages: each a function from a resolved stage config, an out folder and a seed
(plus its inputs) to its results block. ``laviplan demo`` (:mod:`laviplan.demo`) and
``laviplan reproduce`` (:mod:`laviplan.reproduce`) both run them.

- :mod:`laviplan.pipeline.laviplan`: LaViPlan on synth-road (SFT, RFT and the same-samples control);
- :mod:`laviplan.pipeline.advisor`: the motion advisor of Driving with Advice (SIP, DAG, the control);
- :mod:`laviplan.pipeline.planner`: the diffusion planner head and the joint advisor -> planner table;
- :mod:`laviplan.pipeline.clock` (CPU seconds per named stage), :mod:`laviplan.pipeline.reuse`
  (stamps: what a re-run may reuse; the shared synth-bev scenes), :mod:`laviplan.pipeline.record`
  (what made a result).
"""
