"""``laviplan reproduce``: the seed papers' claims, measured over seeds with confidence intervals.

Three systems, each trained at tiny sizes for every seed on shared synthetic datasets:

- LaViPlan: RFT against "SFT + the same samples" (both from one SFT model, equal steps and
  samples), ADE % / FDE % on Easy and Hard test scenes;
- the advisor: DAG with the binary alignment reward (BAR) against DAG with the regex reward and
  against SIP alone, all-match;
- the planner: the GRPO-refined diffusion head against the reference refined for the same updates
  without the policy gradient, PDMS, with the advisor's advice.

Each claim is a paired bootstrap over test scenes within seeds (:mod:`laviplan.metrics.bootstrap`); a VLM claim counts
only the seeds whose SFT model passed the gate (:mod:`.gate`). See :mod:`.runner` for the files.
"""

from laviplan.reproduce.config import ReproduceConfig
from laviplan.reproduce.runner import run_reproduce

__all__ = ["ReproduceConfig", "run_reproduce"]
