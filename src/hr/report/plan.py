"""``run_all.py --plan``: every stage of a profile, whether it is cached, and its estimated cost here.

Nothing is built or moved. The stages are :data:`hr.report.pipeline.STAGES`, which :func:`hr.report.pipeline.plan`
walks; keys of downstream artifacts are computed from the keys their upstream artifacts will have, so a
stage shows as cached only if exactly that artifact is in the store. Costs are core-seconds estimated from
throughputs measured on a 2-core machine (the ``cost`` of each job class), scaled to this machine by its
simulator step and compute probe (:func:`hr.report.costs.estimate`).
"""

from __future__ import annotations

import pandas as pd

from .context import Context
from .executor import worker_count


def plan(ctx: Context) -> pd.DataFrame:
    """The pipeline's jobs as a table (:func:`hr.report.pipeline.plan`)."""
    from .pipeline import plan as walk

    return walk(ctx)


def describe(ctx: Context, table: pd.DataFrame, cpus: int | None = None) -> str:
    """The plan as text; ``cpus`` (``--cpus``): the wall time on a cluster of that many CPUs (each as fast as this
    machine's cores) instead of this machine's workers, and the critical path."""
    workers = cpus or worker_count(ctx.cfg.run.workers)
    lines = [f"plan for profile {ctx.profile}: {len(table)} artifacts, {int(table.cached.sum())} cached, "
             f"store {ctx.store.root}", ""]
    lines.append(f"{'section':18} {'stage':13} {'cached':>6} {'est. core-h':>11}  artifact")
    for _, r in table.iterrows():
        lines.append(f"{r.section:18} {r.stage:13} {'yes' if r.cached else 'no':>6} "
                     f"{r.estimated_core_s / 3600:11.3f}  {r.artifact}")
    lines.append("")
    for section, sub in table.groupby("section"):
        lines.append(f"{section}: {sub.estimated_core_s.sum() / 3600:.2f} core-hours")
    if table.estimated_core_s.sum() > 0:
        from .costs import machine_factors

        sim, compute = machine_factors()
        lines.append(f"this machine against the reference: simulator step x{sim:.2f}, compute probe x{compute:.2f} "
                     "(each job's simulator share and its rest scaled by them)")
    lines.append(f"total: {table.estimated_core_s.sum() / 3600:.2f} core-hours still to build, about "
                 f"{wall(table, workers) / 3600:.2f} h wall with {workers} workers, every stage side by side as "
                 "run_all.py builds them, plus about a minute of notebooks "
                 "(estimates from throughputs measured on a 2-core machine; run_costs.csv of a run sets them beside the "
                 "measurement)")
    if cpus:
        length, chain = critical_path(table)
        total = table.estimated_core_s.sum()
        span = wall(table, cpus)
        lines.append(f"on {cpus} CPUs: about {span / 3600:.2f} h wall for the build phase "
                     f"({100 * total / (span * cpus) if span else 0:.0f}% of the CPUs busy); critical path, the longest "
                     f"chain of trials, which no number of CPUs shortens: {length / 3600:.2f} h")
        for stage, artifact, cost in chain:
            lines.append(f"  {stage:18} {cost / 3600:7.3f} h  {artifact}")
    return "\n".join(lines)


def critical_path(table: pd.DataFrame) -> tuple[float, list[tuple[str, str, float]]]:
    """The longest chain of trials in the plan: through the stages' needs, each stage's longest job (its jobs run
    side by side once its needs are done, :func:`hr.report.pipeline.build_all`); (its core-seconds, its links as
    (stage, artifact, core-seconds), first to last). Stages whose jobs are all cached add nothing."""
    from .pipeline import BY_NAME, closure

    names = closure(list(dict.fromkeys(table.pipeline_stage)))
    longest: dict[str, tuple[str, float]] = {}
    for name in names:
        rows = table[table.pipeline_stage == name]
        if len(rows) and rows.estimated_core_s.max() > 0:
            r = rows.loc[rows.estimated_core_s.idxmax()]
            longest[name] = (str(r.artifact), float(r.estimated_core_s))
    finish: dict[str, float] = {}
    via: dict[str, str | None] = {}
    for name in names:  # dependency order
        needs = [m for m in BY_NAME[name].needs if m in finish]
        before = max(needs, key=lambda m: finish[m], default=None)
        finish[name] = (finish[before] if before else 0.0) + longest.get(name, ("", 0.0))[1]
        via[name] = before
    if not finish:
        return 0.0, []
    end: str | None = max(finish, key=lambda n: finish[n])
    length, chain = finish[end], []
    while end is not None:
        if end in longest:
            chain.append((end, *longest[end]))
        end = via[end]
    return length, chain[::-1]


def wall(table: pd.DataFrame, workers: int) -> float:
    """The build phase's wall time for the plan's jobs (:func:`hr.report.costs.schedule`, the order in which
    :func:`hr.report.pipeline.build_all` runs them)."""
    from .costs import schedule
    from .pipeline import BY_NAME, closure, downstream

    names = closure(list(dict.fromkeys(table.pipeline_stage)))
    return schedule([(n, BY_NAME[n].needs, list(table[table.pipeline_stage == n].estimated_core_s)) for n in names],
                    workers, downstream(names))
