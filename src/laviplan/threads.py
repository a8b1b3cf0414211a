"""How many CPU threads torch may use in this process: its share of the cores it can use.

Oversubscribed OpenMP threads do not share a core gracefully: a tiny SFT step that takes 0.5 s on
one thread took 5-6.5 s with torch's default two threads while another busy process ran on this
2-core machine. So every training and evaluation command sets its thread count from

* the cores this process may run on (its CPU affinity, capped by a cgroup CPU quota);
* how many processes share them: ``LOCAL_WORLD_SIZE`` under ``accelerate launch`` / torchrun,
  or the share a parent gave its children (``LAVIPLAN_THREADS``, set by ``laviplan demo`` and
  ``laviplan reproduce``);
* for a single process, the cores other processes keep busy right now (``/proc/stat`` sampled
  over 0.2 s), so a run started beside a busy process takes the free core only.

``threads: N`` in a run's config (or ``--threads N`` on an eval command) overrides all of it; the
run's ``config.yaml`` records the value used. :func:`torch_threads` applies a count for the length
of a run and restores the previous one afterwards, so a notebook keeps its own setting.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import time
from pathlib import Path

__all__ = ["ENV", "usable_cores", "busy_cores", "process_share", "choose_threads", "torch_threads", "with_run_threads",
           "child_env"]

log = logging.getLogger(__name__)

#: Environment variable with this process's thread count, set by a parent for its children (or by
#: a user); a config's ``threads`` still wins.
ENV = "LAVIPLAN_THREADS"


def usable_cores() -> int:
    """Cores this process may run on: its affinity mask, capped by a cgroup v2 CPU quota."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    try:
        quota, period = Path("/sys/fs/cgroup/cpu.max").read_text().split()[:2]
        if quota != "max":
            cores = min(cores, max(1, math.ceil(int(quota) / int(period))))
    except (OSError, ValueError):
        pass
    return max(1, cores)


def _cpu_times() -> tuple[int, int] | None:
    """(busy, total) jiffies summed over all CPUs, from ``/proc/stat``; None where unreadable."""
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            fields = [int(x) for x in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
    total = sum(fields[:8])  # guest time is already inside user / nice
    return total - idle, total


def busy_cores(sample_s: float = 0.2) -> float:
    """How many cores other processes keep busy now (this process sleeps while it samples);
    0.0 where ``/proc/stat`` cannot be read."""
    a = _cpu_times()
    if a is None:
        return 0.0
    time.sleep(sample_s)
    b = _cpu_times()
    if b is None or b[1] <= a[1]:
        return 0.0
    return (os.cpu_count() or 1) * (b[0] - a[0]) / (b[1] - a[1])


def process_share() -> int:
    """Processes of this job sharing the cores: ``LOCAL_WORLD_SIZE`` under a launcher, else 1."""
    try:
        return max(1, int(os.environ.get("LOCAL_WORLD_SIZE", "1")))
    except ValueError:
        return 1


def choose_threads(requested: int | None = None, sample_s: float = 0.2) -> tuple[int, str]:
    """``(threads, why)``: ``requested`` if given, else ``LAVIPLAN_THREADS``, else
    ``OMP_NUM_THREADS``, else the cores divided by the processes of this job and, for a single
    process, only the cores that no other process keeps busy (at least 1)."""
    if requested is not None:
        if requested < 1:
            raise ValueError(f"threads must be >= 1, got {requested}")
        return requested, "config"
    for name in (ENV, "OMP_NUM_THREADS"):
        value = os.environ.get(name)
        if value:
            try:
                n = int(value)
            except ValueError:
                raise ValueError(f"{name}={value!r} is not a whole number of threads") from None
            if n >= 1:
                return n, name
    cores, share = usable_cores(), process_share()
    if share > 1:  # every rank must resolve the same config, so no timing-dependent reading here
        return max(1, cores // share), f"{cores} cores / {share} processes"
    busy = busy_cores(sample_s)
    free = max(1, math.floor(cores - busy + 0.5))
    return min(cores, free), f"{cores} cores, {busy:.1f} busy with other processes"


@contextlib.contextmanager
def torch_threads(requested: int | None = None):
    """Use :func:`choose_threads`'s count for torch's intra-op threads inside the block (yields the
    count); the previous count comes back afterwards."""
    import torch

    n, why = choose_threads(requested)
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    log.info("torch threads: %d (%s)", n, why)
    try:
        yield n
    finally:
        torch.set_num_threads(before)


def with_run_threads(run):
    """Decorate ``run(cfg, ...)`` so it runs under :func:`torch_threads` with ``cfg.threads``, and
    ``cfg.threads`` holds the count used (so the run folder's ``config.yaml`` records it)."""
    import functools

    @functools.wraps(run)
    def wrapper(cfg, *args, **kwargs):
        with torch_threads(cfg.threads) as n:
            cfg.threads = n
            return run(cfg, *args, **kwargs)

    return wrapper


def child_env(threads: int, base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment for a child process that gets ``threads`` threads of the cores (OpenMP,
    MKL and ``LAVIPLAN_THREADS``), tokenizer threads off."""
    env = dict(os.environ if base is None else base)
    env.update({ENV: str(threads), "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads),
                "TOKENIZERS_PARALLELISM": "false"})
    return env
