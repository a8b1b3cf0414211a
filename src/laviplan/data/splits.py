"""LaViPlan's SFT/RFT partition of ROADWork, and the official gps split as the alternative.

The paper pools the official train and val files (5,430 samples), sorts them by the variance of
the path's x-coordinates and gives 80 % to SFT and 20 % to RFT, with an RFT easy:hard ratio of
6:4 (its best ablation). :func:`laviplan_split` does that:

1. every sample is Easy or Hard (``std(x / W) > hard_threshold``, see :mod:`laviplan.metrics`);
2. the RFT size is ``round(n * (1 - sft_fraction))``; it takes ``easy:hard`` in the given ratio,
   capped by what each class has (the other class fills the gap, with a warning);
3. within each class, samples are sorted by ``std(x / W)`` and the RFT ones are picked at evenly
   spaced ranks (with a seeded offset), so RFT spans each class's whole range of curvature;
4. everything else is SFT. Both lists keep the input order.

Pooling ignores the official gps split (no two images within 100 m across train and val), so
near-duplicate frames can fall on both sides. :func:`split_roadwork` with ``split="official"``
keeps the official val file out and partitions only the train file.

>>> import numpy as np
>>> from pathlib import Path
>>> from laviplan.data.roadwork import RoadworkSample
>>> def s(i, dx): return RoadworkSample(str(i), Path("x.jpg"), 100, 100,
...                                     np.array([[50.0, 99.0], [50.0 + dx, 50.0]]))
>>> pool = [s(i, 0.0) for i in range(6)] + [s(10 + i, 30.0) for i in range(4)]
>>> parts = laviplan_split(pool, sft_fraction=0.5, rft_easy_hard=(3, 2))
>>> [len(parts["sft"]), len(parts["rft"])], sum(x.is_hard() for x in parts["rft"])
([5, 5], 2)
"""

from __future__ import annotations

import logging
from typing import Sequence

import numpy as np

from laviplan.config import ConfigError
from laviplan.data.roadwork import RoadworkDataConfig, RoadworkSample, load_roadwork
from laviplan.metrics import HARD_THRESHOLD

__all__ = ["laviplan_split", "split_roadwork", "split_counts"]

logger = logging.getLogger(__name__)


def _pick_evenly(order: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """``k`` entries of ``order`` at evenly spaced ranks, with a random offset inside a stride."""
    n = len(order)
    if k <= 0:
        return order[:0]
    if k >= n:
        return order
    stride = n / k
    ranks = np.floor(np.arange(k) * stride + rng.uniform(0, stride)).astype(int)
    return order[np.minimum(ranks, n - 1)]


def laviplan_split(
    samples: Sequence[RoadworkSample],
    sft_fraction: float = 0.8,
    rft_easy_hard: tuple[int, int] = (6, 4),
    seed: int = 0,
    hard_threshold: float = HARD_THRESHOLD,
) -> dict[str, list[RoadworkSample]]:
    """The paper's partition: ``{"sft": [...], "rft": [...]}`` (see the module docstring)."""
    if not 0 < sft_fraction < 1:
        raise ConfigError(f"sft_fraction must be in (0, 1), got {sft_fraction}")
    e_w, h_w = rft_easy_hard
    if e_w < 0 or h_w < 0 or e_w + h_w == 0:
        raise ConfigError(
            f"rft_easy_hard must be two non-negative numbers, not both 0: {rft_easy_hard}"
        )
    samples = list(samples)
    n = len(samples)
    if n < 2:
        raise ConfigError(f"need at least 2 samples to split, got {n}")
    stds = np.array([s.lateral_std for s in samples])
    hard = stds > hard_threshold
    easy_idx = np.flatnonzero(~hard)
    hard_idx = np.flatnonzero(hard)
    n_rft = min(max(int(round(n * (1 - sft_fraction))), 1), n - 1)
    want_hard = int(round(n_rft * h_w / (e_w + h_w)))
    n_hard = min(want_hard, len(hard_idx))
    n_easy = min(n_rft - n_hard, len(easy_idx))
    n_hard = min(n_rft - n_easy, len(hard_idx))  # easy ran short: fill with hard
    if (n_easy, n_hard) != (n_rft - want_hard, want_hard):
        logger.warning(
            "RFT easy:hard %d:%d requested %d:%d (the pool has %d easy, %d hard)",
            n_easy,
            n_hard,
            n_rft - want_hard,
            want_hard,
            len(easy_idx),
            len(hard_idx),
        )
    rng = np.random.default_rng(seed)
    by_std = lambda idx: idx[np.argsort(stds[idx], kind="stable")]  # noqa: E731
    rft = set(_pick_evenly(by_std(easy_idx), n_easy, rng).tolist())
    rft |= set(_pick_evenly(by_std(hard_idx), n_hard, rng).tolist())
    return {
        "sft": [s for i, s in enumerate(samples) if i not in rft],
        "rft": [s for i, s in enumerate(samples) if i in rft],
    }


def split_roadwork(cfg: RoadworkDataConfig) -> dict[str, list[RoadworkSample]]:
    """Load and split ROADWork as ``cfg`` says: ``{"sft", "rft", "val"}``.

    ``split="laviplan"``: every file (``annotations`` plus ``val_annotations`` if given) is
    pooled and partitioned by :func:`laviplan_split`; ``val`` is empty, as in the paper (evaluate
    on RFT, or use the official split for a leak-free number). ``split="official"``:
    ``annotations`` (the official train file) is partitioned, ``val_annotations`` is held out.
    """
    files = cfg.annotation_files()
    read = lambda fs: load_roadwork(  # noqa: E731
        fs,
        images_root=cfg.images_root,
        num_points=cfg.num_points,
        on_bad_record=cfg.on_bad_record,
        scene_annotations=cfg.scene_annotations,
    )
    if cfg.split == "official":
        if cfg.val_annotations is None:
            raise ConfigError("split=official needs data.val_annotations (the official val file)")
        pool, val = read(files), read([cfg.val_annotations])
    else:
        pool = read(files + ([cfg.val_annotations] if cfg.val_annotations else []))
        val = []
    parts = laviplan_split(pool, cfg.sft_fraction, cfg.rft_easy_hard, cfg.seed, cfg.hard_threshold)
    parts["val"] = val
    return parts


def split_counts(
    parts: dict[str, list[RoadworkSample]], hard_threshold: float = HARD_THRESHOLD
) -> dict[str, dict[str, int]]:
    """``{split: {"n", "easy", "hard"}}`` for logs and data cards."""
    out = {}
    for name, items in parts.items():
        hard = sum(s.is_hard(hard_threshold) for s in items)
        out[name] = {"n": len(items), "easy": len(items) - hard, "hard": hard}
    return out
