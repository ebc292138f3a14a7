"""The Ray executor on a real cluster (issue 41): a head and two worker nodes of one CPU each on this machine,
started with ``ray start``, the worker nodes in mount namespaces of their own with an empty tmpfs over the folder
that holds the driver's output roots, so they share no disk with the driver (the head offers no CPU: every trial
runs on a node that cannot see the store). Through it: the smoke profile's section 1 and section 2's rollouts give
the local pool's tables (the suite's reference smoke run); a worker node killed while it runs a trial costs one retry
and the same tables; a trial's own error stops the run with one line naming it; SIGINT, SIGTERM or SIGHUP mid-stage
ends the driver with 130, 143 or 129 and one line, cancels the cluster's trials and leaves the store as it was; an
address with nothing behind it, or a cluster without CPUs, is refused. Skipped, with the reason, where Ray is not
installed or worker nodes cannot be given a mount namespace with a tmpfs (unshare --mount not permitted)."""

import importlib.util
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import pytest

from conftest import clean_env, run_all, tables

pytestmark = [
    pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is not installed (pip install -e .[ray])"),
    pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc, starts nodes in mount namespaces"),
]

RAY = str(Path(sys.executable).with_name("ray"))
START_TIMEOUT_S = 90.0


def _env() -> dict:
    # token authentication off: a local instance started on this machine before may have left a token in ~/.ray
    return {**clean_env(), "RAY_ENABLE_UV_RUN_RUNTIME_ENV": "0", "RAY_USAGE_STATS_ENABLED": "0", "RAY_AUTH_MODE": "disabled"}


def _namespaces_allowed() -> str | None:
    """Why worker nodes cannot get a mount namespace with a tmpfs here (None: they can)."""
    if shutil.which("unshare") is None:
        return "no unshare command"
    probe = tempfile.mkdtemp(prefix="hr-ns-probe-")
    try:
        r = subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c",
                            f"mount -t tmpfs none {probe}"], capture_output=True, text=True, timeout=30)
        return None if r.returncode == 0 else f"unshare --mount with a tmpfs is not permitted here: {r.stderr.strip()[:200]}"
    finally:
        os.rmdir(probe)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _tree(pid: int) -> list[int]:
    """``pid`` and every process below it."""
    below: dict[int, list[int]] = {}
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            try:
                with open(f"/proc/{entry.name}/stat") as fh:
                    ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            below.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(below.get(p, []))
    return out


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            return fh.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _kill_tree(pid: int, sig: int = signal.SIGKILL) -> None:
    for p in reversed(_tree(pid)):
        try:
            os.kill(p, sig)
        except ProcessLookupError:
            pass


class Cluster:
    """A head with no CPU and worker nodes of one CPU each, every one a ``ray start --block`` process of its own
    (stopped by its pid); worker nodes started one after the other (two at once timed out joining, here), each in
    a mount namespace with an empty tmpfs over ``hidden`` when it is given."""

    def __init__(self, logs: Path, hidden: Path | None):
        self.logs, self.hidden = logs, hidden
        self.shared: str | None = None  # why the worker nodes share the driver's disk, where they do
        self.address = f"127.0.0.1:{_free_port()}"
        self.head = self._start(["--head", "--num-cpus", "0", "--port", self.address.split(":")[1],
                                 "--include-dashboard", "false"], "head")
        self.workers: list[subprocess.Popen] = []

    def _start(self, args: list[str], name: str) -> subprocess.Popen:
        for attempt in range(3):
            log = self.logs / f"{name}-{attempt}.log"
            cmd = [RAY, "start", *args, "--block", "--disable-usage-stats"]
            if name != "head" and self.hidden is not None:
                inner = " ".join(cmd)
                cmd = ["unshare", "--mount", "--propagation", "private", "sh", "-c",
                       f"mount -t tmpfs none {self.hidden} && exec {inner}"]
            with open(log, "w") as fh:
                proc = subprocess.Popen(["nice", "-n", "5", *cmd], stdout=fh, stderr=subprocess.STDOUT, env=_env(),
                                        start_new_session=True)
            deadline = time.time() + START_TIMEOUT_S
            while time.time() < deadline and proc.poll() is None and "Ray runtime started" not in log.read_text():
                time.sleep(0.5)
            if proc.poll() is None and "Ray runtime started" in log.read_text():
                return proc
            _kill_tree(proc.pid)
            proc.wait()
        raise RuntimeError(f"ray node {name} did not start 3 times; last log: {log.read_text()[-1500:]}")

    def add_worker(self) -> subprocess.Popen:
        proc = self._start(["--address", self.address, "--num-cpus", "1"], f"worker{len(self.workers)}")
        self.workers.append(proc)
        return proc

    def running_trial(self, node: subprocess.Popen) -> int | None:
        """The pid of a Ray worker process on ``node`` that runs a trial now, if any."""
        for p in _tree(node.pid):
            if _cmdline(p).startswith("ray::_ray_trial"):
                return p
        return None

    def trials_anywhere(self) -> list[int]:
        return [p for n in [self.head, *self.workers] for p in _tree(n.pid) if _cmdline(p).startswith("ray::_ray_trial")]

    def kill(self, node: subprocess.Popen) -> None:
        """The node lost: every process of it killed at once (SIGKILL)."""
        _kill_tree(node.pid)
        node.wait()

    def stop(self) -> None:
        for node in [*self.workers, self.head]:
            if node.poll() is None:
                node.terminate()
        for node in [*self.workers, self.head]:
            try:
                node.wait(timeout=20)
            except subprocess.TimeoutExpired:
                pass
            _kill_tree(node.pid)  # what the stop left
            if node.poll() is None:
                node.wait()


@pytest.fixture(scope="module")
def cluster():
    """(the cluster, the folder no worker node can see, under which every test's output root goes). Where mount
    namespaces are not permitted, the worker nodes share this machine's disk (``c.shared``: why): the tests below
    then run on shared storage, and the one that shows the nodes cannot see the folder is skipped with the reason."""
    why = _namespaces_allowed()
    hidden = Path(tempfile.mkdtemp(prefix="hr-driver-only-"))
    logs = Path(tempfile.mkdtemp(prefix="hr-ray-logs-"))
    (hidden / "marker").write_text("the driver's disk")
    c = Cluster(logs, None if why else hidden)
    c.shared = why
    try:
        c.add_worker()
        c.add_worker()
        yield c, hidden
    finally:
        c.stop()
        shutil.rmtree(hidden, ignore_errors=True)
        shutil.rmtree(logs, ignore_errors=True)
        from hr.report.executor import remove_stale_trial_folders

        remove_stale_trial_folders(Path(tempfile.gettempdir()))  # the killed and cancelled trials' (their node is gone)


def _driver(root: Path, *args: str, address: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "run_all.py", "--profile", "smoke", "--output-root", str(root),
                             "--executor", "ray", "--ray-address", address, "--no-report", *args],
                            cwd=Path(__file__).resolve().parents[1], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=_env(), start_new_session=True)


def _same_tables(root: Path, reference: Path, names=None) -> int:
    ours, ref = tables(root), tables(reference)
    names = names or sorted(ours)
    assert names and set(names) <= set(ref)
    for name in names:
        pd.testing.assert_frame_equal(ours[name], ref[name], obj=name)
    return len(names)


def _retries(root: Path) -> dict[str, int]:
    df = pd.read_csv(root / "data" / "smoke" / "tables" / "run_costs.csv")
    return {f"{r.section}/{r.stage}": int(r.retries) for r in df.itertuples()}


def test_worker_nodes_cannot_see_the_drivers_disk(cluster):
    c, hidden = cluster
    if c.shared:
        pytest.skip(f"worker nodes without the driver's disk need a mount namespace: {c.shared}")
    node = c.workers[0]
    r = subprocess.run(["nsenter", "-t", str(node.pid), "-m", "ls", "-A", str(hidden)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"nsenter not permitted: {r.stderr.strip()[:200]}")
    assert r.stdout.strip() == "" and (hidden / "marker").exists()  # empty there, the driver's file here


SECTIONS = ("--only", "01", "--only", "02")  # section 1, and section 2's rollouts (datasets) and what they feed


@pytest.fixture(scope="module")
def local_reference(smoke_reference):
    """The local pool's tables: the suite's reference smoke run (conftest.py), which CI makes once for every test
    that compares with it."""
    return smoke_reference[0]


@pytest.fixture(scope="module")
def cluster_run(cluster):
    """Sections 1 and 2 through the cluster, a worker node killed (every process of it, SIGKILL) as soon as it runs
    a trial, and a new one started for the tests after: (output root, the driver's stderr, its exit status)."""
    c, hidden = cluster
    root = hidden / "through-the-cluster"
    victim = c.workers[-1]
    driver = _driver(root, *SECTIONS, address=c.address)
    killed = False
    try:
        deadline = time.time() + 600
        while driver.poll() is None and time.time() < deadline:
            if not killed and c.running_trial(victim):
                c.kill(victim)
                killed = True
            time.sleep(0.2)
        _, err = driver.communicate(timeout=600)
    finally:
        if driver.poll() is None:
            _kill_tree(driver.pid)
        if killed:
            c.workers.remove(victim)
            c.add_worker()
    assert killed, "no trial ever ran on the node to kill"
    return root, err, driver.returncode


def test_sections_1_and_2_through_three_nodes_give_the_local_pools_tables_with_a_node_killed(cluster_run, local_reference):
    """Every trial runs on a worker node that cannot see the store (the artifacts travel as bytes); the node killed
    while it ran a trial costs one retry, in run_costs.csv; the tables are the local pool's."""
    root, err, code = cluster_run
    assert code == 0, err[-3000:]
    assert err.count("running it again (retry 1 of 3)") == 1 and "retry 2 of" not in err, err[-3000:]
    retried = {k: v for k, v in _retries(root).items() if v}
    stages = {k: v for k, v in retried.items() if not k.startswith("all/") and not k.endswith("/notebook")}
    assert sum(stages.values()) == 1 and retried.get("all/build phase") == 1, retried
    assert _same_tables(root, local_reference) >= 12


def test_a_trials_own_error_stops_the_run_with_one_line_naming_it(cluster, cluster_run, tmp_path):
    """A trial that fails in a worker of its own accord (its upstream controller's zip is garbage that the store
    takes as valid: size and hash rewritten to match) is not retried: one line names it, and the traceback is in
    the log the line names."""
    import hashlib
    import json

    c, hidden = cluster
    root = hidden / "own-error"
    shutil.copytree(cluster_run[0] / "data", root / "data")
    final = sorted((root / "data" / "smoke" / "controllers").glob("ppo-final-*"))[0]
    junk = b"\0" * (final / "model.zip").stat().st_size
    (final / "model.zip").write_bytes(junk)
    manifest = json.loads((final / "manifest.json").read_text())
    manifest["files"]["model.zip"]["sha256"] = hashlib.sha256(junk).hexdigest()
    (final / "manifest.json").write_text(json.dumps(manifest))
    for evaluation in (root / "data" / "smoke" / "evaluations").glob("ppo-*"):
        shutil.rmtree(evaluation)
    r = run_all(root, "--executor", "ray", "--ray-address", c.address, "--only", "01", "--no-report", env=_env(),
                timeout=600)
    assert r.returncode == 1
    failed = [ln for ln in r.stderr.splitlines() if "FAILED" in ln]
    assert len(failed) == 1 and "trial evaluations/ppo-" in failed[0] and "on a Ray worker" in failed[0], r.stderr[-3000:]
    assert "Traceback" not in r.stderr and "retry" not in r.stderr, r.stderr[-3000:]
    log = root / "reports" / "smoke" / "trial-failures.log"
    assert failed[0].endswith(f"traceback in {log}") and "Traceback (most recent call last)" in log.read_text()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_a_stop_signal_mid_stage_cancels_the_clusters_trials_and_leaves_the_store(cluster, sig):
    """Exit 130 / 143 / 129 with one line within seconds; the trials the cluster ran are cancelled, and nothing
    goes into the store after the driver's exit (only the driver writes there)."""
    c, hidden = cluster
    root = hidden / f"stopped-{sig.name}"
    driver = _driver(root, "--only", "01", address=c.address)
    try:
        deadline = time.time() + 300
        while driver.poll() is None and time.time() < deadline and not c.trials_anywhere():
            time.sleep(0.2)
        assert driver.poll() is None and c.trials_anywhere(), "no trial started on the cluster"
        time.sleep(2.0)  # mid-trial
        sent = time.time()
        driver.send_signal(sig)
        out, err = driver.communicate(timeout=60)
        took = time.time() - sent
    finally:
        if driver.poll() is None:
            _kill_tree(driver.pid)
    assert driver.returncode == 128 + sig, err[-3000:]
    lines = [ln for ln in err.splitlines() if ln.startswith("hr: interrupted")]
    assert len(lines) == 1 and "Traceback" not in err, err[-3000:]
    assert took < 15, took
    store = root / "data" / "smoke"

    def snapshot():
        return sorted((str(p.relative_to(store)), p.stat().st_mtime_ns) for p in store.rglob("*"))

    before = snapshot()
    deadline = time.time() + 20
    while time.time() < deadline and c.trials_anywhere():
        time.sleep(0.5)
    assert not c.trials_anywhere(), "the cluster still runs the stopped run's trials"
    time.sleep(3.0)
    assert snapshot() == before  # nothing written after the driver's exit
    assert not [p for p in store.rglob("*") if p.name.startswith((".tmp-", ".stale-"))]


def test_an_unreachable_address_or_a_cluster_without_cpus_is_refused_before_any_work(cluster, tmp_path):
    c, _ = cluster
    t0 = time.time()
    r = run_all(tmp_path / "a", "--executor", "ray", "--ray-address", f"127.0.0.1:{_free_port()}", env=_env(), timeout=60)
    assert r.returncode == 2 and "--ray-address: cannot reach" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert time.time() - t0 < 30
    assert not (tmp_path / "a" / "data").exists()
    bare = Cluster(tmp_path, None)  # a head alone: no CPU anywhere
    try:
        r = run_all(tmp_path / "b", "--executor", "ray", "--ray-address", bare.address, env=_env(), timeout=120)
    finally:
        bare.stop()
    assert r.returncode == 2 and "offers no CPU" in r.stderr, r.stderr[-2000:]
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "b" / "data").exists()
