"""Thread counts: the config or environment wins, else the cores divided among the processes and,
for one process, only the cores no other process keeps busy."""

import pytest

from laviplan import threads
from laviplan.threads import child_env, choose_threads, torch_threads


@pytest.fixture
def no_env(monkeypatch):
    for name in (threads.ENV, "OMP_NUM_THREADS", "LOCAL_WORLD_SIZE"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(threads, "usable_cores", lambda: 4)
    return monkeypatch


def test_config_wins_then_environment(no_env):
    no_env.setenv(threads.ENV, "3")
    no_env.setenv("OMP_NUM_THREADS", "2")
    assert choose_threads(5) == (5, "config")
    assert choose_threads(None) == (3, threads.ENV)
    no_env.delenv(threads.ENV)
    assert choose_threads(None) == (2, "OMP_NUM_THREADS")
    no_env.setenv(threads.ENV, "two")
    with pytest.raises(ValueError, match="LAVIPLAN_THREADS='two'"):
        choose_threads(None)
    with pytest.raises(ValueError, match=">= 1"):
        choose_threads(0)


def test_launcher_processes_share_the_cores_without_timing(no_env):
    no_env.setenv("LOCAL_WORLD_SIZE", "2")
    no_env.setattr(threads, "busy_cores", lambda *a: pytest.fail("a launched rank must not sample the load"))
    assert choose_threads(None) == (2, "4 cores / 2 processes")
    no_env.setenv("LOCAL_WORLD_SIZE", "8")
    assert choose_threads(None)[0] == 1


@pytest.mark.parametrize("busy, expected", [(0.0, 4), (0.3, 4), (1.0, 3), (2.6, 1), (3.9, 1), (7.0, 1)])
def test_a_single_process_takes_the_free_cores(no_env, busy, expected):
    no_env.setattr(threads, "busy_cores", lambda *a: busy)
    n, why = choose_threads(None)
    assert n == expected and why == f"4 cores, {busy:.1f} busy with other processes"


def test_busy_cores_from_two_readings_of_proc_stat(monkeypatch):
    readings = iter([(100, 1000), (150, 1100)])  # 50 of 100 jiffies busy over all CPUs
    monkeypatch.setattr(threads, "_cpu_times", lambda: next(readings))
    monkeypatch.setattr(threads.os, "cpu_count", lambda: 2)
    assert threads.busy_cores(0.0) == pytest.approx(1.0)
    monkeypatch.setattr(threads, "_cpu_times", lambda: None)
    assert threads.busy_cores(0.0) == 0.0


def test_cpu_times_reads_this_machine():
    times = threads._cpu_times()
    assert times is None or (0 <= times[0] <= times[1])
    assert threads.usable_cores() >= 1


def test_torch_threads_restores_the_previous_count(no_env):
    import torch

    before = torch.get_num_threads()
    with torch_threads(1) as n:
        assert n == 1 and torch.get_num_threads() == 1
    assert torch.get_num_threads() == before


def test_child_env_tells_the_child_its_share():
    env = child_env(2, {"PATH": "/bin"})
    assert env == {"PATH": "/bin", threads.ENV: "2", "OMP_NUM_THREADS": "2", "MKL_NUM_THREADS": "2",
                   "TOKENIZERS_PARALLELISM": "false"}


def test_run_per_seed_runs_every_seed_single_threaded_and_stops_on_a_failure(tmp_path):
    """Each seed's process gets one thread and appends to its own log; a failing seed is a
    SystemExit that names its log."""
    import sys

    import pytest

    from laviplan.pipeline.record import run_per_seed

    def command(seed: int) -> list[str]:
        return [sys.executable, "-c", f"import os, sys; print('seed {seed}', os.environ['OMP_NUM_THREADS']); "
                f"sys.exit({int(seed == 7)})"]

    run_per_seed(command, [0, 1, 2], 2, tmp_path)
    assert [(tmp_path / f"seed{s}.log").read_text().split() for s in (0, 1, 2)] == [["seed", str(s), "1"] for s in (0, 1, 2)]
    with pytest.raises(SystemExit, match=r"seed 7 failed \(exit 1\); see .*seed7.log"):
        run_per_seed(command, [7], 1, tmp_path)
