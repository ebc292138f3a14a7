"""The report's pipeline, declared once: every stage, what it needs, its jobs and what it yields.

A :class:`Stage` names the report section (notebook) it belongs to, the stages whose results it needs,
how to make its jobs from the run's context and those results (the profile values each job reads are in
its job factory in ``hr.report.sections``), and how to turn the jobs' artifacts into the result later stages and
the notebooks use. Three readers walk the same declaration:

- :func:`build`: the notebooks ask for a stage's result; what it needs is resolved first, every stage's
  jobs run on the executor (in parallel workers, one core each; a timing job interleaves every configuration
  it compares within each of its runs, so a neighbour on the other core slows both sides of a ratio alike);
- :func:`plan` (``run_all.py --plan``): nothing runs; each job's artifact is looked up, or given the key it
  will have, so downstream keys are exact, and its estimated cost is listed;
- :func:`load_cached`: the benchmarks take trained controllers and world models from the cache, never
  building anything.

A new job is one entry in :data:`STAGES` (and its factory); a new profile value reaches the jobs through
the factory that reads it.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Sequence

import pandas as pd

from .context import Context
from .jobs import Stage, run_job
from .sections import contact as s9
from .sections import controllers as s1
from .sections import engine as s4
from .sections import fidelity as s5
from .sections import hybrid as s3
from .sections import hybrid_training as s8
from .sections import simulators as s10
from .sections import world_models as s2
from .store import Artifact, Store, cached

# every stage of the report, in the sections' order (a stage's needs come before it); each section declares its own
STAGES: tuple[Stage, ...] = (*s1.STAGES, *s2.STAGES, *s3.STAGES, *s4.STAGES, *s5.STAGES, *s8.STAGES, *s9.STAGES,
                               *s10.STAGES)
BY_NAME = {s.name: s for s in STAGES}

Runner = Callable[[Context, Stage, Sequence], list]


def resolve(ctx: Context, names: Sequence[str], runner: Runner, done: dict[str, Any] | None = None) -> dict:
    """The results of the stages ``names`` (and of everything they need), their jobs run by ``runner``;
    ``done``: results already in hand (not recomputed), where the new ones are added."""
    done = {} if done is None else done

    def get(name: str):
        if name not in done:
            if name not in BY_NAME:
                raise KeyError(f"stage: unknown {name!r}; stages: {', '.join(BY_NAME)}")
            stage = BY_NAME[name]
            up = {n: get(n) for n in stage.needs}
            jobs = list(stage.jobs(ctx, up))
            done[name] = stage.collect(ctx, jobs, runner(ctx, stage, jobs), up)
        return done[name]

    return {n: get(n) for n in names}


def _unique(jobs: Sequence) -> tuple[list, list[int]]:
    """Jobs with one entry per artifact key (the same artifact asked twice is built once), and for each
    job the index of its representative."""
    first: dict[str, int] = {}
    unique, index = [], []
    for job in jobs:
        key = job.spec.key
        if key not in first:
            first[key] = len(unique)
            unique.append(job)
        index.append(first[key])
    return unique, index


def build_runner(ctx: Context, stage: Stage, jobs: Sequence) -> list:
    """Run a stage's jobs on the executor, ``run.workers`` at once."""
    from . import costs
    from .executor import map_trials, worker_count

    unique, index = _unique(jobs)
    order = sorted(range(len(unique)), key=lambda i: -unique[i].cost) if stage.longest_first else list(range(len(unique)))
    workers = worker_count(ctx.cfg.run.workers)
    started, t0 = time.time(), time.perf_counter()
    arts = map_trials(run_job, [unique[i] for i in order], workers, label=stage.label, cached=cached, run=ctx.run)
    costs.record(stage.section, stage.name, [unique[i] for i in order], arts, started, time.perf_counter() - t0,
                 min(workers, len(unique)) or 1)
    by_position = {order[k]: a for k, a in enumerate(arts)}
    return [by_position[i] for i in index]


def build(ctx: Context, name: str) -> Any:
    """Stage ``name``'s result (:data:`STAGES`), building what is missing: the notebooks' entry point. The
    results are kept on ``ctx`` (:attr:`hr.report.context.Context.results`), so what several calls need is resolved once."""
    return resolve(ctx, [name], build_runner, ctx.results)[name]


def closure(names: Sequence[str]) -> list[str]:
    """``names`` and every stage they need, in the order of :data:`STAGES`."""
    wanted: set[str] = set()

    def visit(name: str) -> None:
        if name not in BY_NAME:
            raise KeyError(f"stage: unknown {name!r}; stages: {', '.join(BY_NAME)}")
        if name not in wanted:
            wanted.add(name)
            for n in BY_NAME[name].needs:
                visit(n)

    for n in names:
        visit(n)
    return [s.name for s in STAGES if s.name in wanted]


def downstream(names: Sequence[str]) -> dict[str, int]:
    """Per stage of ``names``, how many of them need it, directly or not: the build phase's priority (a
    stage that others wait for goes first; one nothing waits for fills the gaps)."""
    names = list(names)
    below = {n: set() for n in names}
    for n in names:  # STAGES order: a stage's needs come before it
        for m in BY_NAME[n].needs:
            if m in below:
                below[m].add(n)
    for n in reversed(names):
        for m in list(below[n]):
            below[n] |= below[m]
    return {n: len(v) for n, v in below.items()}


def build_all(ctx: Context, names: Sequence[str]) -> dict[str, Any]:
    """Build the stages ``names`` and everything they need side by side, the way ``run_all.py`` runs a
    report before its notebooks: one set of workers (``run.workers``, one core each) for every stage; a
    stage's jobs start as soon as the stages it needs are collected, while other stages' jobs still run,
    so no core waits for the last job of a stage. Among the jobs ready, those of the stages most others wait
    for go first, then the longest (``Job.cost``); an artifact two stages ask for is built once. The notebooks
    then find every artifact in the store. Each stage's cost line (:mod:`hr.report.costs`) says what it built: wall
    seconds from its first job's start to its last job's end (stages overlap), CPU seconds of its builds.

    A stage whose jobs cannot be made (a setting a notebook reports, e.g. section 5 without the Markov
    models) is left to its notebook, with the stages that need it; a job that fails stops the build and
    raises. Returns the collected results."""
    from concurrent.futures import FIRST_COMPLETED, wait

    from . import costs, housekeeping, progress
    from .executor import Pools, shutdown, slots

    order = closure(names)
    weight = downstream(order)
    workers = slots(ctx.run, ctx.cfg.run.workers)  # local: cores here; ray: the cluster's CPUs
    pools = Pools(workers, ctx.run)
    done: dict[str, Any] = {}
    skipped: set[str] = set()
    state: dict[str, dict] = {}
    queue: list[tuple[str, int]] = []  # (stage, position in its unique jobs)
    running: dict[Any, str] = {}  # future -> artifact key
    waiting: dict[str, list[tuple[str, int]]] = {}  # artifact key -> every (stage, position) that needs it
    got: dict[str, Artifact] = {}  # artifact key -> its artifact, once delivered
    built_by: dict[str, str] = {}  # artifact key -> the stage that built it
    made: dict[str, Artifact] = {}  # artifact key -> what its build made
    t_all, since = time.perf_counter(), time.time()

    def finish(name: str) -> None:
        st = state[name]
        stage = BY_NAME[name]
        arts = [st["arts"][i] for i in st["index"]]
        done[name] = stage.collect(ctx, st["jobs"], arts, st["up"])
        keys = {j.spec.key for j in st["unique"] if built_by.get(j.spec.key) == name and j.spec.key in made}
        wall = time.perf_counter() - st["t0"] if st["t0"] is not None else 0.0  # from its first job's start
        costs.record(stage.section, name, st["unique"], st["arts"], st["started"], wall,
                     min(workers, len(st["unique"])) or 1, built=keys)

    def start(name: str) -> None:
        stage = BY_NAME[name]
        up = {n: done[n] for n in stage.needs}
        try:
            jobs = list(stage.jobs(ctx, up))
        except Exception as e:  # the notebook raises it, with its own message
            progress.notice(f"build phase: stage {name} left to its notebook ({type(e).__name__}: {e})")
            skipped.add(name)
            return
        unique, index = _unique(jobs)
        st = state[name] = {"jobs": jobs, "unique": unique, "index": index, "up": up, "arts": [None] * len(unique),
                            "left": 0, "started": time.time(), "t0": None}
        for i, job in enumerate(unique):
            found = cached(job)
            if found is not None:
                st["arts"][i] = found
            else:
                st["left"] += 1
                queue.append((name, i))
        progress.report(stage.label, len(unique) - st["left"], len(unique))
        if not st["left"]:
            finish(name)

    def give(name: str, i: int, art) -> None:
        st = state[name]
        st["arts"][i] = art
        st["left"] -= 1
        progress.report(BY_NAME[name].label, len(st["unique"]) - st["left"], len(st["unique"]))
        if not st["left"]:
            finish(name)

    def deliver(key: str, art) -> None:
        # built here, in this phase (not found made by another run on the same store meanwhile): its cost counts
        if float(art.manifest.get("created_unix", 0.0)) >= since:
            made[key] = art
        got[key] = art
        for name, i in waiting.pop(key):
            give(name, i, art)

    def submit_ready() -> None:
        queue.sort(key=lambda q: (-weight[q[0]], -float(state[q[0]]["unique"][q[1]].cost)))
        while queue and len(running) < workers:
            if housekeeping.stopping():
                return  # a stop signal: the driver is killing this run's workers; nothing new starts
            name, i = queue.pop(0)
            st = state[name]
            job = st["unique"][i]
            key = job.spec.key
            if st["t0"] is None:
                st["t0"] = time.perf_counter()
            if key in got:  # another stage's job built it already in this phase
                give(name, i, got[key])
                continue
            if key in waiting:  # asked for by another stage too, and building: built once
                waiting[key].append((name, i))
                continue
            waiting[key] = [(name, i)]
            built_by[key] = name
            fut = pools.submit(run_job, job)
            running[fut] = key

    try:
        while True:
            for name in order:
                if name not in state and name not in skipped:
                    if any(n in skipped for n in BY_NAME[name].needs):
                        skipped.add(name)
                    elif all(n in done for n in BY_NAME[name].needs):
                        start(name)
            submit_ready()
            if not running:  # the pass above started every stage whose needs are in (STAGES is in order)
                if all(n in done or n in skipped for n in order):
                    break
                raise RuntimeError("build phase: stages wait with nothing running: "
                                   + ", ".join(n for n in order if n not in done and n not in skipped))
            finished, _ = wait(list(running), timeout=0.5, return_when=FIRST_COMPLETED)
            for fut in finished:
                deliver(running.pop(fut), fut.result())  # re-raises a worker's exception here
    except BaseException:
        shutdown(kill=True)
        raise
    # the workers end with the thread that started them (PR_SET_PDEATHSIG is per thread, and run_all.py builds
    # in a thread of its own): close the pools now, while it lives, rather than leave them broken
    shutdown()
    estimates = [(n, BY_NAME[n].needs, [costs.estimate(j) for j in state[n]["unique"]
                                        if built_by.get(j.spec.key) == n and j.spec.key in made])
                 for n in order if n in state]
    loaded = sum(len(st["unique"]) for st in state.values()) - len(made)
    progress.cost({"section": "all", "stage": "build phase", "artifacts_built": len(made), "artifacts_loaded": loaded,
                   "wall_s": round(time.perf_counter() - t_all, 3),
                   "cpu_s": round(sum(a.cpu_time_s for a in made.values()), 3),
                   "build_wall_s": round(sum(a.wall_time_s for a in made.values()), 3),
                   "plan_core_s": round(sum(sum(c) for _, _, c in estimates), 1),
                   "plan_wall_s": round(costs.schedule(estimates, workers, weight), 1), "workers": workers,
                   **costs.factor_columns(bool(made))})
    return done


def plan(ctx: Context) -> pd.DataFrame:
    """Every job of every stage: section, stage, artifact, whether it is cached, its estimated core-seconds
    (0 when cached). Builds nothing."""
    from . import costs

    store: Store = ctx.store
    rows: list[dict] = []
    planned: set[str] = set()  # an artifact two stages ask for is built once

    def planner(ctx: Context, stage: Stage, jobs: Sequence) -> list:
        unique, index = _unique(jobs)
        arts = []
        for job in unique:
            spec = job.spec
            found = store.lookup(spec)
            arts.append(found or store.planned(spec))
            again = spec.key in planned
            planned.add(spec.key)
            rows.append({"section": stage.section, "stage": spec.stage, "pipeline_stage": stage.name,
                         "artifact": f"{spec.label}-{spec.key}",
                         "cached": found is not None,
                         "estimated_core_s": 0.0 if found or again else costs.estimate(job)})
        return [arts[i] for i in index]

    done = resolve(ctx, [s.name for s in STAGES if s.name != "fidelity"], planner)
    if done["validation"].markov:  # section 5 needs the Markov world models; without them it is left out
        resolve(ctx, ["fidelity"], planner, done)
    return pd.DataFrame(rows, columns=["section", "stage", "pipeline_stage", "artifact", "cached", "estimated_core_s"])


def plan_jobs(ctx: Context, name: str) -> list:
    """The jobs of stage ``name`` as ``--plan`` sees them (upstream artifacts looked up, or given the keys they
    will have), for pricing another budget; builds nothing."""
    store: Store = ctx.store
    captured: dict[str, list] = {}

    def planner(ctx: Context, stage: Stage, jobs: Sequence) -> list:
        unique, index = _unique(jobs)
        arts = [store.lookup(j.spec) or store.planned(j.spec) for j in unique]
        if stage.name == name:
            captured["jobs"] = list(jobs)
        return [arts[i] for i in index]

    resolve(ctx, [name], planner)
    return captured["jobs"]


def from_cache(ctx: Context, name: str):
    """Stage ``name``'s result from ``ctx``'s cache alone, or None where an artifact of it is missing (nothing is
    built: a notebook that reads another section's runs when they are there)."""
    from .store import ArtifactMissing

    try:
        return load_cached(Context(ctx.cfg, Store(ctx.store.root, cache_only=True), ctx.run), [name])[name]
    except ArtifactMissing:
        return None


def load_cached(ctx: Context, names: Sequence[str]) -> dict:
    """Stage results from the cache only (``ctx``'s store must be cache-only): a missing artifact is an
    :class:`hr.report.store.ArtifactMissing` naming it."""
    if not ctx.store.cache_only:
        raise ValueError("ctx: load_cached needs a cache-only store (Context.create(..., cache_only=True))")
    return resolve(ctx, names, lambda ctx, stage, jobs: [j.run() for j in jobs])
