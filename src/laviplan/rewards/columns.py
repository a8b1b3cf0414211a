"""Reading dataset columns as trl hands them to reward functions.

trl passes every dataset column of the batch as a keyword argument, in whatever type the dataset
holds: a list (the usual case), a tuple, a numpy array, or a single value meant for every row.
Cells may be numpy scalars (``np.int64`` widths, ``np.str_`` primitives). These helpers make every
reward read all of them the same way.

>>> import numpy as np
>>> column_at([10, 20], 1), int(column_at(np.array([10, 20]), 1)), column_at(7, 5), column_at(None, 0)
(20, 20, 7, None)
>>> positive(np.int64(3)), positive(True), positive(float("nan")), positive("3")
(True, False, False, False)
"""

from __future__ import annotations

import inspect
import math
from typing import Any, Callable

import numpy as np

__all__ = ["column_at", "number", "positive", "columns_read"]

#: Keyword arguments trl gives every reward function that are not dataset columns.
TRL_ARGUMENTS = frozenset({"prompts", "completions", "completion_ids", "trainer_state", "log_extra", "log_metric"})


def column_at(values: Any, i: int) -> Any:
    """Row ``i`` of a column: indexed for a list, tuple or numpy array (None past its end); a single
    value (a string, a number, an Action, ...) applies to every row."""
    if values is None:
        return None
    if isinstance(values, np.ndarray):
        if values.ndim == 0:
            return values.item()
        return values[i] if i < len(values) else None
    if isinstance(values, (list, tuple)):
        return values[i] if i < len(values) else None
    return values


def number(v: Any) -> float | None:
    """``v`` as a finite float if it is a real number (Python or numpy, not a bool), else None."""
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v.item()
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def positive(v: Any) -> bool:
    """True for a finite real number > 0 (Python or numpy)."""
    f = number(v)
    return f is not None and f > 0


def columns_read(func: Callable[..., Any]) -> list[str]:
    """The dataset columns a reward function names in its signature (``trajectory``, ``width``...).

    Follows ``functools.wraps`` chains, so registry-named rewards report their inner function's
    columns. ``**kwargs`` is not a column.
    """
    try:
        params = inspect.signature(func).parameters.values()
    except (TypeError, ValueError):
        return []
    return [
        p.name for p in params
        if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name not in TRL_ARGUMENTS
    ]
