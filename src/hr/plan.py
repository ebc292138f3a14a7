"""``run_all.py --plan``: every stage of a profile, whether it is cached, and its estimated cost here.

Nothing is built or moved. Keys of downstream artifacts are computed from the keys their upstream
artifacts will have, so a stage shows as cached only if exactly that artifact is in the store. Costs are
core-seconds estimated from throughputs measured on a 2-core machine (the constants beside each job
class: e.g. SB3 PPO ~500 steps/s, SAC ~70 steps/s per core, a simulator step with a policy call ~1.5 ms).
"""

from __future__ import annotations

import pandas as pd

from .context import Context
from .executor import worker_count
from .sections import controllers as controller_section
from .sections import engine as engine_section
from .sections import fidelity as fidelity_section
from .sections import hybrid as hybrid_section
from .sections import world_models as world_model_section


def plan(ctx: Context) -> pd.DataFrame:
    store = ctx.store
    rows = []

    def add(section, jobs, parallel=True):
        arts = []
        for job in jobs:
            spec = job.spec
            found = store.lookup(spec)
            arts.append(found or store.planned(spec))
            rows.append({"section": section, "stage": spec.stage, "artifact": f"{spec.label}-{spec.key}",
                         "cached": found is not None, "estimated_core_s": 0.0 if found else float(job.cost),
                         "parallel": parallel})
        return arts

    train = controller_section.training_jobs(ctx)
    controllers = controller_section.collect_controllers(train, dict(enumerate(add("01_controllers", train))))
    add("01_controllers", controller_section.evaluation_jobs(ctx, controllers)
        + controller_section.penalty_probe_jobs(ctx, controllers)
        + controller_section.seed_evaluation_jobs(ctx, controllers))
    ds_jobs = world_model_section.dataset_jobs(ctx, controllers.finals)
    data = dict(zip([j.controller for j in ds_jobs], add("02_world_models", ds_jobs)))
    wm_jobs = world_model_section.world_model_jobs(ctx, data)
    models, markov = world_model_section.split_models(wm_jobs, add("02_world_models", wm_jobs))
    add("02_world_models", world_model_section.validation_jobs(ctx, controllers.finals, models))
    untimed, timed = hybrid_section.hybrid_jobs(ctx, controllers.finals, models)
    add("03_hybrid_rollout", untimed)
    add("03_hybrid_rollout", timed, parallel=False)
    accuracy, timing = engine_section.engine_jobs(ctx, controllers.finals, models)
    add("04_fast_engine", accuracy)
    add("04_fast_engine", timing, parallel=False)
    e_jobs = world_model_section.ensemble_jobs(ctx, data)
    members: dict[str, list] = {}
    for j, a in zip(e_jobs, add("05_fidelity", e_jobs)):
        members.setdefault(j.controller, []).append(a)
    if markov:
        wms = world_model_section.WorldModels(data, models, {}, markov)
        add("05_fidelity", fidelity_section.fidelity_jobs(ctx, controllers.finals, wms,
                                                         {c: tuple(v) for c, v in members.items()}), parallel=False)
    return pd.DataFrame(rows)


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
