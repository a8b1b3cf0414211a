"""NAVSIM's PDM scores on BEV scenes (:mod:`laviplan.data.scenes`): v1.1's PDMS and v2's EPDMS.

Laid out as NAVSIM lays out its scorer; v1.1 and v2 share every piece they have in common:

- :mod:`~laviplan.metrics.pdm.constants`: sampling, the Pacifica, every rule's thresholds;
- :mod:`~laviplan.metrics.pdm.simulation`: interpolation to 10 Hz, the LQR tracker, the bicycle;
- :mod:`~laviplan.metrics.pdm.comfort`: v1.1's C, v2's history comfort and extended comfort;
- :mod:`~laviplan.metrics.pdm.geometry`: ego boxes, points in polygons, lanes, intersections;
- :mod:`~laviplan.metrics.pdm.collisions`: NC and TTC;
- :mod:`~laviplan.metrics.pdm.compliance`: DAC, and v2's DDC, TLC and LK;
- :mod:`~laviplan.metrics.pdm.aggregation`: EP, the v1.1 and v2 formulas, v2's human filter;
- :mod:`~laviplan.metrics.pdm.scorer`: :func:`score_scene` and the many-scene :func:`score_scenes`;
- :mod:`~laviplan.metrics.pdm.run`: EC between consecutive frames of a run.

``laviplan.metrics.pdms`` keeps the v1.1-era names as re-exports. numpy + shapely + scipy, the hot
loops compiled with numba (``_tracker_kernel``, ``_comfort_kernel``, ``_geometry_kernel``: the
tracker, the comfort filters, the map and agent tests), imported at the first scoring call only.
"""

from laviplan.metrics.pdm.aggregation import epdms_from_subscores, pdms_from_subscores
from laviplan.metrics.pdm.collisions import collision_overlap
from laviplan.metrics.pdm.comfort import comfort_metrics, extended_comfortable, history_comfortable
from laviplan.metrics.pdm.constants import AHEAD_DEG, BEHIND_DEG, COMFORT_BOUNDS, EGO
from laviplan.metrics.pdm.geometry import ego_boxes
from laviplan.metrics.pdm.run import extended_comfort_over_run, pair_frames
from laviplan.metrics.pdm.scorer import VERSIONS, score_keys, score_scene, score_scenes
from laviplan.metrics.pdm.simulation import (
    check_trajectories,
    interpolate_trajectories,
    simulate_trajectories,
    tracker_reference_profiles,
)

__all__ = [
    "EGO",
    "AHEAD_DEG",
    "BEHIND_DEG",
    "COMFORT_BOUNDS",
    "VERSIONS",
    "check_trajectories",
    "interpolate_trajectories",
    "tracker_reference_profiles",
    "simulate_trajectories",
    "comfort_metrics",
    "history_comfortable",
    "extended_comfortable",
    "ego_boxes",
    "collision_overlap",
    "score_scene",
    "score_scenes",
    "score_keys",
    "pdms_from_subscores",
    "epdms_from_subscores",
    "pair_frames",
    "extended_comfort_over_run",
]
