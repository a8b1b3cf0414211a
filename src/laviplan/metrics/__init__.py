"""Metrics. Pure numpy: importing this package never imports torch or transformers."""

from laviplan.metrics.displacement import (
    HARD_THRESHOLD,
    ade,
    ade_pct,
    fde,
    fde_pct,
    is_hard,
    lateral_std,
    point_errors,
    point_errors_pct,
)
from laviplan.metrics.text import (
    consistency_rate,
    hazard_recall,
    hazard_recall_rate,
    maneuver_consistency,
    parse_maneuver,
    trajectory_maneuver,
)

__all__ = [
    "HARD_THRESHOLD",
    "ade",
    "ade_pct",
    "consistency_rate",
    "hazard_recall",
    "hazard_recall_rate",
    "maneuver_consistency",
    "parse_maneuver",
    "trajectory_maneuver",
    "fde",
    "fde_pct",
    "is_hard",
    "lateral_std",
    "point_errors",
    "point_errors_pct",
]
