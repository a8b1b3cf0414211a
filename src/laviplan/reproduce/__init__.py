"""``laviplan reproduce``: the seed papers' claims, measured over seeds with confidence intervals.

Three systems, each trained at tiny sizes for every seed on shared synthetic datasets:

- LaViPlan: RFT against "SFT + the same samples" (both from one SFT model, equal steps and
  samples), ADE % / FDE % on Easy and Hard test scenes;
- the advisor: DAG with the binary alignment reward (BAR) against DAG with the regex reward,
  against SIP trained on the same DAG-pool decision rows for the same steps, and against SIP
  alone, all-match;
- the planner: the GRPO-refined diffusion head against the reference refined for the same updates
  without the policy gradient, PDMS, with the advisor's advice.

Each claim is about the training procedure: a crossed seed x scene interval with guards
(:func:`laviplan.metrics.inference.procedure_claim`), each seed's scene bootstrap beside it
(:mod:`laviplan.metrics.bootstrap`); a VLM claim counts only the seeds whose SFT model passed the
gate on development scenes (:mod:`.gate`). See :mod:`.report` for the claims and :mod:`.runner`
for the files.
"""

from laviplan.reproduce.config import ReproduceConfig
from laviplan.reproduce.runner import run_reproduce

__all__ = ["ReproduceConfig", "run_reproduce"]
