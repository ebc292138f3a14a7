"""One executor interface: the local pool (default) and Ray give the same results for the same seeds."""

import importlib.util
import sys
from pathlib import Path

import pandas as pd
import pytest

from conftest import clean_env, run_all, tables
from hr.report.executor import check_executor, map_trials


def _square(x):
    return x * x


def test_local_pool_keeps_job_order_and_uses_the_cache_shortcut():
    assert map_trials(_square, list(range(7)), workers=2) == [x * x for x in range(7)]
    seen = []
    out = map_trials(_square, [1, 2, 3], workers=2, cached=lambda j: seen.append(j) or (j * 100 if j != 2 else None))
    assert out == [100, 4, 300] and seen == [1, 2, 3]


class _Timed:
    """A job of a numerical mode that records when it ran (a pool per mode)."""

    def __init__(self, numerics: str):
        self.numerics = numerics


def _interval(job):
    import time

    t0 = time.time()
    time.sleep(0.6)
    return (t0, time.time())


def test_two_numerical_modes_never_run_more_trials_than_workers():
    """Jobs of two modes go to two pools; together they keep at most ``workers`` trials in flight (a pool
    each would put 2n processes on n cores and lose the longest-first order)."""
    spans = map_trials(_interval, [_Timed(m) for m in ("native", "portable") * 3], workers=2)
    events = sorted([(a, 1) for a, _ in spans] + [(b, -1) for _, b in spans], key=lambda e: (e[0], e[1]))
    running = peak = 0
    for _, step in events:
        running += step
        peak = max(peak, running)
    assert peak == 2


def test_unknown_or_missing_executor_is_refused():
    with pytest.raises(ValueError, match="--executor: unknown 'dask'; allowed: local, ray"):
        check_executor("dask")
    r = run_all(Path("/nonexistent-never-created"), "--executor", "dask", timeout=60)
    assert r.returncode == 2 and "--executor: unknown 'dask'" in r.stderr


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is not installed (pip install -e .[ray])")
def test_ray_sweep_gives_the_same_tables_as_the_local_pool(smoke_reference, tmp_path):
    reference, _, _ = smoke_reference
    env = {**clean_env(), "RAY_ENABLE_UV_RUN_RUNTIME_ENV": "0"}
    r = run_all(tmp_path, "--executor", "ray", "--only", "01", env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    ours, ref = tables(tmp_path), tables(reference)
    for name in ("ppo_sweep", "sac_sweep", "controller_evaluation", "grpo_penalty_probe"):
        pd.testing.assert_frame_equal(ours[name], ref[name], obj=name)


def _alive(pid: int) -> bool:
    """Running (not gone and not a zombie waiting to be reaped)."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            return not any(line.startswith("State:") and "Z" in line.split()[1] for line in fh)
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="checks /proc")
def test_pool_workers_exit_when_their_parent_is_killed():
    import signal
    import subprocess
    import time

    code = ("import os, sys, time\n"
            "from hr.report import executor\n"
            "pool = executor._pool(2, {})\n"
            "pids = {pool.submit(os.getpid).result() for _ in range(8)}\n"
            "print(' '.join(map(str, sorted(pids))), flush=True)\n"
            "time.sleep(120)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    pids = [int(p) for p in proc.stdout.readline().split()]
    assert pids and all(_alive(p) for p in pids)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 10
    while time.time() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.2)
    assert not any(_alive(p) for p in pids)


def test_a_stop_waits_for_a_worker_spawn_under_way_and_then_refuses_new_ones(monkeypatch):
    # a stop signal during a submit that spawns a worker: the driver must kill its children only after the new
    # worker exists (else it runs its trial to the end, and the interpreter's exit waits for it: CI saw 11.7 s)
    import threading
    import time

    from hr.report import executor, housekeeping

    entered, spawned = threading.Event(), threading.Event()

    class SlowSpawn:
        def submit(self, fn, job):
            entered.set()
            time.sleep(0.5)  # fork and exec of a worker on a busy machine
            spawned.set()
            return "future"

    monkeypatch.setattr(executor, "_pool", lambda n, env: SlowSpawn())
    pools = executor.Pools(2)
    try:
        submitter = threading.Thread(target=pools.submit, args=(_square, 3))
        submitter.start()
        assert entered.wait(5)
        housekeeping.refuse_new_processes()
        assert spawned.is_set(), "the stop went on while a worker was being spawned"
        submitter.join()
        with pytest.raises(RuntimeError, match="stopping"):
            pools.submit(_square, 4)
    finally:
        housekeeping.allow_new_processes()
