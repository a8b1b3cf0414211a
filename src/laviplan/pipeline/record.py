"""What made a result (:func:`run_record`), and the single-threaded side process a stage or job runs in."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from laviplan.threads import child_env

__all__ = ["run_record", "spawn_single_threaded", "run_per_seed"]


def run_record(command: str = "laviplan demo") -> dict[str, Any]:
    """What made a summary: the source hash, the git commit (None unless the package runs from a
    checkout; ``dirty`` when tracked files differ from it), the UTC date and the command."""
    import datetime
    import subprocess

    from laviplan.pipeline.reuse import code_version

    here = Path(__file__).resolve().parent

    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(["git", "-C", str(here), *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    # a commit only when this very file is tracked (not a wheel inside some other checkout's venv)
    commit = git("rev-parse", "--short=7", "HEAD") if git("ls-files", "--error-unmatch", __file__) else None
    status = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"code": code_version(), "commit": commit, "dirty": bool(status) if commit else None,
            "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d"), "command": command}


def spawn_single_threaded(cmd: list[str], log: Path, mode: str = "w"):
    """Start ``cmd`` with one OpenMP / MKL thread, its stdout and stderr to ``log`` (opened with
    ``mode``; a Popen).

    Several such processes share the cores; threads beyond one per process oversubscribe them."""
    import subprocess

    return subprocess.Popen(cmd, stdout=open(log, mode), stderr=subprocess.STDOUT, env=child_env(1))


def run_per_seed(command: Callable[[int], list[str]], seeds: list[int], jobs: int, out: Path) -> None:
    """One single-threaded process per seed (``command(seed)``), at most ``jobs`` at a time, each
    appending to ``out/seed<K>.log`` (a re-run keeps the first run's lines); a failed seed stops
    the rest with a SystemExit naming its log. What the development sweeps run their seeds with."""
    import time

    pending, running = list(seeds), []
    while pending or running:
        while pending and len(running) < max(1, jobs):
            s = pending.pop(0)
            running.append((s, spawn_single_threaded(command(s), out / f"seed{s}.log", mode="a")))
        time.sleep(5)
        for s, p in list(running):
            if p.poll() is not None:
                running.remove((s, p))
                if p.returncode:
                    for _, other in running:
                        other.terminate()
                    raise SystemExit(f"seed {s} failed (exit {p.returncode}); see {out / f'seed{s}.log'}")
