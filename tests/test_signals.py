"""Stopping a run, as a user, a parent process or a scheduler does: one signal to the driver's pid at a spread
of moments (start-up, housekeeping, papermill's and the kernel's start, the pool's start, training, evaluation,
the report's build), beside a CPU burner. Each stop ends with 128 + the signal (130 SIGINT, 143 SIGTERM, 129
SIGHUP) within seconds, one line, no temporary file and no process of the run left. SIGKILL of the driver
leaves no process either, and the next run stops a dead run's orphans (never a live run's).

The driver logs its phases (``HR_PHASE_LOG``): each signal is sent a set time after a phase began, so the
sweep lands where it should on a loaded machine too, and each test prints where it landed."""

import os
import re
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from conftest import clean_env
from hr.report import housekeeping, paths

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

MARK = "SIGNAL_TEST_RUN"  # in the driver's environment: every process of the run inherits it
STOP_WITHIN_S = 3.0  # the driver's promise is 2 s; margin for a loaded machine
LITTER = re.compile(r"^\.(tmp|stale|running|progress|hr-write-probe)-|\.part$")


def _processes_with(mark: bytes) -> list[int]:
    found = []
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            try:
                with open(f"/proc/{entry.name}/environ", "rb") as fh:
                    env = fh.read()
                with open(f"/proc/{entry.name}/stat") as fh:
                    zombie = fh.read().rsplit(")", 1)[1].split()[0] == "Z"
            except (OSError, IndexError):
                continue
            if mark in env and not zombie:
                found.append(int(entry.name))
    return found


def _as_launched(nohup: bool):
    """The child's stop signals before exec: SIGINT and SIGTERM at their default, SIGHUP ignored under ``nohup``
    else at its default, all three unblocked."""
    stops = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def preexec() -> None:
        for sig in stops:
            signal.signal(sig, signal.SIG_IGN if nohup and sig == signal.SIGHUP else signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, stops)

    return preexec


class Run:
    """A driver started for a test (its own session), with its phase log, its output and its processes."""

    def __init__(self, root: Path, *args: str, env: dict | None = None, nohup: bool = False):
        """``nohup``: started with SIGHUP ignored, as ``nohup`` starts it; otherwise with every stop signal at its
        default and unblocked, whatever this test process inherited (a suite run under ``nohup`` ignores SIGHUP,
        and an ignored disposition survives exec: the driver would rightly leave it ignored)."""
        self.root, self.out = root, root / "out"
        root.mkdir(parents=True, exist_ok=True)
        tag = uuid.uuid4().hex
        self.log, self.stderr_path = root / f"phases-{tag}.log", root / f"stderr-{tag}.txt"
        self.mark = f"{MARK}={tag}\0".encode()
        environ = {**clean_env(), **(env or {}), MARK: tag, "HR_PHASE_LOG": str(self.log)}
        self.t0 = time.time()
        with open(root / f"stdout-{tag}.txt", "w") as out, open(self.stderr_path, "w") as err:
            self.proc = subprocess.Popen([sys.executable, str(paths.REPO_ROOT / "run_all.py"), "--profile", "smoke",
                                          "--output-root", str(self.out), *args], stdout=out, stderr=err, env=environ,
                                         start_new_session=True, preexec_fn=_as_launched(nohup))
        self.sent: float | None = None

    def phases(self) -> list[tuple[float, int, str]]:
        if not self.log.exists():
            return []
        rows = []
        for line in self.log.read_text().splitlines():
            t, pid, text = line.split(" ", 2)
            rows.append((float(t), int(pid), text))
        return rows

    def wait_for(self, pattern: str, timeout: float = 240) -> float:
        """The time the first phase line matching ``pattern`` was written (any process of the run)."""
        deadline = time.time() + timeout
        while time.time() < deadline:
            hits = [t for t, _, text in self.phases() if re.search(pattern, text)]
            if hits:
                return hits[0]
            assert self.proc.poll() is None, f"the run ended ({self.proc.returncode}) before {pattern!r}: {self.stderr()}"
            time.sleep(0.02)
        raise AssertionError(f"no phase {pattern!r} within {timeout} s; phases: {self.phases()[-5:]}")

    def send(self, sig: int) -> None:
        self.sent = time.time()
        os.kill(self.proc.pid, sig)

    def wait(self, timeout: float = 30) -> float:
        """Seconds from the signal to the driver's exit; a driver still running after ``timeout`` fails the test
        with where the signal landed, the phases since, and every thread's stack (the driver dumps them on
        SIGUSR1 under these tests)."""
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.kill(self.proc.pid, signal.SIGUSR1)
            time.sleep(2.0)
            since = [f"{t - (self.sent or self.t0):+.2f} s pid {pid}: {text}" for t, pid, text in self.phases()
                     if t > (self.sent or self.t0)]
            raise AssertionError(f"the driver had not exited {timeout} s after the signal; landed in "
                                 f"[{self.landed()}]; phases since: {since}; stderr: {self.stderr()[-6000:]}") from None
        return time.time() - (self.sent or self.t0)

    def stderr(self) -> str:
        return self.stderr_path.read_text()

    def landed(self) -> str:
        """Where the signal landed: the driver's phase, and what the kernel and its pool had reported last."""
        rows = [r for r in self.phases() if self.sent is None or r[0] <= self.sent]
        driver = [text for _, pid, text in rows if pid == self.proc.pid and not text.startswith(("stage ", "signal"))]
        others = [text for _, pid, text in rows if pid != self.proc.pid or text.startswith("stage ")]
        return f"{driver[-1] if driver else 'interpreter start-up'} | {others[-1] if others else '-'}"

    def processes(self) -> list[int]:
        return _processes_with(self.mark)

    def litter(self) -> list[str]:
        files = [str(p.relative_to(self.out)) for p in self.out.rglob("*") if LITTER.search(p.name)] if self.out.exists() else []
        return files + [str(p) for p in housekeeping.kernels_dir().glob(f"{self.proc.pid}-*")]

    def kill(self) -> None:
        """Whatever the test found: no process of this run outlives it."""
        for _ in range(3):
            for pid in self.processes():
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass
            if self.proc.poll() is None:
                self.proc.kill()
            self.proc.wait()
            time.sleep(0.1)


@pytest.fixture(scope="module")
def burner():
    """Another job using the cores: one busy process (nice 0) for the module's length; it stops by itself."""
    proc = subprocess.Popen([sys.executable, "-c", "import time\nend = time.time() + 300\nwhile time.time() < end:\n    pass"])
    yield proc
    proc.kill()
    proc.wait()


@pytest.fixture
def runs():
    started: list[Run] = []
    yield started
    for run in started:
        run.kill()


def _assert_stopped(run: Run, sig: int, seconds: float) -> None:
    err = run.stderr()
    where = run.landed()
    print(f"{signal.Signals(sig).name} landed in [{where}]: exit {run.proc.returncode} after {seconds:.2f} s")
    assert run.proc.returncode == 128 + sig, (where, err[-3000:])
    assert seconds < STOP_WITHIN_S, (where, seconds)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err and "Exception ignored" not in err, err[-3000:]
    lines = err.strip().splitlines()
    assert [line for line in lines if "interrupted" in line] == lines[-1:], (where, err[-3000:])
    if sig != signal.SIGINT:
        assert f"interrupted by {signal.Signals(sig).name}" in lines[-1]
    exits = [text for _, pid, text in run.phases() if pid == run.proc.pid and text.startswith("exit: ")]
    assert exits == ["exit: threads joined", "exit: atexit done"], (where, exits)
    time.sleep(1.0)  # a process that outlived the driver would be writing by now
    assert run.processes() == [], (where, run.processes())
    assert run.litter() == [], (where, run.litter())


# (signal, the phase to wait for (None: the driver's start), then this many seconds, extra arguments)
SWEEP = [
    ("SIGINT", r"^arguments$", 0.02, ()),  # start-up: the arguments, the profile
    ("SIGTERM", r"^simulator step$", 0.1, ()),  # start-up: the simulator step measured for --plan's prices
    ("SIGTERM", r"^reference$", 0.0, ()),  # start-up: the reference file's validation
    ("SIGTERM", r"^housekeeping$", 0.0, ()),  # dead runs' processes and files
    ("SIGTERM", r"^build phase$", 0.3, ()),  # the build phase's thread importing the pipeline
    # a notebook that the build phase has nothing to build for (06): its kernel starts at once
    ("SIGINT", r"^notebook 06", 0.4, ("--only", "06")),  # papermill's import, the kernel's start
    ("SIGTERM", r"^kernel started", 0.5, ("--only", "06")),  # ipykernel and the notebook's first cells
    ("SIGINT", r"^pool of", 0.0, ()),  # pool workers being spawned (the build phase's)
    ("SIGTERM", r"^pool of", 1.5, ()),  # pool workers importing torch, about to take their trials
    ("SIGHUP", r"^stage controllers/", 1.0, ()),  # training (the terminal closed)
    ("SIGINT", r"^report$", 0.4, ("--only", "07")),  # the report's build
]


@pytest.mark.parametrize("name, after, delay, args", SWEEP,
                         ids=[f"{s}-{(a or 'start').strip('^$')}+{d}" for s, a, d, _ in SWEEP])
def test_a_signal_stops_the_run_with_one_line_and_nothing_left(burner, runs, tmp_path, name, after, delay, args):
    sig = getattr(signal, name)
    run = Run(tmp_path, *args)
    runs.append(run)
    began = run.wait_for(after) if after else run.t0
    time.sleep(max(0.0, began + delay - time.time()))
    run.send(sig)
    _assert_stopped(run, sig, run.wait())


def test_under_nohup_a_sighup_changes_nothing(burner, runs, tmp_path):
    """``nohup python run_all.py``: SIGHUP stays ignored (the run goes on, nothing logged); SIGTERM still stops it."""
    run = Run(tmp_path, nohup=True)
    runs.append(run)
    began = run.wait_for(r"^stage controllers/")
    time.sleep(max(0.0, began + 1.0 - time.time()))
    run.send(signal.SIGHUP)
    time.sleep(3.0)
    assert run.proc.poll() is None, run.stderr()[-3000:]
    assert not [text for _, _, text in run.phases() if text.startswith(("signal", "stopping"))], run.phases()[-5:]
    run.send(signal.SIGTERM)
    _assert_stopped(run, signal.SIGTERM, run.wait())


def test_a_driver_asked_where_it_is_dumps_its_threads_and_still_stops(burner, runs, tmp_path):
    """What a stop test reports when a driver does not exit: SIGUSR1 writes every thread's stack to stderr and
    changes nothing else (the run then stops as any other)."""
    run = Run(tmp_path, "--only", "06")
    runs.append(run)
    run.wait_for(r"^kernel started")
    os.kill(run.proc.pid, signal.SIGUSR1)
    deadline = time.time() + 10
    while "most recent call first" not in run.stderr() and time.time() < deadline:
        time.sleep(0.05)
    dump = run.stderr()
    assert "most recent call first" in dump and "hr/report/cli.py" in dump, dump[-3000:]
    assert dump.count("Thread 0x") + dump.count("Current thread 0x") >= 2, dump[-3000:]  # main + papermill's
    run.send(signal.SIGTERM)
    _assert_stopped(run, signal.SIGTERM, run.wait())


def test_the_simulator_step_is_measured_before_any_worker_starts(burner, runs, tmp_path):
    # measured beside busy workers, the step came out 1.7x slow and --plan's prices with it
    run = Run(tmp_path)
    runs.append(run)
    pool = run.wait_for(r"^pool of")
    for phase in ("simulator step", "compute unit"):  # and the compute probe, for the same reason
        measured = [t for t, _, text in run.phases() if text == phase]
        assert measured and measured[0] < pool, run.phases()[:12]
    run.send(signal.SIGTERM)
    _assert_stopped(run, signal.SIGTERM, run.wait())


def test_sigkill_leaves_no_process_and_the_next_run_stops_orphans_and_resumes(burner, runs, tmp_path):
    # a driver killed without warning mid-training: its kernel and pool workers die with it
    first = Run(tmp_path / "first")
    runs.append(first)
    first.wait_for(r"^stage controllers/")
    time.sleep(1.0)
    assert first.processes(), "no kernel or worker was running"
    first.send(signal.SIGKILL)
    first.wait()
    deadline = time.time() + 5
    while time.time() < deadline and first.processes():
        time.sleep(0.1)
    assert first.processes() == [], "processes of the killed run still alive after 5 s"
    # a live orphan of a dead run (as a kernel or worker of a driver killed on a machine without
    # PR_SET_PDEATHSIG would be), and a process of a live run (this test's): the next run stops the first only
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    sleeper = [sys.executable, "-c", "import time; time.sleep(120)"]
    reports = first.out / "reports" / "smoke"
    orphan = subprocess.Popen(sleeper, env={**clean_env(), "HR_PROGRESS_FILE": str(reports / f".progress-{dead.pid}.jsonl")})
    live = subprocess.Popen(sleeper, env={**clean_env(), "HR_PROGRESS_FILE": str(reports / f".progress-{os.getpid()}.jsonl")})
    try:
        second = Run(tmp_path / "first")  # the same output root: it resumes, and goes on to the evaluation
        runs.append(second)
        second.wait_for(r"^stage evaluate", timeout=300)
        time.sleep(0.5)
        second.send(signal.SIGTERM)
        seconds = second.wait()
        assert orphan.wait(timeout=5) == -signal.SIGKILL and live.poll() is None
        err = second.stderr()
        assert re.search(rf"stopped \d+ process\(es\) still running for run\(s\) whose driver is gone "
                         rf"\(driver pid [^)]*\b{dead.pid}\b", err), err[-2000:]
        assert "removed" in err and "left by runs that no longer exist" in err  # what the killed run was building
        _assert_stopped(second, signal.SIGTERM, seconds)
    finally:
        for proc in (orphan, live):
            proc.kill()
            proc.wait()
