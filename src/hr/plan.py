"""``run_all.py --plan``: every stage of a profile, whether it is cached, and its estimated cost here.

Nothing is built or moved. The stages are :data:`hr.pipeline.STAGES`, which :func:`hr.pipeline.plan`
walks; keys of downstream artifacts are computed from the keys their upstream artifacts will have, so a
stage shows as cached only if exactly that artifact is in the store. Costs are core-seconds estimated from
throughputs measured on a 2-core machine (the ``cost`` of each job class).
"""

from __future__ import annotations

import pandas as pd

from .context import Context
from .executor import worker_count


def plan(ctx: Context) -> pd.DataFrame:
    """The pipeline's jobs as a table (:func:`hr.pipeline.plan`)."""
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
        par = sub[sub.parallel].estimated_core_s.sum()
        seq = sub[~sub.parallel].estimated_core_s.sum()
        lines.append(f"{section}: {sub.estimated_core_s.sum() / 3600:.2f} core-hours, about "
                     f"{(par / workers + seq) / 3600:.2f} h wall with {workers} workers")
    total_par = table[table.parallel].estimated_core_s.sum()
    total_seq = table[~table.parallel].estimated_core_s.sum()
    lines.append(f"total: {table.estimated_core_s.sum() / 3600:.2f} core-hours still to build, about "
                 f"{(total_par / workers + total_seq) / 3600:.2f} h wall with {workers} workers "
                 "(estimates from throughputs measured on a 2-core machine)")
    return "\n".join(lines)
