"""One executor interface: the local pool (default) and Ray give the same results for the same seeds."""

import dataclasses
import importlib.util
import os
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


def _threads(_job):
    import numpy as np
    import torch
    from threadpoolctl import threadpool_info

    np.ones((300, 300)) @ np.ones((300, 300))  # BLAS in use
    return torch.get_num_threads(), sorted({(i["internal_api"], i["num_threads"]) for i in threadpool_info()})


def test_a_worker_runs_its_arithmetic_on_one_thread():
    """torch, numpy's BLAS and OpenMP at one thread in every worker and in the driver's own path (one worker):
    spare threads would spin on the CPU clock the report compares configurations on."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(2):  # the driver's own libraries need not be at one to start with
        for workers in (2, 1):
            for n_torch, pools in map_trials(_threads, [0, 1], workers=workers):
                assert n_torch == 1 and {api for api, _ in pools} >= {"openblas", "openmp"}, pools
                assert all(n == 1 for _, n in pools), (workers, pools)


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
    env = {**clean_env(), "RAY_ENABLE_UV_RUN_RUNTIME_ENV": "0", "RAY_AUTH_MODE": "disabled"}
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


# --- issue 41: artifacts as bytes, a failed trial in one line, the retries column, --plan --cpus -----------------


def _store_with_artifact(tmp_path, text="payload"):
    from hr.report.store import Store

    store = Store(tmp_path / "data" / "smoke")
    art = store.get("stage", "thing", {"n": 1}, lambda folder: (folder / "payload.txt").write_text(text) and None)
    return store, art


def test_an_artifact_sent_as_bytes_is_checked_and_written_atomically(tmp_path):
    from hr.report.executor import _artifact_files
    from hr.report.store import Store, verify

    _, art = _store_with_artifact(tmp_path / "worker")
    files = _artifact_files(art.path)
    rel = f"{art.path.parent.name}/{art.path.name}"
    driver = Store(tmp_path / "driver" / "data" / "smoke")
    put = driver.put_files(rel, files)
    assert put.path == driver.root / rel and verify(put.path) is None and put.key == art.key
    assert (put.path / "payload.txt").read_text() == "payload"
    assert put.manifest["built_unix"] == art.manifest["created_unix"] and put.manifest["created_unix"] >= art.manifest["created_unix"]
    again = driver.put_files(rel, {**files, "payload.txt": b"other!!"})  # a valid copy is there: kept, not replaced
    assert (again.path / "payload.txt").read_text() == "payload"
    other = Store(tmp_path / "third")
    with pytest.raises(ValueError, match="does not match its manifest"):
        other.put_files(rel, {**files, "payload.txt": b"damaged"})
    assert not list(other.root.rglob("payload.txt")) and not [p for p in other.root.rglob(".tmp-*")]
    with pytest.raises(ValueError, match="not <stage>/<label>-<key>"):
        other.put_files("../x", files)


def test_a_jobs_upstream_artifacts_are_found_and_relocated_through_its_fields(tmp_path):
    import dataclasses

    from hr.report.executor import _relocated, upstream_artifacts
    from hr.report.store import Artifact, Store

    @dataclasses.dataclass(frozen=True)
    class Params:
        success: Artifact | None

    @dataclasses.dataclass(frozen=True)
    class J:
        store: Store
        model: Artifact
        ensemble: tuple
        params: Params
        by_name: dict

    arts = [Artifact(tmp_path / "s" / f"a{i}-k{i}", f"k{i}", {}) for i in range(4)]
    job = J(Store(tmp_path), arts[0], (arts[1], arts[2]), Params(arts[3]), {"x": arts[0]})
    assert [a.key for a in upstream_artifacts(job)] == ["k0", "k1", "k2", "k3"]
    here = Store(tmp_path / "worker")
    moved = _relocated(job, here, {a.key: tmp_path / "w" / a.path.name for a in arts})
    assert moved.store is here and moved.model.path == tmp_path / "w" / "a0-k0" and moved.params.success.key == "k3"
    assert [a.path.parent for a in moved.ensemble] == [tmp_path / "w"] * 2 and moved.by_name["x"].path.name == "a0-k0"
    assert job.model.path == arts[0].path  # the driver's job is unchanged


@dataclasses.dataclass(frozen=True)
class _FailingJob:
    """A job whose build fails with an OS error (a full disk)."""

    store: object

    @property
    def spec(self):
        from hr.report.store import Spec

        return Spec("stage", "full-disk", {"n": 1}, {})

    def run(self):
        def build(folder):
            raise OSError(28, "No space left on device", str(folder / "big.bin"))

        return self.store.build_spec(self.spec, build)


def _run(job):
    return job.run()


@pytest.mark.parametrize("workers", [1, 2])  # in this process, and in the pool's workers
def test_a_failed_trial_is_one_line_naming_it_the_cause_path_and_free_space_with_its_traceback_logged(tmp_path, workers):
    from hr.report.executor import TrialFailed
    from hr.report.store import Store

    store = Store(tmp_path / "data" / "smoke")
    with pytest.raises(TrialFailed) as e:
        map_trials(_run, [_FailingJob(store)] * 2, workers=workers)
    line = str(e.value)
    log = tmp_path / "reports" / "smoke" / "trial-failures.log"
    assert "\n" not in line and line.startswith("trial stage/full-disk failed: OSError: [Errno 28] No space left on device")
    assert "big.bin" in line and "MB free of" in line and line.endswith(f"traceback in {log}")
    assert "Traceback (most recent call last)" in log.read_text() and "raise OSError(28" in log.read_text()
    assert not [p for p in store.root.rglob("*") if p.name.startswith(".tmp-")]


def test_the_retries_column_counts_each_stages_reruns_and_their_sum_in_the_build_phase():
    from hr.report import costs

    line = {"artifacts_built": 2, "artifacts_loaded": 0, "wall_s": 1.0, "cpu_s": 1.0, "build_wall_s": 1.0,
            "plan_core_s": 1.0, "plan_wall_s": 1.0, "workers": 2}
    df = costs.table([{**line, "section": "01_controllers", "stage": "controllers", "retries": 1},
                      {**line, "section": "01_controllers", "stage": "evaluations", "retries": 2},
                      {**line, "section": "all", "stage": costs.BUILD_PHASE},
                      {**line, "section": "01_controllers", "stage": "controllers", "retries": 0}],
                     [{"section": "01_controllers", "wall_s": 3.0}])
    got = {r.stage: r.retries for r in df.itertuples()}
    assert got == {"controllers": 1, "evaluations": 2, costs.BUILD_PHASE: 3, "notebook": 3}
    assert "retries" in costs.COLUMNS


@pytest.mark.parametrize("value", ["0", "-3", "2.5", "many"])
def test_cpus_that_is_not_a_positive_integer_is_refused(tmp_path, value):
    r = run_all(tmp_path, "--plan", f"--cpus={value}", timeout=60)
    assert r.returncode == 2 and "--cpus: a positive integer" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run_all(tmp_path, "--cpus", "4", timeout=60)
    assert r.returncode == 2 and "--cpus: only with --plan" in r.stderr


def test_plan_on_a_cluster_names_the_critical_path_and_more_cpus_never_take_longer(tmp_path):
    import re

    walls = {}
    # the reference machine's step and probe: the three plans price every job alike (measured, they move a little)
    env = {**clean_env(), "HR_SIMULATOR_STEP_S": "0.0012", "HR_COMPUTE_UNIT_S": "0.0178"}
    for cpus in (16, 64, 256):
        r = run_all(tmp_path, "--plan", "--cpus", str(cpus), profile="paper", timeout=120, env=env)
        assert r.returncode == 0, r.stderr[-2000:]
        m = re.search(rf"on {cpus} CPUs: about ([\d.]+) h wall .* critical path, .*: ([\d.]+) h", r.stdout)
        assert m, r.stdout[-2000:]
        walls[cpus] = (float(m.group(1)), float(m.group(2)))
        chain = r.stdout.split("which no number of CPUs shortens")[1].splitlines()[1:]
        # the longest single trial first: section 8's SAC job, its N = 1 and every hybrid N trained in turns in one
        # process (one clock), 7 runs of SAC's budget in a row
        assert chain[0].split()[0] == "hybrid_training" and "sac-s" in chain[0], chain[:3]
    assert walls[16][0] >= walls[64][0] >= walls[256][0] >= walls[256][1] - 0.01
    assert walls[256][0] == pytest.approx(walls[256][1], abs=0.02)  # with CPUs to spare the critical path is the wall


class _FakeRay:
    """What :class:`hr.report.executor.RayTrials` asks of Ray, with every task's outcome scripted: ``outcomes``,
    one per launch in order (an exception to raise from ``get``, else the value)."""

    class exceptions:
        class RayError(Exception):
            pass

        class RayTaskError(RayError):
            def __init__(self, cause):
                super().__init__(str(cause))
                self.cause = cause

        class TaskCancelledError(RayError):
            pass

        class NodeDiedError(RayError):
            pass

    def __init__(self, outcomes, cpus=2.0):
        self.outcomes, self.cpus = list(outcomes), cpus
        self.launched, self.cancelled = [], []

    def options(self, **_):
        return self

    def remote(self, fn, job, env, *blobs):
        ref = ("ref", len(self.launched))
        self.launched.append((ref, self.outcomes.pop(0)))
        return ref

    def get(self, ref):
        outcome = dict(self.launched)[ref]
        if isinstance(outcome, BaseException):
            raise outcome
        return outcome

    def put(self, value):
        return value

    def cancel(self, ref, force=False):
        self.cancelled.append((ref, force))

    def cluster_resources(self):
        return {"CPU": self.cpus}


@dataclasses.dataclass(frozen=True)
class _KeyedJob:
    store: object = None

    @property
    def spec(self):
        from hr.report.store import Spec

        return Spec("stage", "lost", {"n": 2}, {})


def _fake_pool(fake):
    """A RayTrials whose Ray is ``fake``, settled by hand (no watching thread)."""
    import threading

    from hr.report.executor import RayTrials
    from hr.report.runenv import RunSettings

    pool = object.__new__(RayTrials)
    pool.run, pool._ray, pool._remote = RunSettings(executor="ray", ray_address="fake:1"), fake, fake
    pool._blobs, pool._tasks = {}, {}
    pool._lock, pool._writing = threading.Lock(), threading.Lock()
    pool._closed, pool._no_cpu_since, pool._checked = False, None, 0.0
    return pool


def _settle_all(pool):
    while pool._tasks:
        pool._settle(next(iter(pool._tasks)))


def test_a_trial_whose_node_is_lost_runs_again_and_says_which_trial_was_lost_when_retries_run_out(monkeypatch):
    from hr.report import executor
    from hr.report.executor import RAY_RETRIES, TrialFailed

    monkeypatch.setattr(executor, "RETRIED", {})
    lost = _FakeRay.exceptions.NodeDiedError
    fake = _FakeRay([lost("node 1 died"), lost("node 2 died"), "the artifact"])
    pool = _fake_pool(fake)
    future = pool.submit(_square, _KeyedJob())
    _settle_all(pool)
    assert future.result() == "the artifact" and len(fake.launched) == 3
    assert executor.retries_of([_KeyedJob()]) == 2
    fake = _FakeRay([lost(f"node {i} died") for i in range(RAY_RETRIES + 1)])
    pool = _fake_pool(fake)
    future = pool.submit(_square, _KeyedJob())
    _settle_all(pool)
    assert len(fake.launched) == RAY_RETRIES + 1
    with pytest.raises(TrialFailed, match=rf"trial stage/lost failed: its Ray worker was lost {RAY_RETRIES + 1} times "
                                          rf"\({RAY_RETRIES} retries\); the last time: NodeDiedError: node {RAY_RETRIES} died"):
        future.result()


def test_a_trials_own_error_on_a_ray_worker_is_not_retried(tmp_path):
    from hr.report.executor import TrialError, TrialFailed
    from hr.report.store import Store

    store = Store(tmp_path / "data" / "smoke")
    own = _FakeRay.exceptions.RayTaskError(TrialError("stage/lost", "ValueError: bad data [on node-b]", "Traceback: ..."))
    fake = _FakeRay([own])
    pool = _fake_pool(fake)
    future = pool.submit(_square, _KeyedJob(store))
    _settle_all(pool)
    assert len(fake.launched) == 1
    with pytest.raises(TrialFailed) as e:
        future.result()
    log = tmp_path / "reports" / "smoke" / "trial-failures.log"
    assert str(e.value) == f"trial stage/lost failed on a Ray worker: ValueError: bad data [on node-b]; traceback in {log}"
    assert "Traceback: ..." in log.read_text()


def test_trials_waiting_on_a_cluster_without_cpus_fail_naming_one_and_are_cancelled(monkeypatch):
    from hr.report import executor
    from hr.report.executor import TrialFailed

    monkeypatch.setattr(executor, "NO_CPU_GRACE_S", 0.0)
    fake = _FakeRay(["never", "never"], cpus=0.0)
    pool = _fake_pool(fake)
    futures = [pool.submit(_square, _KeyedJob()) for _ in range(2)]
    pool._check_cpus()
    assert sorted(fake.cancelled) == [(("ref", 0), True), (("ref", 1), True)] and not pool._tasks
    for future in futures:
        with pytest.raises(TrialFailed, match=r"trial stage/lost not run: the Ray cluster has offered no CPU for 0 s"):
            future.result()


def _mount_namespace_problem() -> str | None:
    """Why this test cannot mount a tmpfs in a mount namespace of its own here (None: it can)."""
    import shutil
    import subprocess
    import tempfile

    if shutil.which("unshare") is None:
        return "no unshare command"
    probe = tempfile.mkdtemp(prefix="hr-ns-probe-")
    try:
        r = subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c", f"mount -t tmpfs none {probe}"],
                           capture_output=True, text=True, timeout=30)
        return None if r.returncode == 0 else f"unshare --mount with a tmpfs is not permitted here: {r.stderr.strip()[:200]}"
    finally:
        Path(probe).rmdir()


def test_a_full_disk_is_one_line_naming_the_trial_the_path_and_the_free_space(tmp_path):
    """The issue's case: the smoke profile into a 12 MB tmpfs (in a mount namespace of its own) fills it; the run
    stops with one line (exit 1) that names the trial, the cause, the path and the free space, and where the
    traceback went (the output root's disk is full: the system's temporary folder); no traceback on stderr and no
    temporary file left in the store."""
    import subprocess

    why = _mount_namespace_problem()
    if why:
        pytest.skip(why)
    full = tmp_path / "full"
    full.mkdir()
    root = full / "root"
    script = (f"mount -t tmpfs -o size=12m none {full} && {sys.executable} run_all.py --profile smoke --output-root {root}"
              f" --no-report; code=$?; echo LEFT; find {root} -name '.tmp-*' -o -name '.stale-*'; exit $code")
    r = subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c", script], capture_output=True,
                       text=True, timeout=600, env=clean_env(), cwd=Path(__file__).resolve().parents[1])
    assert r.returncode == 1, r.stderr[-3000:]
    failed = [ln for ln in r.stderr.splitlines() if "FAILED" in ln]
    assert len(failed) == 1 and "Traceback" not in r.stderr, r.stderr[-3000:]
    line = failed[0]
    assert line.startswith("hr: [build] FAILED after ") and ": trial " in line, line
    assert "OSError: [Errno 28] No space left on device (path " in line and "MB free of 13 MB there" in line, line
    logged = line.split("traceback in ")[1].split(" ")[0]
    try:
        assert "Traceback (most recent call last)" in Path(logged).read_text()
    finally:
        if not logged.startswith(str(full)):
            Path(logged).unlink()
    assert r.stdout.split("LEFT", 1)[1].strip() == ""  # no temporary file left in the store


def test_a_killed_ray_trials_temporary_store_is_removed_by_the_next_trial_on_its_node(tmp_path):
    """A worker killed with its node or by a forced cancel never cleans up: the next trial there removes the folders
    of processes that are gone, and only those."""
    import subprocess

    from hr.report.executor import TRIAL_FOLDER_PREFIX, remove_stale_trial_folders

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead = tmp_path / f"{TRIAL_FOLDER_PREFIX}{int(gone.stdout)}-abc"
    (dead / "smoke" / "stage").mkdir(parents=True)
    alive = tmp_path / f"{TRIAL_FOLDER_PREFIX}{os.getpid()}-def"
    alive.mkdir()
    other = tmp_path / f"{TRIAL_FOLDER_PREFIX}notapid-x"
    other.mkdir()
    assert remove_stale_trial_folders(tmp_path) == [dead]
    assert not dead.exists() and alive.exists() and other.exists()
