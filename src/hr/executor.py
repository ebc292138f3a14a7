"""Independent trials: one interface, a local process pool by default.

``map_trials(fn, jobs)`` runs ``fn(job)`` for every job and returns the results in order. ``fn`` must be a
module-level function (it is pickled to the workers) and each job should build or load its own cached
artifact, so a run that was killed resumes where it stopped. Workers are fresh ``spawn`` processes with
one torch thread each (SB3's advice for small MLP policies on CPU).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Callable, Sequence

from . import progress


def worker_count(requested: int) -> int:
    """``requested`` workers, 0 meaning every core this process may use."""
    if requested > 0:
        return requested
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _init_worker(env: dict[str, str]) -> None:
    os.environ.update(env)
    import torch

    torch.set_num_threads(1)


def map_trials(fn: Callable[[Any], Any], jobs: Sequence[Any], workers: int = 0, label: str = "trials") -> list[Any]:
    """Run ``fn`` over ``jobs`` in parallel worker processes; results in job order.

    With one worker (or one job) everything runs in this process, which keeps tracebacks simple.
    """
    n = min(worker_count(workers), len(jobs))
    if n <= 1:
        results = []
        for i, job in enumerate(jobs):
            results.append(fn(job))
            progress.report(label, i + 1, len(jobs))
        return results
    env = {k: v for k, v in os.environ.items() if k.startswith("HR_")}
    results: list[Any] = [None] * len(jobs)
    bar = None
    if not progress.enabled():
        from tqdm import tqdm  # plain tqdm: the widget version leaves HBox(...) in static HTML

        bar = tqdm(total=len(jobs), desc=label, file=sys.stderr, mininterval=2.0)
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_init_worker, initargs=(env,)) as pool:
        futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
        done = 0
        for fut in as_completed(futures):
            results[futures[fut]] = fut.result()  # re-raises a worker's exception here
            done += 1
            progress.report(label, done, len(jobs))
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    return results
