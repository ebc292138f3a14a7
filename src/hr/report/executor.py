"""Independent trials: one interface, a local process pool by default, Ray as an option.

``map_trials(fn, jobs)`` runs ``fn(job)`` for every job and returns the results in order. ``fn`` must be a
module-level function (it is pickled to the workers) and each job should build or load its own cached
artifact, so a run that was killed resumes where it stopped. Workers have one torch thread each (SB3's
advice for small MLP policies on CPU).

The executor is the run's (``run: hr.report.runenv.RunSettings``, from ``run_all.py --executor``): ``local``
(default; fresh ``spawn`` processes, as many as ``run.workers``) or ``ray`` (``pip install -e .[ray]``; each
trial a Ray task on the cluster at ``run.ray_address``, or on a local one). Workers are told the run's
settings as environment variables (:meth:`~hr.report.runenv.RunSettings.variables`). The executor never changes
results: a trial's seeds come from its job. With Ray on several machines the output root must be on storage they all share.
"""

from __future__ import annotations

import atexit
import multiprocessing as mp
import os
import sys
import threading
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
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
    os.environ.update(env)  # spawn children start from this process's environment; this adds the job's mode
    numerics.use(env.get(numerics.ENV) or numerics.mode())  # before the first matrix product
    import torch

    torch.set_num_threads(1)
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
    Safe from two threads at once (a failed build phase's thread and the exit handler)."""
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
    """Local worker pools for a scheduler that submits trials one at a time (:func:`hr.report.pipeline.build_all`):
    ``submit(fn, job)`` sends the job to the pool of its numerical mode (:func:`job_mode`), each pool
    ``workers`` processes; the caller keeps at most ``workers`` trials in flight over all of them."""

    def __init__(self, workers: int, run: RunSettings | None = None):
        self.workers = max(1, int(workers))
        self.run = run if run is not None else RunSettings()

    def submit(self, fn: Callable[[Any], Any], job: Any):
        return _submit(_pool(self.workers, _worker_env(self.run, job_mode(job))), fn, job)


def _submit(pool: ProcessPoolExecutor, fn: Callable[[Any], Any], job: Any):
    """``pool.submit(fn, job)``, which may spawn a worker, as a start of a process of the run
    (:func:`hr.report.housekeeping.starting`): refused once a stop signal arrived, and a stop waits for a spawn under way,
    so that the new worker is already a child when the driver kills its children. A worker spawned just after
    that kill would run its trial to the end, and the interpreter's exit waits for the pool's running trials."""
    with housekeeping.starting("trial"):
        return pool.submit(fn, job)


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
        _one_thread()  # as in a worker: MKL's reproducibility needs a fixed thread count
        for i in todo:
            results[i] = fn(jobs[i])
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
        futures[_submit(pools[job_mode(jobs[i])], fn, jobs[i])] = i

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


def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)


def _ray_call(fn, job, env):
    os.environ.update(env)
    numerics.use(env.get(numerics.ENV) or numerics.mode())
    import torch

    numerics.check()

    torch.set_num_threads(1)
    return fn(job)


def _map_ray(fn, jobs, workers: int, label: str, run: RunSettings) -> list[Any]:
    import ray

    if not ray.is_initialized():
        address = run.ray_address
        kwargs = {"address": address} if address else {"num_cpus": workers}
        # MKL reads MKL_CBWR once, before its first call: Ray's worker processes get it when they start
        ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False, **kwargs)
    remote = ray.remote(num_cpus=1)(_ray_call)
    # a worker process per numerical mode: Ray starts separate workers for separate runtime environments
    refs = [remote.options(runtime_env={"env_vars": _worker_env(run, job_mode(job))})
            .remote(fn, job, _worker_env(run, job_mode(job))) for job in jobs]
    pending, done = list(refs), 0
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        done += len(ready)
        progress.report(label, done, len(jobs))
    return ray.get(refs)
