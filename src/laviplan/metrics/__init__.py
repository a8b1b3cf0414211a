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

__all__ = [
    "HARD_THRESHOLD",
    "ade",
    "ade_pct",
    "fde",
    "fde_pct",
    "is_hard",
    "lateral_std",
    "point_errors",
    "point_errors_pct",
]
