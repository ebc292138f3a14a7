"""Independent trials: one interface, a local process pool by default, Ray as an option.

``map_trials(fn, jobs)`` runs ``fn(job)`` for every job and returns the results in order. ``fn`` must be a
module-level function (it is pickled to the workers) and each job should build or load its own cached
artifact, so a run that was killed resumes where it stopped. Workers have one torch thread each (SB3's
advice for small MLP policies on CPU).

The executor is the run's (``run: hr.report.runenv.RunSettings``, from ``run_all.py --executor``): ``local``
(default; fresh ``spawn`` processes, as many as ``run.workers``) or ``ray`` (``pip install -e .[ray]``; each
trial a Ray task on the cluster at ``run.ray_address``, or on a local one). Workers are told the run's
settings as environment variables (:meth:`~hr.report.runenv.RunSettings.variables`). The executor never changes
results: a trial's seeds come from its job.

With Ray, no file system is shared: the upstream artifacts a trial reads travel to its worker as bytes (through
Ray's object store, each once), the worker builds into a temporary store of its own and sends the artifact's
files back, and the driver writes them into the store atomically (:meth:`hr.report.store.Store.put_files`).
Only the driver's process writes into the store. A trial whose worker or node is lost runs again on the nodes
left, up to :data:`RAY_RETRIES` times (counted in ``run_costs.csv``); a trial that fails with an error of its
own is not retried: it stops the run with one line naming the trial and the cause (:class:`TrialFailed`), its
traceback in the log file the line names (:func:`failure_log`), as the local pool's trials do.
"""

from __future__ import annotations

import atexit
import dataclasses
import functools
import multiprocessing as mp
import os
import shutil
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, Callable, Sequence

from .. import numerics
from . import housekeeping, progress, runenv
from .runenv import RunSettings

EXECUTORS = ("local", "ray")


def check_executor(name: str) -> None:
    """Refuse an executor that cannot run here, before any work starts."""
    if name not in EXECUTORS:
        raise ValueError(f"--executor: unknown {name!r}; allowed: {', '.join(EXECUTORS)}")
    if name == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ValueError("--executor: ray is not installed; install the extra with pip install -e .[ray]") from None


def worker_count(requested: int) -> int:
    """``requested`` workers, 0 meaning every core this process may use."""
    if requested > 0:
        return requested
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _worker_env(run: RunSettings, mode: str | None = None) -> dict[str, str]:
    """What a worker must be told: the run's settings, and the numerical setting of ``mode`` (default: this
    process's)."""
    return {**{k: v for k, v in run.variables().items() if v is not None}, **numerics.environment(mode)}


def _init_worker(env: dict[str, str], parent: int | None = None) -> None:
    """A pool worker's first steps; ``parent``: the pid of the process that made the pool."""
    import signal

    # first, before the imports below (seconds on a busy machine): a worker whose parent died while it was
    # starting would otherwise take the trials already queued to it and run them orphaned
    _exit_with_parent(parent)
    # Ctrl-C and a kernel's shutdown reach the whole process group: the parent decides (it cancels the pool),
    # a worker must not print a KeyboardInterrupt traceback of its own; it ends with its parent (above)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.update({**env, **numerics.ONE_THREAD})  # spawn children start from this process's environment; this adds
    numerics.use(env.get(numerics.ENV) or numerics.mode())  # the job's mode; before the first matrix product
    numerics.one_thread()
    numerics.check()


def job_mode(job: Any) -> str:
    """The numerical mode a job needs: its own ``numerics`` attribute, else this process's."""
    return getattr(job, "numerics", None) or numerics.mode()


def _exit_with_parent(parent: int | None = None) -> None:
    """A worker of a killed notebook kernel or driver would otherwise compute on, orphaned: on Linux ask
    the kernel to end it with its parent; elsewhere, a thread that watches the parent. ``parent``: the pid
    it must have (the pool's maker, known before this process started), default its parent now; a worker
    whose parent is already another one (it was orphaned while it started) exits at once."""
    if parent is not None and os.getppid() != parent:
        os._exit(1)
    parent = parent if parent is not None else os.getppid()
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        if os.getppid() != parent:  # the parent died before the call
            os._exit(1)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        import threading
        import time

        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(1.0)
            os._exit(1)

        threading.Thread(target=watch, daemon=True).start()


_POOLS: dict[tuple, ProcessPoolExecutor] = {}


def _pool(n: int, env: dict[str, str]) -> ProcessPoolExecutor:
    """One pool per (size, environment) in a process, kept between calls (workers keep their imports). Jobs
    of another numerical mode get a pool of their own, since MKL's mode is fixed once a process computes."""
    sig = (n, tuple(sorted(env.items())))
    if sig not in _POOLS:
        for other in [k for k in _POOLS if k[1] == sig[1]]:  # the same environment at another size: renew
            _POOLS.pop(other).shutdown(wait=True, cancel_futures=True)
        ctx = mp.get_context("spawn")
        _POOLS[sig] = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_init_worker,
                                          initargs=(env, os.getpid()))
        runenv.log_phase(f"pool of {n} started")
    return _POOLS[sig]


_SHUTTING = threading.Lock()


def shutdown(kill: bool = False) -> None:
    """Close every pool; ``kill``: end running trials now (an interrupted or failed map), else let them end.
    Safe from two threads at once (a failed build phase's thread and the exit handler). Ray's trials: with
    ``kill``, every pending and running task is cancelled (forced) and nothing more is written into the store."""
    while _RAY_POOLS:
        with _SHUTTING:
            if not _RAY_POOLS:
                break
            ray_pool = _RAY_POOLS.pop()
        ray_pool.close(kill)
    while True:
        with _SHUTTING:
            if not _POOLS:
                return
            pool = _POOLS.popitem()[1]
        if kill:
            for proc in list(getattr(pool, "_processes", {}).values()):
                proc.terminate()
        pool.shutdown(wait=True, cancel_futures=True)


atexit.register(shutdown)


class Pools:
    """Worker pools for a scheduler that submits trials one at a time (:func:`hr.report.pipeline.build_all`):
    ``submit(fn, job)`` sends the job to the local pool of its numerical mode (:func:`job_mode`), each pool
    ``workers`` processes, or with ``run.executor == "ray"`` to the Ray cluster (:class:`RayTrials`); the caller
    keeps at most ``workers`` trials in flight over all of them (:func:`slots`)."""

    def __init__(self, workers: int, run: RunSettings | None = None):
        self.workers = max(1, int(workers))
        self.run = run if run is not None else RunSettings()

    def submit(self, fn: Callable[[Any], Any], job: Any):
        if self.run.executor == "ray":
            return _ray_pool(self.run, self.workers).submit(fn, job)
        return _submit(_pool(self.workers, _worker_env(self.run, job_mode(job))), functools.partial(_guarded, fn), job)


def slots(run: RunSettings, requested: int) -> int:
    """How many trials a scheduler keeps in flight: ``requested`` (``run.workers``), 0 meaning every core here
    (local) or every CPU the Ray cluster offers (``ray``; connecting to it, or starting a local one)."""
    if run.executor != "ray" or requested > 0:
        return worker_count(requested)
    import ray

    _ray_init(run, worker_count(0))
    return max(1, int(ray.cluster_resources().get("CPU", 0)))


def _submit(pool: ProcessPoolExecutor, fn: Callable[[Any], Any], job: Any):
    """``pool.submit(fn, job)``, which may spawn a worker, as a start of a process of the run
    (:func:`hr.report.housekeeping.starting`): refused once a stop signal arrived, and a stop waits for a spawn under way,
    so that the new worker is already a child when the driver kills its children. A worker spawned just after
    that kill would run its trial to the end, and the interpreter's exit waits for the pool's running trials."""
    with housekeeping.starting("trial"):
        return pool.submit(fn, job)


# --- a failed trial, in one line ---------------------------------------------------------------------------


class TrialFailed(RuntimeError):
    """A trial failed with an error of its own: one line naming the trial and the cause (for an OS error its path
    and the free space there), and the log file that holds its traceback (:func:`failure_log`)."""


class TrialError(Exception):
    """A trial's failure as a Ray worker sends it to the driver, which logs it (the worker may see none of the
    driver's folders): the trial's name, the cause in one line, the traceback."""

    def __init__(self, trial: str, cause: str, tb: str):
        super().__init__(trial, cause, tb)
        self.trial, self.cause, self.tb = trial, cause, tb

    def __str__(self) -> str:
        return f"{self.trial}: {self.cause}"


def _passed_through() -> tuple[type, ...]:
    """Errors that already name their artifact in one line and that callers catch by type (cache-only mode's
    :class:`~hr.report.store.ArtifactMissing`, a job of the wrong numerical mode): not wrapped."""
    from .store import ArtifactMissing

    return (ArtifactMissing, numerics.NumericsError)


def trial_name(job: Any) -> str:
    """``<stage>/<label>`` of a job's artifact, else the job's repr (shortened)."""
    try:
        spec = job.spec
        return f"{spec.stage}/{spec.label}"
    except Exception:  # not a Job: any object map_trials was given
        text = repr(job)
        return text if len(text) <= 80 else text[:77] + "..."


def cause_line(error: BaseException, job: Any = None) -> str:
    """The cause of a failure in one line; for an OS error also the path (the error's, else the job's store) and the
    free space of its file system, and the machine, where it is not this one."""
    text = (f"{type(error).__name__}: {error}".splitlines() or [type(error).__name__])[0]
    if isinstance(error, OSError):
        store = getattr(job, "store", None)
        where = Path(error.filename) if error.filename else (Path(store.root) if store is not None else None)
        if where is not None:
            probe = where
            while not probe.exists() and probe != probe.parent:
                probe = probe.parent
            try:
                usage = shutil.disk_usage(probe)
                free = f"{usage.free / 1e6:.1f} MB free of {usage.total / 1e6:.0f} MB there"
            except OSError as e:
                free = f"free space unknown ({e.strerror})"
            text += f" (path {where}, {free})"
    return text


def failure_log(job: Any) -> Path | None:
    """Where a failed trial's traceback goes: ``reports/<profile>/trial-failures.log`` under the output root of the
    job's store (``<output root>/data/<profile>``); None for a job without a store."""
    store = getattr(job, "store", None)
    if store is None or not hasattr(store, "root"):
        return None
    root = Path(store.root)
    return run_failure_log(root.name, root.parent.parent)


def run_failure_log(profile: str, root: Path) -> Path:
    """``<output root>/reports/<profile>/trial-failures.log``: the tracebacks of a run's failures, one entry each."""
    from . import paths

    return paths.reports_dir(profile, root) / "trial-failures.log"


def log_failure(target: Path | None, name: str, cause: str, tb: str) -> str:
    """Append a failure's traceback to ``target`` (a trial's: :func:`failure_log`; where that cannot be written, or
    None, a file in the system's temporary folder) and say where it went."""
    import socket
    import tempfile

    entry = (f"=== {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())} {name} failed (driver pid "
             f"{os.getpid()} on {socket.gethostname()}): {cause}\n{tb.rstrip()}\n")
    tried = []
    for path in ([target] if target is not None else []) + [Path(tempfile.gettempdir()) / f"hr-trial-failures-{os.getpid()}.log"]:
        existed = path.exists()
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "a") as fh:
                fh.write(entry)
            return f"traceback in {path}" + (f" ({tried[0]})" if tried else "")
        except OSError as e:
            tried.append(f"{path} could not be written: {e.strerror}")
            if not existed:  # made here and left empty or cut short (a full disk): not kept
                try:
                    path.unlink()
                except OSError:
                    pass
    return f"traceback not written ({'; '.join(tried)})"


def _failed(job: Any, name: str, cause: str, tb: str, where: str = "") -> TrialFailed:
    logged = log_failure(failure_log(job), f"trial {name}", cause, tb)
    return TrialFailed(f"trial {name} failed{where}: {cause}; {logged}")


def _guarded(fn: Callable[[Any], Any], job: Any, local: bool = True) -> Any:
    """``fn(job)``; an error of the trial's own becomes one line naming it (:class:`TrialFailed`, its traceback
    logged), or for a Ray worker, which cannot write the driver's log, a :class:`TrialError` the driver logs."""
    import traceback

    try:
        return fn(job)
    except _passed_through():
        raise
    except Exception as e:
        name, cause, tb = trial_name(job), cause_line(e, job), traceback.format_exc()
        if not local:
            import socket

            raise TrialError(name, f"{cause} [on {socket.gethostname()}]", tb) from None
        raise _failed(job, name, cause, tb) from None


def map_trials(fn: Callable[[Any], Any], jobs: Sequence[Any], workers: int = 0, label: str = "trials",
               cached: Callable[[Any], Any] | None = None, run: RunSettings | None = None) -> list[Any]:
    """Run ``fn`` over ``jobs`` in parallel worker processes; results in job order.

    ``run``: the run's settings (executor, Ray address; what workers are told); default an interactive
    session's: local processes.

    ``cached(job)``, if given, returns a job's result when it is already available (a cached artifact) or
    None; such jobs are answered here without starting a worker. With one worker, or one job left, the
    rest runs in this process, which keeps tracebacks simple.
    """
    results: list[Any] = [cached(j) if cached else None for j in jobs]
    todo = [i for i, r in enumerate(results) if r is None]
    done = len(jobs) - len(todo)
    if todo:
        progress.report(label, done, len(jobs))
    n = min(worker_count(workers), len(todo))
    if n == 0:
        return results
    run = run if run is not None else RunSettings()
    if run.executor not in EXECUTORS:
        raise ValueError(f"executor: unknown {run.executor!r}; allowed: {', '.join(EXECUTORS)}")
    if run.executor == "ray" and n > 1:
        for i, r in zip(todo, _map_ray(fn, [jobs[i] for i in todo], n, label, run)):
            results[i] = r
        return results
    here = numerics.describe()["mode"] if todo else None
    local = [i for i in todo if job_mode(jobs[i]) == here]
    if n == 1 and len(local) == len(todo):
        numerics.one_thread()  # as in a worker: MKL's reproducibility needs a fixed thread count
        for i in todo:
            results[i] = _guarded(fn, jobs[i])
            done += 1
            progress.report(label, done, len(jobs))
        return results
    bar = None
    if not progress.enabled():
        from tqdm import tqdm  # plain tqdm: the widget version leaves HBox(...) in static HTML

        bar = tqdm(total=len(jobs), initial=done, desc=label, file=sys.stderr, mininterval=2.0)
    by_mode: dict[str, list[int]] = {}
    for i in todo:
        by_mode.setdefault(job_mode(jobs[i]), []).append(i)
    pools = {mode: _pool(min(n, len(idx)) if len(by_mode) > 1 else n, _worker_env(run, mode))
             for mode, idx in by_mode.items()}
    # at most n trials in flight over all pools, in the order given (longest first where a stage asks): a
    # pool per numerical mode must not put 2n processes on n cores
    pending, futures = list(todo), {}

    def submit_next() -> None:
        i = pending.pop(0)
        futures[_submit(pools[job_mode(jobs[i])], functools.partial(_guarded, fn), jobs[i])] = i

    for _ in range(min(n, len(pending))):
        submit_next()
    try:
        while futures:
            finished, _ = wait(futures, return_when=FIRST_COMPLETED)
            for fut in finished:
                results[futures.pop(fut)] = fut.result()  # re-raises a worker's exception here
                done += 1
                progress.report(label, done, len(jobs))
                if bar is not None:
                    bar.update(1)
                if pending:
                    submit_next()
    except BaseException:
        shutdown(kill=True)
        raise
    finally:
        if bar is not None:
            bar.close()
    return results




# --- Ray ----------------------------------------------------------------------------------------------------

RAY_RETRIES = 3  # a trial whose Ray worker or node is lost runs again on the nodes left, at most this many times
NO_CPU_GRACE_S = 60.0  # trials waiting on a cluster that has offered no CPU this long fail (its nodes are gone)
RAY_CONNECT_TIMEOUT_S = 30.0  # joining a cluster (--ray-address) that takes longer is refused


def check_ray_address(address: str, timeout: float = RAY_CONNECT_TIMEOUT_S) -> str | None:
    """Join the cluster at ``address`` (this process stays connected, for the run's trials) and say what is wrong
    with it in one line, None if nothing: unreachable (a TCP probe of ``host:port``, 5 s), not joined within
    ``timeout``, or no CPU to run a trial on."""
    import re
    import socket

    m = re.fullmatch(r"(?:ray://)?\[?([^\]]+?)\]?:(\d+)", address.strip())
    if m:
        try:
            socket.create_connection((m.group(1), int(m.group(2))), timeout=5.0).close()
        except OSError as e:
            return f"--ray-address: cannot reach {address} ({e.strerror or type(e).__name__}); is a Ray head running there?"
    outcome: list[BaseException | None] = []

    def join() -> None:
        try:
            _ray_init(RunSettings(executor="ray", ray_address=address), 1)
            outcome.append(None)
        except BaseException as e:  # reported below
            outcome.append(e)

    worker = threading.Thread(target=join, daemon=True)  # a thread: ray.init in the main thread takes over SIGTERM
    worker.start()
    worker.join(timeout)
    if not outcome:
        return f"--ray-address: {address} did not answer as a Ray cluster within {timeout:.0f} s"
    if outcome[0] is not None:
        e = outcome[0]
        return f"--ray-address: cannot join {address}: " + (f"{type(e).__name__}: {e}".splitlines() or [""])[0]
    import ray

    cpus = ray.cluster_resources().get("CPU", 0)
    if cpus <= 0:
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        return (f"--ray-address: the cluster at {address} offers no CPU ({len(nodes)} node(s), none with a CPU); "
                f"start worker nodes with ray start --address {address} --num-cpus N")
    return None


def _ray_init(run: RunSettings, workers: int) -> None:
    """Connect this process to the run's cluster (``run.ray_address``), or start a local one of ``workers`` CPUs."""
    import logging

    import ray

    if ray.is_initialized():
        return
    address = run.ray_address
    # no address: a new local instance of ``workers`` CPUs, never one that happens to run on this machine
    kwargs = {"address": address} if address else {"address": "local", "num_cpus": workers}
    log = logging.getLogger("ray")
    level = log.level
    log.setLevel(logging.ERROR)  # ray.init's warning about the SIGTERM handler it leaves alone in a thread
    try:
        # MKL reads MKL_CBWR once, before its first call: Ray's worker processes get it when they start
        ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False, **kwargs)
    finally:
        log.setLevel(level)


@dataclasses.dataclass(frozen=True)
class _Returned:
    """A trial's artifact as a Ray worker sends it back: its folder under the store, its files (manifest included)."""

    rel: str
    files: dict


def _walk(obj: Any, visit: Callable[[Any], Any]) -> Any:
    """``obj`` with every value for which ``visit`` returns something other than None replaced by it, through
    dataclasses, tuples, lists and dicts (a job's fields); an unchanged part stays the same object."""
    new = visit(obj)
    if new is not None:
        return new
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        changes = {}
        for f in dataclasses.fields(obj):
            if f.init:
                value = getattr(obj, f.name)
                moved = _walk(value, visit)
                if moved is not value:
                    changes[f.name] = moved
        return dataclasses.replace(obj, **changes) if changes else obj
    if isinstance(obj, (list, tuple)) and not hasattr(obj, "_fields"):
        items = [_walk(v, visit) for v in obj]
        return type(obj)(items) if any(a is not b for a, b in zip(items, obj)) else obj
    if isinstance(obj, dict):
        items = {k: _walk(v, visit) for k, v in obj.items()}
        return items if any(items[k] is not obj[k] for k in obj) else obj
    return obj


def upstream_artifacts(job: Any) -> list:
    """Every artifact a job holds (the upstream artifacts its build reads), once each, in the order found."""
    from .store import Artifact

    found: dict[str, Artifact] = {}

    def visit(obj):
        if isinstance(obj, Artifact):
            found.setdefault(obj.key, obj)
            return obj
        return None

    _walk(job, visit)
    return list(found.values())


def _relocated(job: Any, store, folders: dict[str, Path]) -> Any:
    """``job`` with its store replaced by ``store`` and each upstream artifact pointed at its copy in ``folders``."""
    from .store import Artifact, Store

    def visit(obj):
        if isinstance(obj, Store):
            return store
        if isinstance(obj, Artifact):
            return Artifact(folders[obj.key], obj.key, obj.manifest) if obj.key in folders else obj
        return None

    return _walk(job, visit)


def _artifact_files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


TRIAL_FOLDER_PREFIX = "hr-trial-"  # a Ray trial's temporary store: <system temporary folder>/hr-trial-<pid>-<random>


def remove_stale_trial_folders(base: Path) -> list[Path]:
    """Remove the temporary stores under ``base`` of trials whose worker process is gone (killed with its node or
    by a forced cancel, so its own clean-up never ran); a folder of a live process is left alone. The removed."""
    removed = []
    for folder in Path(base).glob(f"{TRIAL_FOLDER_PREFIX}*-*"):
        try:
            pid = int(folder.name[len(TRIAL_FOLDER_PREFIX):].split("-", 1)[0])
        except ValueError:
            continue
        try:
            os.kill(pid, 0)
            continue  # alive (or another user's process of that pid): not ours to judge
        except ProcessLookupError:
            pass
        except PermissionError:
            continue
        shutil.rmtree(folder, ignore_errors=True)
        removed.append(folder)
    return removed


def _ray_trial(fn, job, env, *upstream):
    """A trial in a Ray worker, which need not see the driver's disk: the upstream artifacts arrive as bytes
    (``upstream``: (key, (stage folder, artifact folder), files)), the job builds into a temporary store of its
    own, and its artifact's files go back to the driver, which writes them into the store."""
    import tempfile

    os.environ.update({**env, **numerics.ONE_THREAD})
    for name in ("HR_PROGRESS_FILE", "HR_OUTPUT_ROOT"):  # the driver's paths, not this node's
        os.environ.pop(name, None)
    numerics.use(env.get(numerics.ENV) or numerics.mode())
    numerics.check()
    numerics.one_thread()
    from .store import Artifact, Store

    store = getattr(job, "store", None)
    if not isinstance(store, Store):
        return _guarded(fn, job, local=False)
    remove_stale_trial_folders(Path(tempfile.gettempdir()))  # what killed trials on this node left
    tmp = Path(tempfile.mkdtemp(prefix=f"{TRIAL_FOLDER_PREFIX}{os.getpid()}-"))
    try:
        root = tmp / Path(store.root).name
        folders = {}
        for key, (stage_dir, name), files in upstream:
            folder = root / stage_dir / name
            for rel, data in files.items():
                path = folder / rel
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(data)
            folders[key] = folder
        here = Store(root, cache_only=store.cache_only)
        result = _guarded(fn, _relocated(job, here, folders), local=False)
        if isinstance(result, Artifact) and result.path.is_relative_to(root):
            return _Returned(result.path.relative_to(root).as_posix(), _artifact_files(result.path))
        return result
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


_RAY_POOLS: list["RayTrials"] = []
RETRIED: dict[str, int] = {}  # trial (artifact key) -> times it ran again after its Ray worker or node was lost


def retries_of(jobs: Sequence[Any]) -> int:
    """How many times these jobs' trials ran again after a lost Ray worker or node, in this process."""
    total = 0
    for job in jobs:
        try:
            total += RETRIED.get(job.spec.key, 0)
        except Exception:  # not a Job
            continue
    return total


def _ray_pool(run: RunSettings, workers: int) -> "RayTrials":
    for pool in _RAY_POOLS:
        if pool.run == run:
            return pool
    pool = RayTrials(run, workers)
    _RAY_POOLS.append(pool)
    return pool


@dataclasses.dataclass
class _Task:
    fn: Callable
    job: Any
    future: Future
    attempts: int = 0


class RayTrials:
    """Trials as Ray tasks of one CPU: ``submit(fn, job)`` returns a :class:`concurrent.futures.Future` of the
    job's artifact, written into the driver's store by this process (:meth:`hr.report.store.Store.put_files`);
    a thread watches the tasks (a lost worker or node: the trial again, :data:`RAY_RETRIES` times at most; an
    error of its own: :class:`TrialFailed`; no CPU in the cluster for :data:`NO_CPU_GRACE_S`: every waiting
    trial fails, naming one)."""

    def __init__(self, run: RunSettings, workers: int):
        import ray

        _ray_init(run, workers)
        self.run = run
        self._ray = ray
        self._remote = ray.remote(num_cpus=1, max_retries=0)(_ray_trial)  # retried here, counted
        self._blobs: dict[str, Any] = {}
        self._tasks: dict[Any, _Task] = {}
        self._lock, self._writing = threading.Lock(), threading.Lock()
        self._closed = False
        self._no_cpu_since: float | None = None
        self._checked = 0.0
        self._thread = threading.Thread(target=self._watch, name="hr-ray-trials", daemon=True)
        self._thread.start()

    def submit(self, fn: Callable[[Any], Any], job: Any) -> Future:
        with housekeeping.starting("trial"):  # refused once a stop signal came
            task = _Task(fn, job, Future())
            task.future.set_running_or_notify_cancel()
            self._launch(task)
        return task.future

    def _blob(self, art) -> Any:
        """An upstream artifact's files in Ray's object store, put there once per run."""
        if art.key not in self._blobs:
            self._blobs[art.key] = self._ray.put((art.key, (art.path.parent.name, art.path.name),
                                                  _artifact_files(Path(art.path))))
        return self._blobs[art.key]

    def _launch(self, task: _Task) -> None:
        env = _worker_env(self.run, job_mode(task.job))
        blobs = [self._blob(a) for a in upstream_artifacts(task.job)]
        # a worker process per numerical mode: Ray starts separate workers for separate runtime environments
        ref = self._remote.options(runtime_env={"env_vars": env}).remote(task.fn, task.job, env, *blobs)
        with self._lock:
            self._tasks[ref] = task

    def _watch(self) -> None:
        while not self._closed:
            with self._lock:
                refs = list(self._tasks)
            if not refs:
                time.sleep(0.05)
                continue
            try:
                ready, _ = self._ray.wait(refs, num_returns=1, timeout=0.5, fetch_local=False)
                for ref in ready:
                    self._settle(ref)
                self._check_cpus()
            except Exception as e:  # Ray itself failed (the driver lost its cluster): every waiting trial says so
                if self._closed:
                    return
                self._fail_all(f"the Ray cluster failed: {(f'{type(e).__name__}: {e}'.splitlines() or [''])[0]}")
                return

    def _settle(self, ref) -> None:
        ray = self._ray
        with self._lock:
            task = self._tasks.pop(ref, None)
        if task is None or self._closed:
            return
        name = trial_name(task.job)
        try:
            value = ray.get(ref)
        except ray.exceptions.TaskCancelledError:
            task.future.set_exception(TrialFailed(f"trial {name}: cancelled"))
            return
        except ray.exceptions.RayTaskError as e:  # the trial's own error: not retried
            cause = getattr(e, "cause", None)
            if isinstance(cause, TrialError):
                task.future.set_exception(_failed(task.job, cause.trial, cause.cause, cause.tb, " on a Ray worker"))
            elif isinstance(cause, _passed_through()):
                task.future.set_exception(cause)
            else:
                task.future.set_exception(_failed(task.job, name, cause_line(cause or e), str(e), " on a Ray worker"))
            return
        except ray.exceptions.RayError as e:  # its worker or node was lost (or Ray could not run it there)
            why = (f"{type(e).__name__}: {e}".splitlines() or [type(e).__name__])[0]
            if task.attempts < RAY_RETRIES:
                task.attempts += 1
                key = _key(task.job)
                RETRIED[key] = RETRIED.get(key, 0) + 1
                from . import progress

                progress.notice(f"trial {name}: its Ray worker was lost ({why[:160]}); running it again "
                                f"(retry {task.attempts} of {RAY_RETRIES})")
                self._launch(task)
                return
            task.future.set_exception(TrialFailed(
                f"trial {name} failed: its Ray worker was lost {task.attempts + 1} times ({RAY_RETRIES} retries); "
                f"the last time: {why}"))
            return
        try:
            with self._writing:
                if self._closed:  # a stop: nothing more goes into the store
                    return
                result = task.job.store.put_files(value.rel, value.files) if isinstance(value, _Returned) else value
            task.future.set_result(result)
        except Exception as e:  # writing it here (a full disk): one line naming the trial
            import traceback

            task.future.set_exception(_failed(task.job, name, cause_line(e, task.job), traceback.format_exc(),
                                              " while its artifact was written"))

    def _check_cpus(self) -> None:
        now = time.monotonic()
        if now - self._checked < 5.0:
            return
        self._checked = now
        if self._ray.cluster_resources().get("CPU", 0) > 0:
            self._no_cpu_since = None
            return
        self._no_cpu_since = self._no_cpu_since or now
        if now - self._no_cpu_since >= NO_CPU_GRACE_S:
            self._fail_all(f"the Ray cluster has offered no CPU for {NO_CPU_GRACE_S:.0f} s (its worker nodes are gone?)")

    def _fail_all(self, why: str) -> None:
        with self._lock:
            tasks, self._tasks = dict(self._tasks), {}
        for ref in tasks:
            try:
                self._ray.cancel(ref, force=True)
            except Exception:  # already finished or the cluster is gone
                pass
        for task in tasks.values():
            task.future.set_exception(TrialFailed(f"trial {trial_name(task.job)} not run: {why}; {len(tasks)} trial(s) "
                                                  "waited; start worker nodes and run the same command again"))

    def close(self, kill: bool = False) -> None:
        """Stop watching; ``kill``: cancel every pending and running task (forced) first. A write into the store
        under way finishes; none starts afterwards."""
        self._closed = True
        watcher = getattr(self, "_thread", None)
        if watcher is not None and watcher is not threading.current_thread():
            # its ray.wait returns within 0.5 s; Ray shut down under a thread still in it ends the process
            watcher.join(timeout=1.0 if kill else 10.0)
        if self._writing.acquire(timeout=5.0):
            self._writing.release()
        with self._lock:
            tasks, self._tasks = dict(self._tasks), {}
        if kill:
            for ref in tasks:
                try:
                    self._ray.cancel(ref, force=True)
                except Exception:  # finished meanwhile, or the cluster is gone
                    pass
        for task in tasks.values():  # whoever waits for them wakes (running futures cannot be cancelled)
            if not task.future.done():
                task.future.set_exception(TrialFailed(f"trial {trial_name(task.job)}: cancelled (the run stops)"))
        # the local instance this process started: its processes go too (a stop kills them with the driver's other
        # children); not while the watcher may still be in ray.wait
        if not self.run.ray_address and not kill and not (watcher is not None and watcher.is_alive()):
            try:
                self._ray.shutdown()
            except Exception:  # pragma: no cover - already down
                pass


def _key(job: Any) -> str:
    try:
        return job.spec.key
    except Exception:  # not a Job
        return trial_name(job)


def _map_ray(fn, jobs, workers: int, label: str, run: RunSettings) -> list[Any]:
    pool = _ray_pool(run, workers)
    futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
    results: list[Any] = [None] * len(jobs)
    done = 0
    try:
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            for fut in finished:
                results[futures[fut]] = fut.result()
                done += 1
                progress.report(label, done, len(jobs))
    except BaseException:
        shutdown(kill=True)
        raise
    return results
