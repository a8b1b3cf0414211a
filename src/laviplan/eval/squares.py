"""The vision-path check: does a model trained on the square task (:mod:`laviplan.data.squares`)
answer from its image, *what* (colour) and *where* (quadrant)?

:func:`run_square_check` trains through ``laviplan sft`` itself (:func:`laviplan.train.sft.run_sft`,
the recipe ``configs/laviplan/tiny_squares_sft.yaml``), measures the greedy held-out accuracy every
``every`` optimiser steps (:class:`AccuracyCallback`), and at the end the accuracy with the true
images and with the held-out images shuffled among the rows. A model that reads its image scores
high with the true images and chance (25 %) with shuffled ones.

>>> steps_to([(25, 0.3), (50, 0.92), (75, 0.88), (100, 0.95)], 0.9)
50
>>> steps_to([(25, 0.3)], 0.9) is None
True
"""

from __future__ import annotations

import logging
import time
from typing import Any, Sequence

import numpy as np
from transformers import TrainerCallback

logger = logging.getLogger(__name__)

__all__ = ["answer_accuracy", "AccuracyCallback", "steps_to", "run_square_check"]


def answer_accuracy(model, processor, rows: Sequence[dict[str, Any]], images: Sequence[list[Any]] | None = None,
                    batch_size: int = 32, max_new_tokens: int = 8) -> float:
    """Share of ``rows`` whose greedy completion is exactly their ``answer`` column. ``images[i]``
    replaces row ``i``'s images when given (e.g. shuffled)."""
    from laviplan.eval.generate import GenerationConfig, generate_completions

    if images is not None:
        rows = [dict(r, images=im) for r, im in zip(rows, images)]
    was_training = model.training
    model.eval()
    try:
        out = generate_completions(model, processor, rows, GenerationConfig(batch_size=batch_size,
                                                                            max_new_tokens=max_new_tokens),
                                   progress=False)
    finally:
        model.train(was_training)
    return sum(c == r["answer"] for c, r in zip(out, rows)) / len(rows)


def steps_to(history: Sequence[tuple[int, float]], threshold: float) -> int | None:
    """The first step whose accuracy reaches ``threshold`` (None: never)."""
    return next((step for step, acc in history if acc >= threshold), None)


class AccuracyCallback(TrainerCallback):
    """Every ``every`` optimiser steps and at the last, the greedy accuracy of the live model on
    held-out ``rows``; ``history`` holds ``(step, accuracy)``."""

    def __init__(self, rows: Sequence[dict[str, Any]], processor, every: int = 25, batch_size: int = 32):
        self.rows, self.processor, self.every, self.batch_size = list(rows), processor, every, batch_size
        self.history: list[tuple[int, float]] = []

    def on_step_end(self, args, state, control, model=None, **kwargs):
        if state.global_step % self.every == 0 or state.global_step == state.max_steps:
            acc = answer_accuracy(model, self.processor, self.rows, batch_size=self.batch_size)
            self.history.append((state.global_step, round(acc, 4)))
            logger.info("step %d: held-out accuracy %.3f", state.global_step, acc)


def run_square_check(cfg, every: int = 25, n_test: int = 128, threshold: float = 0.9) -> dict[str, Any]:
    """Train ``cfg`` (an :class:`~laviplan.train.sft_config.SFTRunConfig` whose ``data.builder`` is
    ``squares``) through ``laviplan sft`` and measure it on ``n_test`` held-out rows, also every
    ``every`` steps during training (0: only at the end).

    Returns ``{"task", "history": [(step, accuracy)], "steps_to_threshold", "accuracy",
    "accuracy_shuffled", "seconds", "cpu_seconds", "run_dir"}``.
    """
    from laviplan.config import ConfigError
    from laviplan.data.squares import square_rows
    from laviplan.eval.generate import load_for_generation
    from laviplan.models.vlm import load_processor
    from laviplan.train.sft import run_sft

    if cfg.data.builder != "squares":
        raise ConfigError(f"data.builder: the square check trains the 'squares' builder, not {cfg.data.builder!r}")
    test_data = cfg.data.model_copy(update={"options": {**cfg.data.options, "part": "test", "n": n_test}})
    seed = cfg.seed if cfg.data.seed is None else cfg.data.seed
    test = square_rows(test_data, seed, with_completion=False)
    callbacks = [AccuracyCallback(test, load_processor(cfg.model.name_or_path), every=every)] if every > 0 else []
    t0, c0 = time.perf_counter(), time.process_time()
    run_dir = run_sft(cfg, extra_callbacks=callbacks)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    model, processor = load_for_generation(str(run_dir / "final"), device="cpu")
    accuracy = answer_accuracy(model, processor, test)
    history = callbacks[0].history if callbacks else [(int(cfg.train.max_steps), round(accuracy, 4))]
    order = np.random.default_rng(seed).permutation(len(test))
    return {
        "task": test_data.options.get("task", "quadrant"),
        "history": history,
        "steps_to_threshold": steps_to(history, threshold),
        "accuracy": accuracy,
        "accuracy_shuffled": answer_accuracy(model, processor, test, [test[int(j)]["images"] for j in order]),
        "seconds": round(seconds, 1),
        "cpu_seconds": round(cpu, 1),
        "run_dir": str(run_dir),
    }
