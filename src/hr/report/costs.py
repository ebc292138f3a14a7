"""Where a run's time went: per stage, artifacts built and loaded, wall and CPU seconds, and ``--plan``'s
estimate beside them (``data/<profile>/tables/run_costs.csv``, and the report header's appendix).

Each stage's runner (:func:`hr.report.pipeline.build_runner`) reports one line when its jobs are done
(:func:`record`): the artifacts it built in this call and those it loaded from the cache, the stage's wall
seconds in the notebook, the CPU seconds of the processes that built its artifacts (each build measures
its own process and the children that ended, whichever process it ran in: the notebook kernel, a pool
worker or a Ray worker; recorded in the artifact's manifest as ``cpu_time_s``) and the core-seconds
``--plan`` estimated for the artifacts built (``Job.cost``). Under ``run_all.py`` the lines travel through
the run's progress file to the driver, which adds each notebook's own wall time and writes the table once
the notebooks are done (:func:`write`); a run that fails or is interrupted leaves the last table as it was.
"""

from __future__ import annotations

import functools
import io
import math
import time
from pathlib import Path
from typing import Any, Sequence

import pandas as pd

from . import progress

COLUMNS = ["section", "stage", "artifacts_built", "artifacts_loaded", "wall_s", "cpu_s", "build_wall_s",
           "plan_core_s", "plan_wall_s", "workers", "simulator_factor", "compute_factor", "retries", "measured_over_plan"]
# simulator_factor, compute_factor: what --plan scaled the built jobs' simulator and other shares by
# (:func:`machine_factors`; NO_RATIO where nothing was built); retries: how many of its trials ran again after their
# Ray worker or node was lost (hr.report.executor.RAY_RETRIES; 0 on the local pool)


SIMULATOR_STEP_VARIABLE = "HR_SIMULATOR_STEP_S"  # this machine's PyBullet step, measured once per run (estimate)


@functools.cache
def simulator_step_s() -> float:
    """This machine's PandaReach step through the robot directly (seconds; the fast loops' step, which
    :data:`hr.report.jobs.DIRECT_STEP_S` prices on the reference machine): the median of 9 rounds of 40 steps
    from a reset, about a second; ``HR_SIMULATOR_STEP_S`` (a positive number of seconds) sets it instead."""
    given = _positive_seconds(SIMULATOR_STEP_VARIABLE)
    if given is not None:
        return given
    import numpy as np

    from ..envs import make_env

    env = make_env(50)
    try:
        robot, sim = env.unwrapped.robot, env.unwrapped.sim
        rng = np.random.default_rng(0)
        rounds = []
        for r in range(9):
            env.reset(seed=r)
            actions = rng.uniform(-1, 1, (40, 3)).astype(np.float32)
            t0 = time.perf_counter()
            for a in actions:
                robot.set_action(a)
                sim.step()
                robot.get_obs()
            rounds.append((time.perf_counter() - t0) / len(actions))
    finally:
        env.close()
    return float(np.median(rounds))


def _positive_seconds(variable: str) -> float | None:
    """The value of ``variable`` as a positive number of seconds (None when unset); a bad one is refused."""
    from . import runenv

    given = runenv.get(variable)
    if not given:
        return None
    try:
        value = float(given)
    except ValueError:
        value = -1.0
    if not (value > 0 and math.isfinite(value)):
        raise ValueError(f"{variable}: a positive number of seconds, got {given!r}")
    return value


COMPUTE_UNIT_VARIABLE = "HR_COMPUTE_UNIT_S"  # this machine's compute probe, measured once per run (estimate)


@functools.cache
def compute_unit_s() -> float:
    """This machine's arithmetic and interpreter speed, for the part of a job that is not simulator steps
    (gradient steps, model fits, the Python around them), in seconds, which :data:`hr.report.jobs.COMPUTE_UNIT_S`
    prices on the reference machine: the median of 9 rounds of one probe (4 forward and backward passes of a
    256-wide float32 MLP at batch 256 on one BLAS thread, then 2,000 small array operations), about 0.1 s in all;
    ``HR_COMPUTE_UNIT_S`` (a positive number of seconds) sets it instead."""
    given = _positive_seconds(COMPUTE_UNIT_VARIABLE)
    if given is not None:
        return given
    import numpy as np
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(0)
    x = rng.standard_normal((256, 256)).astype(np.float32)
    w0, w1 = (0.06 * rng.standard_normal((2, 256, 256))).astype(np.float32)
    small, step = np.zeros(3, np.float32), np.full(3, 1e-3, np.float32)
    rounds = []
    with threadpool_limits(1):  # a worker's arithmetic runs on one thread, whatever the machine's core count
        for _ in range(9):
            t0 = time.perf_counter()
            for _ in range(4):
                h1 = np.tanh(x @ w0)
                h2 = np.tanh(h1 @ w1)
                g2 = (1 - h2 * h2) * h2
                g1 = (g2 @ w1.T) * (1 - h1 * h1)
                _ = h1.T @ g2, x.T @ g1
            for _ in range(2000):
                small = np.clip(small + step, -1.0, 1.0)
            rounds.append(time.perf_counter() - t0)
    return float(np.median(rounds))


def machine_factors() -> tuple[float, float]:
    """(simulator, compute): this machine's simulator step and compute probe against the reference machine's
    (:data:`hr.report.jobs.DIRECT_STEP_S`, :data:`hr.report.jobs.COMPUTE_UNIT_S`); above 1: slower here."""
    from .jobs import COMPUTE_UNIT_S, DIRECT_STEP_S

    return simulator_step_s() / DIRECT_STEP_S, compute_unit_s() / COMPUTE_UNIT_S


def machine_factor(share: float) -> float:
    """What a cost measured on the reference machine costs here, were ``share`` of it simulator steps: that
    share scaled by this machine's simulator step, the rest by its compute probe (:func:`machine_factors`)."""
    sim, compute = machine_factors()
    return share * sim + (1.0 - share) * compute


def estimate(job) -> float:
    """``--plan``'s core-seconds for a job on this machine: its reference cost (``Job.cost``) with its
    simulator share (``Job.simulator_share``) scaled to this machine's simulator step and the rest to its compute
    probe (:func:`machine_factor`)."""
    cost = float(job.cost)
    return cost * machine_factor(job.simulator_share) if cost else 0.0


def record(section: str, stage: str, jobs: Sequence, artifacts: Sequence, started: float, wall_s: float,
           workers: int, built: set[str] | None = None) -> dict[str, Any]:
    """The cost line of one stage's call (``started``: its start, unix time; an artifact whose manifest was
    created since then was built by this call; ``built``: the keys of the artifacts it built, where another
    stage may have built some of its artifacts meanwhile, as in the build phase) and report it to the driver."""
    if built is None:
        built = {j.spec.key for j, a in zip(jobs, artifacts) if float(a.manifest.get("created_unix", 0.0)) >= started}
    built = [(j, a) for j, a in zip(jobs, artifacts) if j.spec.key in built]
    cores = [estimate(j) for j, _ in built]
    plan_core = sum(cores)
    plan_wall = makespan(cores, workers)
    line = {"section": section, "stage": stage, "artifacts_built": len(built),
            "artifacts_loaded": len(jobs) - len(built), "wall_s": round(wall_s, 3),
            "cpu_s": round(sum(a.cpu_time_s for _, a in built), 3),
            "build_wall_s": round(sum(a.wall_time_s for _, a in built), 3),
            "plan_core_s": round(plan_core, 1), "plan_wall_s": round(plan_wall, 1), "workers": int(workers),
            **factor_columns(bool(built)), "retries": retries_of([j for j, _ in built])}
    progress.cost(line)
    return line


def retries_of(jobs: Sequence) -> int:
    """How many times these jobs' trials ran again after a lost Ray worker or node (:data:`hr.report.executor.RETRIED`)."""
    from .executor import retries_of as retried

    return retried(jobs)


def factor_columns(built: bool) -> dict[str, float | str]:
    """A cost line's ``simulator_factor`` and ``compute_factor`` (:data:`NO_RATIO` where nothing was built: nothing
    was priced, and nothing is measured for it)."""
    if not built:
        return {"simulator_factor": NO_RATIO, "compute_factor": NO_RATIO}
    sim, compute = machine_factors()
    return {"simulator_factor": round(sim, 3), "compute_factor": round(compute, 3)}


def makespan(costs: Sequence[float], workers: int) -> float:
    """The wall time of jobs of these costs on ``workers`` workers, longest first, each to the first free
    worker (as the executor runs them): three equal jobs on two workers take two jobs' time, not 1.5."""
    import heapq

    free = [0.0] * max(int(workers), 1)
    for c in sorted(costs, reverse=True):
        heapq.heappush(free, heapq.heappop(free) + c)
    return max(free)


def schedule(stages: Sequence[tuple[str, Sequence[str], Sequence[float]]], workers: int,
             weight: dict[str, int] | None = None) -> float:
    """The wall time of the build phase (:func:`hr.report.pipeline.build_all`) were every job to cost what is
    estimated: ``stages`` in dependency order as (name, the names it needs, its jobs' costs); a stage's jobs
    are ready once the stages it needs are done; each free worker takes the ready job of the stage with the
    highest ``weight`` (how many stages wait for it), then the longest. A need not in ``stages`` is taken as
    done (cached)."""
    import heapq

    names = [s[0] for s in stages]
    needs = {n: [m for m in nd if m in names] for n, nd, _ in stages}
    left = {n: len(c) for n, _, c in stages}
    weight = weight or {}
    ready: list[tuple] = []
    finished_at: dict[str, float] = {}
    started: set[str] = set()
    events: list[tuple[float, int, str]] = []  # (end time, tie-break, stage)
    free, t, tick = max(int(workers), 1), 0.0, 0

    def release(now: float) -> None:
        for n, _, c in stages:
            if n not in started and all(m in finished_at for m in needs[n]):
                started.add(n)
                if not c:
                    finished_at[n] = now
                    release(now)
                    return
                for cost in c:
                    heapq.heappush(ready, (-weight.get(n, 0), -float(cost), n))

    release(0.0)
    while ready or events:
        while ready and free:
            _, cost, n = heapq.heappop(ready)
            tick += 1
            heapq.heappush(events, (t - cost, tick, n))
            free -= 1
        t, _, n = heapq.heappop(events)
        free += 1
        left[n] -= 1
        if not left[n]:
            finished_at[n] = t
            release(t)
    return t


def table(lines: Sequence[dict], notebooks: Sequence[dict] = ()) -> pd.DataFrame:
    """The run's cost table: one row per stage (a stage asked for twice in one run, by two notebooks, is
    one row: the second call only loads), then one ``notebook`` row per notebook with its whole wall time
    (kernel start, stages, tables and figures)."""
    rows: dict[tuple[str, str], dict] = {}
    for ln in lines:
        key = (ln["section"], ln["stage"])
        if key not in rows:
            rows[key] = {**dict(ln), "retries": int(ln.get("retries", 0))}
            continue
        r = rows[key]
        r["retries"] += int(ln.get("retries", 0))
        for k in ("artifacts_built", "wall_s", "cpu_s", "build_wall_s", "plan_core_s", "plan_wall_s"):
            r[k] = r[k] + ln[k]
        r["artifacts_loaded"] = min(r["artifacts_loaded"], ln["artifacts_loaded"]) if r["artifacts_built"] else ln["artifacts_loaded"]
    out = list(rows.values())
    for r in out:  # the build phase: every stage's retries (its own line does not count them)
        if r["stage"] == BUILD_PHASE:
            r["retries"] = sum(x["retries"] for x in out if x["stage"] != BUILD_PHASE)
    for nb in notebooks:
        out.append({"section": nb["section"], "stage": "notebook", "artifacts_built": sum(
            r["artifacts_built"] for r in rows.values() if r["section"] == nb["section"]),
            "artifacts_loaded": sum(r["artifacts_loaded"] for r in rows.values() if r["section"] == nb["section"]),
            "wall_s": round(nb["wall_s"], 3), "cpu_s": float("nan"), "build_wall_s": float("nan"),
            "plan_core_s": float("nan"), "plan_wall_s": float("nan"), "workers": 0,
            "simulator_factor": float("nan"), "compute_factor": float("nan"), "retries": sum(
                r["retries"] for r in rows.values() if r["section"] == nb["section"])})
    df = pd.DataFrame(out, columns=[c for c in COLUMNS if c != "measured_over_plan"])
    # a stage's work against its estimate: CPU seconds over --plan's core-seconds (stages of the build phase
    # overlap, so their wall seconds include waiting for each other's jobs); the build phase: wall over wall
    phase = df.stage == BUILD_PHASE
    ratio = (df.cpu_s / df.plan_core_s).where(df.plan_core_s > 0)
    ratio[phase] = (df.wall_s / df.plan_wall_s).where(df.plan_wall_s > 0)[phase]
    df["measured_over_plan"] = ratio.astype(object).where(ratio.notna(), NO_RATIO)
    notebook = df.stage == "notebook"
    for c in ("cpu_s", "build_wall_s", "plan_core_s", "plan_wall_s", "simulator_factor", "compute_factor"):
        df[c] = df[c].astype(object).where(~notebook, ON_STAGES)
    df.loc[notebook, "measured_over_plan"] = ON_STAGES
    return df[COLUMNS]


BUILD_PHASE = "build phase"  # the row of run_all.py's build phase (hr.report.pipeline.build_all), every stage side by side
NO_RATIO = "nothing built: no estimate"  # what an empty ratio means, written in its place
ON_STAGES = "per stage (rows above)"


LAST_BUILD = "run_costs_last_build.csv"  # the last run that built an artifact: a cached rerun keeps it


def _built(df: pd.DataFrame) -> int:
    """The artifacts a cost table's stages built (the build-phase and notebook rows repeat them)."""
    rows = df[~df.stage.isin(["notebook", BUILD_PHASE])]
    return int(pd.to_numeric(rows.artifacts_built, errors="coerce").fillna(0).sum())


NOTEBOOK_COLUMNS = ["section", "artifacts_built", "artifacts_loaded", "wall_s", "retries"]


def _notebooks_name(stages_name: str) -> str:
    return stages_name.replace("run_costs", "run_notebooks")


def read(tables_dir: Path, name: str = "run_costs.csv") -> pd.DataFrame:
    """A written cost table as :func:`table` made it: the stages (``name``) and, below them, the notebooks
    (``run_notebooks*.csv`` beside it), their per-stage columns :data:`ON_STAGES` again."""
    stages = pd.read_csv(Path(tables_dir) / name)
    for c in [c for c in stages.columns if c.endswith("_text")]:  # hr.report.columns.typed's reasons, in place
        base = c[:-len("_text")]
        stages[base] = stages[base].astype(object).where(stages[c].fillna("") == "", stages[c])
        stages = stages.drop(columns=c)
    nb_path = Path(tables_dir) / _notebooks_name(name)
    if not nb_path.exists():
        return stages
    nbs = pd.read_csv(nb_path).assign(stage="notebook")
    return pd.concat([stages, nbs], ignore_index=True).fillna({c: ON_STAGES for c in stages.columns
                                                               if c not in NOTEBOOK_COLUMNS + ["stage", "workers"]})


def notebook_seconds(tables_dir: Path) -> dict[str, float]:
    """Each notebook's wall seconds in the last run (``run_notebooks.csv``); empty where there is no such table or
    it cannot be read (the run then keeps section order)."""
    try:
        rows = pd.read_csv(Path(tables_dir) / "run_notebooks.csv")
        return {str(s): float(w) for s, w in zip(rows.section, rows.wall_s) if float(w) == float(w)}
    except (OSError, ValueError, AttributeError, KeyError, pd.errors.ParserError):
        return {}


def write(tables_dir: Path, figures_dir: Path, df: pd.DataFrame) -> Path:
    """``run_costs.csv`` (the stages and the build phase, one type per column: a ratio with no estimate is
    empty, its reason in ``measured_over_plan_text``), ``run_notebooks.csv`` (each notebook's wall seconds) and
    the bar figure ``run_costs.png``; a run that built anything also writes both as :data:`LAST_BUILD` (and its
    notebooks' twin), so that a cached rerun's table (all loads) does not replace the cold run's."""
    from .columns import typed
    from .store import write_bytes_atomic, write_text_atomic

    path = Path(tables_dir) / "run_costs.csv"
    notebook = df.stage == "notebook"
    stages = typed(df[~notebook].reset_index(drop=True)).to_csv(index=False)
    nbs = df[notebook][[c for c in NOTEBOOK_COLUMNS if c in df.columns]].to_csv(index=False)
    write_text_atomic(path, stages)
    write_text_atomic(Path(tables_dir) / "run_notebooks.csv", nbs)
    if _built(df) > 0:
        write_text_atomic(Path(tables_dir) / LAST_BUILD, stages)
        write_text_atomic(Path(tables_dir) / _notebooks_name(LAST_BUILD), nbs)
    write_bytes_atomic(Path(figures_dir) / "run_costs.png", _figure_png(df))
    return path


def _figure_png(df: pd.DataFrame, whose: str = "this run's") -> bytes:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    stages = df[~df.stage.isin(["notebook", BUILD_PHASE])].copy()
    phase = df[df.stage == BUILD_PHASE]
    for c in ("cpu_s", "plan_core_s"):
        stages[c] = pd.to_numeric(stages[c], errors="coerce")
    labels = [f"{r.section[:2]} {r.stage}" for r in stages.itertuples()]
    y = range(len(stages))
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(stages) + 1.2))
    h = 0.27
    ax.barh([i - h for i in y], stages.wall_s, h, label="wall s (measured)")
    ax.barh(list(y), stages.cpu_s.fillna(0), h, label="CPU s of the builds (measured)")
    ax.barh([i + h for i in y], stages.plan_core_s.fillna(0), h, label="core-s (--plan's estimate)")
    ax.set_yticks(list(y), labels)
    ax.invert_yaxis()
    ax.set_xlabel("seconds")
    ax.legend(loc="lower right", fontsize=8)
    total = df[df.stage == "notebook"].wall_s.sum()
    build = (f"build phase {float(phase.wall_s.iloc[0]):.0f} s wall (--plan: "
             f"{float(pd.to_numeric(phase.plan_wall_s, errors='coerce').iloc[0]):.0f}), " if len(phase) else "")
    ax.set_title(f"where {whose} time went ({build}notebooks {total:.0f} s wall)", fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def appendix_markdown(tables_dir: Path, figures_dir: Path) -> str:
    """The report header's appendix: the run's cost table and its figure ('' when this run wrote none). After a
    run that built nothing (a cached rerun) it shows the table and figure of the last run that built something,
    so the stages a cold run spent its time on stay visible, and says this run's own notebook time."""
    import base64

    path, png = Path(tables_dir) / "run_costs.csv", Path(figures_dir) / "run_costs.png"
    if not path.exists():
        return ""
    df = read(tables_dir)
    nbs = df[df.stage == "notebook"]
    modified = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(path.stat().st_mtime))
    last = Path(tables_dir) / LAST_BUILD
    this = f"this run: {nbs.wall_s.sum():.0f} s of notebooks"
    if last.exists() and last.stat().st_mtime < path.stat().st_mtime - 1:  # this run built nothing
        shown = read(tables_dir, LAST_BUILD)
        when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(last.stat().st_mtime))
        lp = shown[shown.stage == BUILD_PHASE]
        total = (f"{this}, nothing built; the table is the last run that built something ({when}): "
                 + (f"build phase {lp.wall_s.iloc[0]:.0f} s, " if len(lp) else "") + f"{_built(shown)} artifacts built")
        source = (f"Table `{Path(LAST_BUILD).stem}` (`{last.name}`, written {when}, and its notebooks' "
                  f"`{Path(_notebooks_name(LAST_BUILD)).stem}`; this run, which built nothing, wrote its own "
                  f"`run_costs` and `run_notebooks`, {modified}): per stage, the artifacts that run built and loaded")
    else:
        shown = df
        phase = df[df.stage == BUILD_PHASE]
        total = (f"this run: build phase {phase.wall_s.iloc[0]:.0f} s, then {nbs.wall_s.sum():.0f} s of notebooks"
                 if len(phase) else this)
        source = (f"Table `run_costs` (`{path.name}`, written {modified}): per stage, the artifacts this run built "
                  "and loaded; each notebook's seconds: table `run_notebooks`")
        if last.exists():
            source += (f" (the tables of the last run that built something are kept as `{Path(LAST_BUILD).stem}` and "
                       f"`{Path(_notebooks_name(LAST_BUILD)).stem}`: a cached rerun writes its own `run_costs`, not "
                       "those)")
    stages = shown[shown.stage != "notebook"]
    shown_nbs = shown[shown.stage == "notebook"]

    def num(v, fmt="{:.0f}"):
        v = pd.to_numeric(v, errors="coerce")
        return "" if pd.isna(v) else fmt.format(v)

    rows = "\n".join(
        f"| {r.section} | {r.stage} | {r.artifacts_built} | {r.artifacts_loaded} | {num(r.wall_s)} | {num(r.cpu_s)} | "
        f"{num(r.plan_core_s)} | {num(r.plan_wall_s)} | {num(r.measured_over_plan, '{:.2f}')} |"
        for r in stages.itertuples())
    nb_rows = ", ".join(f"{r.section} {r.wall_s:.0f} s" for r in shown_nbs.itertuples())
    if shown is df:
        figure, notebooks = (png.read_bytes() if png.exists() else None), "Notebooks"
    else:  # the kept table's figure, drawn from it (the rerun's run_costs.png draws its own zeros)
        figure, notebooks = _figure_png(shown, "the last building run's"), "Notebooks of that run"
    img = (f"\n![where the time went](data:image/png;base64,{base64.b64encode(figure).decode()})\n"
           if figure is not None else "")
    priced = stages[pd.to_numeric(stages.get("simulator_factor"), errors="coerce").notna()] \
        if "simulator_factor" in stages else stages.iloc[:0]
    factors = ("`--plan` priced the machine's simulator share at "
               f"{float(priced.simulator_factor.iloc[0]):.2f} and the rest at {float(priced.compute_factor.iloc[0]):.2f} "
               "times the reference machine's (its simulator step and compute probe, measured at the run's start). "
               if len(priced) else "")
    return f"""<details><summary>Where the time went ({total})</summary>

{source}, its wall seconds (from its first job's start to its last one's end; in `run_all.py`'s build phase the
stages run side by side, so these overlap), the CPU seconds of the processes that built them, `--plan`'s estimated
core-seconds and wall seconds for what was built, and measured / plan: CPU seconds over core-seconds for a
stage, wall over wall for the build phase, whose plan is the same schedule of the same jobs (empty where
nothing was built). {factors}{notebooks}, whole: {nb_rows}.

| section | stage | built | loaded | wall s | CPU s | plan core s | plan wall s | measured / plan |
|---|---|---|---|---|---|---|---|---|
{rows}
{img}
</details>
"""
