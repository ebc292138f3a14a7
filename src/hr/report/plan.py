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


def describe(ctx: Context, table: pd.DataFrame) -> str:
    workers = worker_count(ctx.cfg.run.workers)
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
    return "\n".join(lines)


def wall(table: pd.DataFrame, workers: int) -> float:
    """The build phase's wall time for the plan's jobs (:func:`hr.report.costs.schedule`, the order in which
    :func:`hr.report.pipeline.build_all` runs them)."""
    from .costs import schedule
    from .pipeline import BY_NAME, closure, downstream

    names = closure(list(dict.fromkeys(table.pipeline_stage)))
    return schedule([(n, BY_NAME[n].needs, list(table[table.pipeline_stage == n].estimated_core_s)) for n in names],
                    workers, downstream(names))
