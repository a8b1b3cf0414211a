"""A held-out loss during SFT, and a stop on it: train until a criterion, not for a fixed count.

:class:`HeldOutLoss` is a ``transformers.TrainerCallback`` for ``run_sft(cfg, extra_callbacks=...)``.
Every ``every`` optimiser steps it scores ``rows`` (rows the run never trains on), teacher-forced
through the SFT collator, so exactly the trained tokens: the mean over rows of each row's mean
per-token completion NLL (:func:`laviplan.eval.image_use.completion_nll`). Each check is a line
of ``<run>/heldout.jsonl`` (``step``, ``heldout/loss``) and a log line. With ``stop_below`` the
run stops at the first check under it (the Trainer's own ``should_training_stop``: the final model
is saved as usual); ``stopped_at`` then holds the step.

Which rows are held out is the caller's business, and must keep selection apart from the gate and
the test: the advisor's curriculum holds out a slice of its own training pool.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any, Sequence

from transformers import TrainerCallback

__all__ = ["HeldOutLoss"]

logger = logging.getLogger(__name__)


class HeldOutLoss(TrainerCallback):
    """Mean completion NLL of ``rows`` every ``every`` steps; stop below ``stop_below`` (None: never)."""

    def __init__(self, rows: Sequence[dict[str, Any]], processor: Any, every: int,
                 stop_below: float | None = None, batch_size: int = 16):
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        if not rows:
            raise ValueError("HeldOutLoss needs at least one held-out row")
        self.rows, self.processor, self.every = list(rows), processor, int(every)
        self.stop_below, self.batch_size = stop_below, batch_size
        self.history: list[dict[str, float]] = []
        self.stopped_at: int | None = None
        self._images: list[list[Any]] | None = None

    def loss(self, model: Any) -> float:
        """The held-out loss of ``model`` now (eval mode for the forward, then back)."""
        from PIL import Image

        from laviplan.eval.image_use import completion_nll

        if self._images is None:
            self._images = [[Image.open(p).convert("RGB") for p in r["images"]] for r in self.rows]
        model = getattr(model, "module", model)
        was = model.training
        model.eval()
        try:
            _, _, whole = completion_nll(model, self.processor, self.rows, self._images, batch_size=self.batch_size)
        finally:
            model.train(was)
        return float(sum(whole) / len(whole))

    def on_step_end(self, args, state, control, model=None, **kwargs):
        if model is None or state.global_step % self.every:
            return control
        value = self.loss(model)
        rec = {"step": int(state.global_step), "heldout/loss": round(value, 6)}
        self.history.append(rec)
        if state.is_world_process_zero:
            with open(Path(args.output_dir) / "heldout.jsonl", "a", encoding="utf-8") as f:
                f.write(json.dumps(rec) + "\n")
        logger.info("step %d: held-out loss %.4f on %d rows%s", state.global_step, value, len(self.rows),
                    f" (stop below {self.stop_below})" if self.stop_below is not None else "")
        if self.stop_below is not None and value < self.stop_below:
            self.stopped_at = int(state.global_step)
            control.should_training_stop = True
            logger.info("held-out loss %.4f < %s: training stops at step %d", value, self.stop_below, state.global_step)
        return control
