"""NAVSIM v1.1's PDM score: the names of the former one-module scorer, re-exported from
:mod:`laviplan.metrics.pdm` (the scorer package, which also holds NAVSIM v2's EPDMS).

``score_scene(scene, trajectories)`` scores K candidate trajectories ``(K, 8, 3)`` (x, y, heading
at t = 0.5 .. 4 s in the ego rear-axle frame) of one scene and returns arrays ``(K,)`` for ``nc,
dac, ttc, ep, c, pdms`` with ``PDMS = NC * DAC * (5 TTC + 5 EP + 2 C) / 12``; ``version="v2"``
gives EPDMS. See :mod:`laviplan.metrics.pdm` for the rules and the layout.
"""

from laviplan.metrics.pdm import (
    AHEAD_DEG,
    BEHIND_DEG,
    COMFORT_BOUNDS,
    EGO,
    check_trajectories,
    collision_overlap,
    comfort_metrics,
    ego_boxes,
    interpolate_trajectories,
    pdms_from_subscores,
    score_scene,
    score_scenes,
    simulate_trajectories,
    tracker_reference_profiles,
)
from laviplan.metrics.pdm.constants import CENTER_OFFSET, FRONT, HALF_L, HALF_W, REAR, WHEELBASE, WIDTH

__all__ = [
    "EGO",
    "AHEAD_DEG",
    "BEHIND_DEG",
    "COMFORT_BOUNDS",
    "FRONT",
    "REAR",
    "WIDTH",
    "WHEELBASE",
    "HALF_L",
    "HALF_W",
    "CENTER_OFFSET",
    "check_trajectories",
    "interpolate_trajectories",
    "tracker_reference_profiles",
    "simulate_trajectories",
    "comfort_metrics",
    "ego_boxes",
    "collision_overlap",
    "score_scene",
    "score_scenes",
    "pdms_from_subscores",
]
