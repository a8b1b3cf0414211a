"""Splits that cannot leak: SFT / RFT / test membership from a stable hash of each sample's id.

The rule (one for every run, seed and easy:hard ratio):

1. ``split_unit(key)`` = the first 8 bytes of ``sha256(key.encode("utf-8"))``, read as a big-endian
   unsigned integer, divided by ``2**64``: a number in ``[0, 1)`` that depends on the key alone
   (never Python's salted ``hash``, never the seed, the ratio, the file order or the other keys);
   the key is :func:`drive_key`: on real ROADWork the drive (all frames whose image names agree up
   to ``<city>_<seq>``, so the frames of one snippet are hashed together), else the sample's id;
2. a sample is in the **SFT pool** iff ``split_unit(drive_key) < sft_fraction`` (default 0.8),
   otherwise in the **RFT pool**: the frames of one drive always share a pool;
3. the **RFT set** of an ``easy:hard`` ratio is drawn from the RFT pool only: the largest subset of
   the pool with exactly that ratio (``round(n * hard / (easy + hard))`` Hard samples). The class
   that runs out is used whole; within the other class the rows are picked at evenly spaced ranks
   of ``std(x / W)`` with an offset drawn from ``default_rng(seed)``, so the seed chooses *which*
   RFT-pool rows fill a ratio and never moves a row between pools;
4. the **test set** is a different file (ROADWork's official val file, gps split): it is never
   hashed into either pool.

So the SFT set is the same for every seed and every ratio, every RFT set is a subset of the RFT
pool, no drive has frames in both pools, and adding, removing or reordering samples never moves
another sample. ``laviplan sft``
records the ids it trained on (``final/train_ids.json``) and ``laviplan rft`` refuses prompts that
overlap them (:mod:`laviplan.train.provenance`).

Two protocols (``data.protocol``), both with the rule above:

* ``official`` (default): the official train file(s) are hashed into the SFT / RFT pools, the
  official val file (``val_annotations``) is the held-out test set;
* ``pooled``: the paper's protocol. Train and val are pooled and hashed 80/20 into SFT / RFT;
  there is **no held-out test set** (the paper evaluates on its RFT split). The drive key keeps
  a snippet's frames in one pool; pooling still ignores the gps split (nearby drives of the two
  official files can fall into different pools).

Before this rule the RFT rows were picked with ``default_rng(seed)`` over the whole pool and SFT was
everything else, so the partition moved with the seed and the ratio. Measured on synth-road
(``--n 2000 --seed 0``, the 1,600-scene train file) with one 6:4 / seed-0 SFT model: of the 320 RFT
prompts of the 10:0 and 0:10 ablations, 256 and 240 were rows that model trained on; at 6:4 with
seeds 1 and 2, 248 and 208. With this rule: 0 for every ratio and seed.

>>> import numpy as np
>>> from pathlib import Path
>>> from laviplan.data.roadwork import RoadworkSample
>>> def s(i, dx): return RoadworkSample(f"s{i}", Path("x.jpg"), 100, 100,
...                                     np.array([[50.0, 99.0], [50.0 + dx, 50.0]]))
>>> pool = [s(i, 0.0) for i in range(60)] + [s(100 + i, 30.0) for i in range(40)]
>>> a = laviplan_split(pool, rft_easy_hard=(6, 4), seed=0)
>>> b = laviplan_split(pool, rft_easy_hard=(0, 10), seed=7)
>>> [x.id for x in a["sft"]] == [x.id for x in b["sft"]]
True
>>> {x.id for x in a["rft"] + b["rft"]} <= {x.id for x in a["rft_pool"]}
True
>>> round(split_unit("s0"), 6)
0.922255
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from laviplan.config import ConfigError
from laviplan.data.roadwork import RoadworkDataConfig, RoadworkSample, load_roadwork, read_json_file
from laviplan.metrics import HARD_THRESHOLD

__all__ = [
    "split_unit",
    "drive_key",
    "pool_of",
    "partition_ids",
    "ratio_counts",
    "laviplan_split",
    "split_roadwork",
    "split_counts",
    "read_record_ids",
    "check_disjoint",
    "PAPER_RATIOS",
]

logger = logging.getLogger(__name__)

#: The paper's RFT easy:hard ablation (6:4 was its best).
PAPER_RATIOS: tuple[tuple[int, int], ...] = ((6, 4), (10, 0), (0, 10))


def split_unit(sample_id: str) -> float:
    """The id's place in ``[0, 1)``: ``int(sha256(id)[:8], big-endian) / 2**64``.

    Stable across processes, machines and Python versions (unlike the salted built-in ``hash``).
    """
    digest = hashlib.sha256(str(sample_id).encode("utf-8")).digest()
    return int.from_bytes(digest[:8], "big") / 2.0**64


def drive_key(sample: RoadworkSample) -> str:
    """What a sample is hashed by: its drive, or its id.

    ROADWork's pathway images are named ``<city>_<seq>_<video>_<frame>_<relframe>.jpg``, frames of
    30 s snippets at 5 FPS. An image name with at least five ``_``-separated fields whose last
    three (video, frame, relative frame) are numbers gives the key ``<city>_<seq>`` (the name
    without those three fields; a city may contain ``_``), so every frame of every video of one
    sequence lands in one pool. Any other name (synth-road's ``synth_s0_00012``, a test fixture's)
    gives the sample's id.

    >>> from pathlib import Path
    >>> s = RoadworkSample("17", Path("images/pittsburgh_0042_3_000150_12.jpg"), 10, 10, np.zeros((2, 2)))
    >>> drive_key(s), drive_key(RoadworkSample("synth_s0_00012", Path("synth_s0_00012.jpg"), 10, 10, np.zeros((2, 2))))
    ('pittsburgh_0042', 'synth_s0_00012')
    """
    parts = Path(sample.image_path).stem.split("_")
    if len(parts) >= 5 and all(p.isdigit() for p in parts[-3:]):
        return "_".join(parts[:-3])
    return str(sample.id)


def pool_of(sample_id: str, fraction: float = 0.8, first: str = "sft", second: str = "rft") -> str:
    """``first`` iff ``split_unit(id) < fraction`` (the SFT pool by default), else ``second``."""
    return first if split_unit(sample_id) < fraction else second


def partition_ids(ids: Iterable[str], sft_fraction: float = 0.8) -> dict[str, list[str]]:
    """``{"sft": [...], "rft_pool": [...]}`` of ``ids`` by :func:`pool_of`, input order kept."""
    out: dict[str, list[str]] = {"sft": [], "rft_pool": []}
    for i in ids:
        out["sft" if split_unit(i) < sft_fraction else "rft_pool"].append(i)
    return out


def _check_ratio(rft_easy_hard: tuple[int, int]) -> tuple[int, int]:
    e_w, h_w = rft_easy_hard
    if e_w < 0 or h_w < 0 or e_w + h_w == 0:
        raise ConfigError(
            f"rft_easy_hard must be two non-negative numbers, not both 0: {rft_easy_hard}"
        )
    return e_w, h_w


def ratio_counts(n_easy: int, n_hard: int, rft_easy_hard: tuple[int, int]) -> tuple[int, int]:
    """``(easy, hard)``: the largest draw from ``n_easy`` / ``n_hard`` with exactly the ratio
    (``hard = round(n * h / (e + h))``).

    >>> ratio_counts(205, 115, (6, 4)), ratio_counts(205, 115, (10, 0)), ratio_counts(205, 115, (0, 10))
    ((173, 115), (205, 0), (0, 115))
    """
    e_w, h_w = _check_ratio(rft_easy_hard)
    if h_w == 0:
        return n_easy, 0
    if e_w == 0:
        return 0, n_hard
    total = e_w + h_w
    n = min(n_easy * total // e_w, n_hard * total // h_w) + 1
    while n > 0:
        hard = int(round(n * h_w / total))
        if hard <= n_hard and n - hard <= n_easy:
            return n - hard, hard
        n -= 1
    return 0, 0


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
    """``{"sft", "rft", "rft_pool"}`` of ``samples`` by the hash rule (module docstring).

    ``sft``: the SFT pool (the same for every seed and ratio; by :func:`drive_key`, so a drive's
    frames stay together); ``rft``: the ``rft_easy_hard`` set,
    drawn from ``rft_pool`` only (the seed picks which pool rows fill it); ``rft_pool``: every
    sample outside the SFT pool. Lists keep the input order. Pass only training samples: the
    held-out test file is never split (see :func:`split_roadwork`).
    """
    if not 0 < sft_fraction < 1:
        raise ConfigError(f"sft_fraction must be in (0, 1), got {sft_fraction}")
    _check_ratio(rft_easy_hard)
    samples = list(samples)
    if len(samples) < 2:
        raise ConfigError(f"need at least 2 samples to split, got {len(samples)}")
    in_sft = [split_unit(drive_key(s)) < sft_fraction for s in samples]
    pool = [s for s, flag in zip(samples, in_sft) if not flag]
    stds = np.array([s.lateral_std for s in pool])
    hard = stds > hard_threshold
    easy_idx, hard_idx = np.flatnonzero(~hard), np.flatnonzero(hard)
    n_easy, n_hard = ratio_counts(len(easy_idx), len(hard_idx), rft_easy_hard)
    if n_easy + n_hard == 0:
        logger.warning("no RFT set at easy:hard %d:%d: the RFT pool has %d easy, %d hard samples",
                       *rft_easy_hard, len(easy_idx), len(hard_idx))
    rng = np.random.default_rng(seed)
    by_std = lambda idx: idx[np.argsort(stds[idx], kind="stable")]  # noqa: E731
    chosen = set(_pick_evenly(by_std(easy_idx), n_easy, rng).tolist())
    chosen |= set(_pick_evenly(by_std(hard_idx), n_hard, rng).tolist())
    return {
        "sft": [s for s, flag in zip(samples, in_sft) if flag],
        "rft": [s for i, s in enumerate(pool) if i in chosen],
        "rft_pool": pool,
    }


def read_record_ids(path) -> list[str]:
    """The record ids of a ROADWork annotations file, read without opening any image."""
    from laviplan.data.roadwork import _record_id

    records = read_json_file(path)
    if not isinstance(records, list):
        raise ConfigError(f"{path}: expected a JSON list of records, got {type(records).__name__}")
    return [_record_id(r, i) for i, r in enumerate(records)]


def check_disjoint(train_ids: Iterable[str], test_ids: Iterable[str], where: str) -> None:
    """ConfigError if an id is both a training and a test id (``where`` names the files)."""
    both = sorted(set(train_ids) & set(test_ids))
    if both:
        raise ConfigError(
            f"{where}: {len(both)} id(s) are in both the training files and the held-out test file, "
            f"e.g. {', '.join(both[:3])}"
        )


def split_roadwork(cfg: RoadworkDataConfig) -> dict[str, list[RoadworkSample]]:
    """Load and split ROADWork as ``cfg`` says: ``{"sft", "rft", "rft_pool", "test"}`` (and ``"val"``,
    the same list as ``"test"``, for callers of the older API).

    ``protocol="official"``: ``annotations`` (the official train file) is hashed into the pools and
    ``val_annotations`` (the official val file) is the held-out ``test``. ``protocol="pooled"``
    (the paper): every file (``annotations`` plus ``val_annotations`` if given) is pooled and hashed;
    ``test`` is empty: there is no held-out test set.
    """
    files = cfg.annotation_files()
    read = lambda fs: load_roadwork(  # noqa: E731
        fs,
        images_root=cfg.images_root,
        num_points=cfg.num_points,
        on_bad_record=cfg.on_bad_record,
        scene_annotations=cfg.scene_annotations,
    )
    if cfg.protocol == "official":
        if cfg.val_annotations is None:
            raise ConfigError(
                "protocol=official needs data.val_annotations (the official val file, the held-out test set)"
            )
        pool, test = read(files), read([cfg.val_annotations])
        check_disjoint((s.id for s in pool), (s.id for s in test), f"data.val_annotations={cfg.val_annotations}")
    else:
        pool = read(files + ([cfg.val_annotations] if cfg.val_annotations else []))
        test = []
    parts = laviplan_split(pool, cfg.sft_fraction, cfg.rft_easy_hard, cfg.seed, cfg.hard_threshold)
    parts["test"] = test
    parts["val"] = test  # the same list under its older name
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

