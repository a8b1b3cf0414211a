"""Scores over a run of frames: NAVSIM v2's two-frame extended comfort (EC) and the one-stage means.

EC needs the previous frame of the same drive: a scene's ``prev_token`` names it, and the two
``timestamp_us`` give the gap, which must be positive and at most 0.55 s (NAVSIM pairs frames of
one log up to that gap; its frames are 0.5 s apart). The current plan's simulated states without
their last ``round(gap / 0.1)`` steps are compared with the previous plan's without their first
as many (:func:`laviplan.metrics.pdm.comfort.extended_comfortable`). A frame without a scored
predecessor has no EC, and its EPDMS is over the other weights (14). The one-stage mean of EPDMS
over the frames is the headline; NAVSIM's two-stage pseudo closed loop needs its synthetic
follow-up scenes and is not done here.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from laviplan.metrics.pdm.comfort import extended_comfortable
from laviplan.metrics.pdm.constants import DT, EC_MAX_GAP

__all__ = ["pair_frames", "extended_comfort_over_run"]


def pair_frames(scenes: Sequence[Any]) -> dict[str, tuple[str, int]]:
    """``{token: (previous token, offset in 0.1 s steps)}`` for each scene whose ``prev_token`` is
    among ``scenes`` at a gap of at most 0.55 s. Raises ``ValueError`` naming the token when a
    paired frame lacks ``timestamp_us`` or the gap is not positive."""
    by_token = {s.token: s for s in scenes}
    pairs = {}
    for s in scenes:
        prev = by_token.get(getattr(s, "prev_token", None) or "")
        if prev is None:
            continue
        if s.timestamp_us is None or prev.timestamp_us is None:
            raise ValueError(f"scene '{s.token}': prev_token '{prev.token}' needs timestamp_us on both frames")
        gap = (s.timestamp_us - prev.timestamp_us) / 1e6
        if gap <= 0:
            raise ValueError(f"scene '{s.token}': timestamp_us is not after its prev_token '{prev.token}'s")
        offset = int(round(gap / DT))
        if gap <= EC_MAX_GAP and offset >= 1:
            pairs[s.token] = (prev.token, offset)
    return pairs


def extended_comfort_over_run(scenes: Sequence[Any], states: dict[str, dict[str, np.ndarray]]) -> dict[str, float]:
    """EC per paired frame: ``states[token]`` holds the frame's simulated ``a``, ``ay`` and
    ``heading`` (41,) of the plan it was scored on. Unpaired frames are left out."""
    out = {}
    for token, (prev, offset) in pair_frames(scenes).items():
        cur = {key: np.asarray(val)[None] for key, val in states[token].items()}
        before = {key: np.asarray(val)[None] for key, val in states[prev].items()}
        out[token] = float(extended_comfortable(cur, before, offset)[0])
    return out
