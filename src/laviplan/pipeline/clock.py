"""CPU seconds of a process's named stages: where a demo or reproduce job spends its time.

``with stage("sip"):`` charges the process's CPU time (``time.process_time``: every thread of
this process, not its children) to ``sip`` while it runs. Stages nest: time goes to the innermost
open stage only, so the stages of one process add up to at most its CPU time, and
:func:`cpu_seconds` names what no stage claimed ``other``.

>>> reset()
>>> with stage("a"):
...     with stage("b"):
...         pass
>>> sorted(cpu_seconds())
['a', 'b', 'other']
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Iterator

__all__ = ["stage", "cpu_seconds", "reset"]

_stack: list[str] = []
_cpu: dict[str, float] = {}
_state = {"last": time.process_time(), "start": time.process_time()}


def _charge() -> None:
    now = time.process_time()
    if _stack:
        _cpu[_stack[-1]] = _cpu.get(_stack[-1], 0.0) + now - _state["last"]
    _state["last"] = now


@contextmanager
def stage(name: str) -> Iterator[None]:
    """Charge the CPU time spent inside to ``name`` (summed over repeated entries)."""
    _charge()
    _stack.append(name)
    try:
        yield
    finally:
        _charge()
        _stack.pop()


def cpu_seconds() -> dict[str, float]:
    """``{stage: CPU seconds}`` since :func:`reset` (or the import), with ``other`` for the rest."""
    _charge()
    out = {k: round(v, 1) for k, v in _cpu.items()}
    out["other"] = round(max(time.process_time() - _state["start"] - sum(_cpu.values()), 0.0), 1)
    return out


def reset() -> None:
    """Start counting afresh (a reproduce job calls it before its system runs)."""
    _stack.clear()
    _cpu.clear()
    _state["last"] = _state["start"] = time.process_time()
