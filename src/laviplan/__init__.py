"""laviplan: post-training language-guided driving planners.

Two systems on shared machinery:

- LaViPlan: a VLM writes ``<think>...</think><answer>[[x, y] x 20]</answer>``; SFT, then GRPO
  with verifiable rewards (:mod:`laviplan.rewards`), evaluated on ROADWork (:mod:`laviplan.metrics`).
- Driving with Advice: a VLM advisor writes a motion primitive (:mod:`laviplan.actions`), and a
  diffusion trajectory head follows it, scored with a NAVSIM-style PDM score.

Importing ``laviplan``, ``laviplan.rewards``, ``laviplan.metrics`` or ``laviplan.actions`` never
imports torch or transformers.
"""

__version__ = "0.1.0"
