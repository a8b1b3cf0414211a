"""Rows and rewards for the RFT tests: short (4-point) answers, so generation stays cheap."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from sft_helpers import make_samples  # noqa: E402


def rows(data, seed, with_completion=True):
    """A ``data.builder``: ``data.annotations`` is a folder of generated images; answers have
    ``data.prompt.num_points`` points (a subsample of the 20-point curve)."""
    from laviplan.data.prompts import sample_to_row

    k = data.prompt.num_points
    out = []
    for s in make_samples(data.annotations, n=data.max_samples or 8):
        idx = np.linspace(0, len(s.trajectory) - 1, k).round().astype(int)
        s.trajectory = s.trajectory[idx]
        out.append(sample_to_row(s, data.prompt, with_completion))
    return out


def recording_reward(completions, **kwargs):
    """A user reward by dotted path: writes the keyword names (and one row's columns) it received."""
    path = os.environ["LAVIPLAN_TEST_RECORD"]
    first = {k: (v[0] if isinstance(v, list) and v else None) for k, v in kwargs.items()}
    record = {
        "keys": sorted(kwargs),
        "n": len(completions),
        "id": first.get("id"),
        "width": first.get("width"),
        "trajectory": first.get("trajectory"),
    }
    with open(path, "a") as fh:
        fh.write(json.dumps(record, default=str) + "\n")
    return [float(len(str(c))) for c in completions]


def rows_with_num_points(data, seed, with_completion=True):
    """Like :func:`rows`, plus a ``num_points`` column (which shadows the format reward's parameter)."""
    return [{**r, "num_points": data.prompt.num_points} for r in rows(data, seed, with_completion)]


def misspelt_column_reward(completions, trajectories=None, **kwargs):
    """A user reward that reads a misspelt column (the data has ``trajectory``): None for every row."""
    return [None if trajectories is None else 0.0 for _ in completions]


def prompt_recorder(completions, id, trainer_state, **kwargs):
    """A zero-weight reward that records, per process and global step, the prompt ids it scored
    (one line per call to ``LAVIPLAN_TEST_RECORD``), for the multi-process tests."""
    record = {"rank": int(os.environ.get("RANK", "0")), "step": trainer_state.global_step, "ids": list(id)}
    with open(os.environ["LAVIPLAN_TEST_RECORD"], "a") as fh:
        fh.write(json.dumps(record) + "\n")
    return [0.0] * len(completions)


def mixed_size_rows(data, seed, with_completion=True):
    """A ``data.builder``: square-task prompts whose images alternate between 112 x 112 and
    160 x 80 pixels, so a batch mixes image token counts (and, for mllama, tile counts)."""
    from laviplan.data.squares import square_rows

    rows = square_rows(data, seed, with_completion)
    for r in rows[1::2]:
        r["images"] = [r["images"][0].resize((160, 80))]
    return rows


def length_reward(completions, **kwargs):
    """Longer completions score higher: the rewards differ within a group, so advantages are not 0."""
    return [float(len(str(c))) for c in completions]
