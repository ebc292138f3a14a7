"""Beyond the paper: does hybrid rollout survive contact? PandaPush and a recurrent world model (report
section 9).

One job per task (``contact.tasks``): evaluate the scripted controller on the protocol's episodes, collect
its dataset (plus action noise), train every world-model family, validate them (one-step R², open-loop
drift, contact share), and run the hybrid benchmark on the compiled path for every family, sync mode and
N, and on the paper-faithful path (batch-1 torch calls, real steps through ``env.step`` as in section 3)
for the speedups beside it (:mod:`hr.contact`). Jobs of the two tasks run side by side, one core each, so
speedups are CPU seconds: the median over runs (a run is one batch of episodes on the compiled path, one
episode on the paper-faithful path) of the CPU time per episode at N = 1 over that at N.

Artifacts: ``data/<profile>/contact/<task>-contact`` with ``controller.csv``, ``one_step.csv``,
``drift.csv``, ``leave.csv``, ``hybrid.csv`` (per configuration), ``hybrid_episodes.csv`` (per episode,
compiled path).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pandas as pd

from ... import contact
from ...engine import CompiledWorldModel
from .. import seeds
from ..context import Context
from ..jobs import DIRECT_STEP_S, Job, Stage, TaskResults, study_from
from ..store import Artifact, Spec, Store

VERSION = 5  # 2: the push controller slows near the goal and stops there; 3: section 9's own seeds, the
# simulator read from PyBullet every step, teleports recorded, CPU-time runs, the faithful path through env.step;
# 4: kept PandaPush environments, the transformer, the scene's rules, the contact schedule, safe teleports;
# 5: the imagined cube held on the table top (its edges too), the choice made on candidates measured again
TOLERANCE = 0.05  # the hybrid estimate within 0.05 of the pure simulator's (section 5's goal margin)
LEAVE_M = 0.02  # the imagined cube "leaves" the real one once they are a cube's half size apart
CONTROLLER_NAMES = {"reach": "scripted reach", "push": "scripted push"}
ENV_NAMES = {"reach": "PandaReach-v3", "push": "PandaPush-v3"}


@dataclass(frozen=True)
class ContactStudy:
    """What section 9 runs on one task, built from the profile once (:func:`contact_jobs`): the world-model
    families and their fits, the datasets, the drift horizon, the benchmark's configurations and episodes, the
    controller check, and the three seed bases."""

    models: tuple[str, ...]
    dataset_episodes: int
    validation_episodes: int
    action_noise: float
    steps: int
    hidden: int
    epochs: int
    batch_size: int
    learning_rate: float
    drift_horizon: int
    sync_intervals: tuple[int, ...]
    sync_modes: tuple[str, ...]
    contact_intervals: tuple[int, ...]
    contact_margin: float
    placement_tolerance: float
    episodes: int
    batch: int
    controller_episodes: int
    faithful_episodes: int
    seed: int  # the datasets' episodes
    eval_seed: int  # the controller check's
    bench_seed: int  # the benchmark's
    train_seed: int = 0  # run.seed: added to ``seed`` for the world models' fits (initialization, minibatch order)


@dataclass(frozen=True)
class ContactJob(Job):
    store: Store
    task: str
    params: ContactStudy
    simulator_share: ClassVar[float] = 0.7  # the three models' fits are the rest (--plan)

    @property
    def spec(self) -> Spec:
        return Spec("contact", f"{self.task}-contact", {"task": self.task, **dataclasses.asdict(self.params)}, {},
                    VERSION, self.params.seed)

    @property
    def cost(self) -> float:
        p = self.params
        sim = DIRECT_STEP_S * (1.1 if self.task == "push" else 1.0)
        episodes = p.dataset_episodes + p.validation_episodes + p.controller_episodes
        grid = _grid(self.task, p)
        rollouts = p.episodes * (1 + sum(1 / n if m is None else 0.3 for _, _, n, m in grid))
        imagined = p.episodes * sum(1 - (1 / n if m is None else 0.3) for _, _, n, m in grid)
        # a real step: the simulator's and 0.3 ms of the controller and bookkeeping; an imagined one 0.15 ms;
        # x1.35: the two quick jobs' measured CPU seconds against this sum (108 / 79 reach, 157 / 115 push, 001d36c)
        return 1.35 * ((episodes + rollouts) * p.steps * (sim + 0.3e-3) + imagined * p.steps * 0.15e-3 +
                       len(p.models) * p.epochs * p.dataset_episodes * p.steps * 2e-5)

    def build(self, folder):
        import torch
        from threadpoolctl import threadpool_limits

        from ... import world_model as wm

        torch.set_num_threads(1)
        with threadpool_limits(limits=1):
            frames, models, scene = study(self.task, self.params)
        for name, df in frames.items():
            df.to_csv(folder / f"{name}.csv", index=False)
        for f, m in models.items():
            wm.save(m, folder / f"{f}.pt")
        if scene is not None:
            (folder / "scene.json").write_text(json.dumps(dataclasses.asdict(scene)))
        return {}


def study(task_name: str, p: ContactStudy) -> dict[str, pd.DataFrame]:
    """Everything section 9 measures on one task (module docstring)."""
    t = contact.task(task_name)
    # the controller's own check on the simulator, in batches of ``batch``: each member is its own environment
    # (a PandaPush environment holds about 90 MB; all 100 at once raised the job's memory by 8 GB)
    check_seeds = [p.eval_seed + i for i in range(p.controller_episodes)]
    controller = [contact.rollout(t, None, "mlp", 1, p.steps, check_seeds[lo:lo + p.batch])
                  for lo in range(0, len(check_seeds), p.batch)]
    data = contact.collect(t, p.dataset_episodes + p.validation_episodes, p.steps, p.seed, p.action_noise)
    train, val = data.subset(slice(0, p.dataset_episodes)), data.subset(slice(p.dataset_episodes, None))
    models = {f: contact.fit(f, train, p.hidden, p.epochs, p.batch_size, p.learning_rate, p.seed + p.train_seed)
              for f in p.models}
    compiled = {f: CompiledWorldModel(m) for f, m in models.items()}
    scene = contact.Scene.learn(train) if t.width > 3 else None
    probe = t.make(1)
    dt = probe.unwrapped.sim.dt  # the control step, for the Markov model's finite-difference velocity
    probe.close()
    one_step, drift, leave, surface = [], [], [], []
    for f, step in compiled.items():
        for rules in ((None, scene) if scene is not None else (None,)):
            one_step.append(contact.one_step(t, f, step, val, rules))
            if scene is not None:  # how many imagined cubes leave the table's surface, open loop, with and without rules
                cube_z = contact.open_loop(f, step, val, p.drift_horizon, dt, rules, t)[:, 1:, 5]
                off = scene.off_surface(cube_z)  # anywhere: a cube beyond the table's edge has left its surface too
                surface.append({"task": t.name, "model": f, "rules": "scene" if rules is not None else "none",
                                "episodes": len(cube_z), "imagined_cubes_off_surface": int(off.any(axis=1).sum()),
                                "sunk": int((off & (cube_z < scene.rest_height)).any(axis=1).sum()),
                                "risen": int((off & (cube_z > scene.rest_height)).any(axis=1).sum())})
        imagined = contact.open_loop(f, step, val, p.drift_horizon, dt, scene, t)
        real = val.positions[:, :p.drift_horizon + 1]
        arm = np.linalg.norm(imagined[:, 1:, :3] - real[:, 1:, :3], axis=2)
        obj = np.linalg.norm(imagined[:, 1:, 3:] - real[:, 1:, 3:], axis=2) if t.width > 3 else np.zeros_like(arm)
        drift += [{"task": t.name, "model": f, "step": s + 1, "arm_drift_mean": float(arm[:, s].mean()),
                   "object_drift_mean": float(obj[:, s].mean())} for s in range(p.drift_horizon)]
        if t.width > 3:
            left = (obj > LEAVE_M)
            leave += [{"task": t.name, "model": f, "episode": e,
                       "leaves_at_step": int(np.argmax(left[e]) + 1) if left[e].any() else np.nan} for e in range(len(obj))]
    ep_seeds = [p.bench_seed + i for i in range(p.episodes)]
    hybrid, episodes = _benchmark(t, compiled, {f: contact.one_at_a_time(m) for f, m in models.items()}, ep_seeds, p,
                                  scene)
    ctrl = pd.concat([r.summaries(t) for r in controller], ignore_index=True).assign(
        task=t.name, episode=range(p.controller_episodes))
    return ({"controller": ctrl, "one_step": pd.DataFrame(one_step), "drift": pd.DataFrame(drift),
             "leave": pd.DataFrame(leave, columns=["task", "model", "episode", "leaves_at_step"]), "hybrid": hybrid,
             "hybrid_episodes": episodes,
             "surface": pd.DataFrame(surface, columns=["task", "model", "rules", "episodes", "imagined_cubes_off_surface",
                                                       "sunk", "risen"])}, models, scene)


def _grid(task: str, p) -> list[tuple[str, str, int, int | None]]:
    """The benchmark's configurations after N = 1: (model, mode, N, M), M the contact schedule's interval
    (None: the fixed schedule); the contact schedule on PandaPush under teleport, for every N > M."""
    out = []
    for f in p.models:
        for mode in p.sync_modes:
            for n in sorted(x for x in p.sync_intervals if x > 1):
                out.append((f, mode, n, None))
                if task == "push" and mode == "teleport":
                    out += [(f, mode, n, m) for m in sorted(p.contact_intervals) if m < n]
    return out


def schedule_name(m) -> str:
    return "fixed" if m is None or m != m else f"contact M = {int(m)}"


def run_configuration(t, step, family, mode, n, m, seeds_, p, scene, path="compiled", controller=None):
    """One configuration on ``seeds_`` in runs of ``p.batch`` (the compiled path; one episode a run on the
    paper-faithful path): the per-episode summaries, the placements, and the CPU seconds per episode of every run."""
    size = p.batch if path == "compiled" else 1
    recs = [contact.rollout(t, step, family, n, p.steps, seeds_[lo:lo + size], mode, faithful=path != "compiled",
                            scene=scene if step is not None else None, contact_interval=m,
                            contact_margin=p.contact_margin, tolerance=p.placement_tolerance, controller=controller)
            for lo in range(0, len(seeds_), size)]
    s = pd.concat([r.summaries(t) for r in recs], ignore_index=True)
    rest = scene.rest_height if scene is not None else 0.02
    s["imagined_steps_off_surface"] = np.concatenate([r.off_surface(rest) for r in recs])
    pl = pd.DataFrame([x for r in recs for x in r.placements],
                      columns=["member", "step", "arm_error_m", "cube_jump_m", "cube_lifted_m", "cube_lowered_m",
                               "cube_separated_m", "fallback"])
    return s, pl, [r.cpu_seconds / len(r.goal) for r in recs]


NO_PLACEMENT = "no teleport placed anything"  # the placement means' reason where there is none to average


def _placement_columns(pl: pd.DataFrame, tolerance: float) -> dict:
    """The teleports' record; a mean or largest error where nothing was placed says so (:data:`NO_PLACEMENT`),
    as a table column's reason (hr.report.columns.typed)."""
    placed = pl[pl.fallback == ""] if len(pl) else pl
    if not len(placed):
        return {**_placement_counts(pl, placed, tolerance), "arm_error_mm_mean": NO_PLACEMENT,
                "arm_error_mm_max": NO_PLACEMENT, "cube_jump_mm_mean": NO_PLACEMENT, "cube_jump_mm_max": NO_PLACEMENT}
    return {**_placement_counts(pl, placed, tolerance),
            "arm_error_mm_mean": 1e3 * placed.arm_error_m.mean(), "arm_error_mm_max": 1e3 * placed.arm_error_m.max(),
            "cube_jump_mm_mean": 1e3 * placed.cube_jump_m.mean(), "cube_jump_mm_max": 1e3 * placed.cube_jump_m.max()}


def _placement_counts(pl: pd.DataFrame, placed: pd.DataFrame, tolerance: float) -> dict:
    return {"teleports": len(pl),
            "fallbacks": int((pl.fallback != "").sum()) if len(pl) else 0,
            "fallbacks_arm": int((pl.fallback == "arm beyond tolerance").sum()) if len(pl) else 0,
            "fallbacks_cube_in_arm": int((pl.fallback == "cube inside the arm").sum()) if len(pl) else 0,
            "placements_beyond_tolerance": int((placed.arm_error_m > tolerance).sum()) if len(placed) else 0,
            "cubes_lifted": int((placed.cube_lifted_m > 0).sum()) if len(placed) else 0,
            "cubes_lowered": int((placed.cube_lowered_m > contact.SURFACE_TOLERANCE).sum()) if len(placed) else 0,
            "cubes_separated": int((placed.cube_separated_m > 0).sum()) if len(placed) else 0}


def _benchmark(t, compiled: dict, faithful: dict, ep_seeds: list[int], p: ContactStudy, scene) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Every configuration of the grid (:func:`_grid`) on the compiled path, batches of ``batch`` (each batch a
    timing run), and the paper-faithful path (reset sync, fixed schedule, its first ``faithful_episodes``
    episodes, one run each): per configuration the means, the teleports' placement records and the median CPU
    seconds per episode over the runs; per episode (compiled path) the summaries the section's answer is decided on."""
    rows, episodes = [], []

    def run(path, f, step, mode, n, m, seeds_):
        s, pl, per_episode = run_configuration(t, step, f, mode, n, m, seeds_, p, scene, path)
        rows.append({"task": t.name, "path": path, "model": f, "sync_mode": mode, "schedule": schedule_name(m),
                     "sync_interval": n, "contact_interval": m if m is not None else np.nan,
                     "episodes": len(s), **s.mean().to_dict(), "runs": len(per_episode),
                     "cpu_s_per_episode_median": float(np.median(per_episode)),
                     **_placement_columns(pl, p.placement_tolerance)})
        if path == "compiled":
            episodes.append(s.assign(task=t.name, model=f, sync_mode=mode, schedule=schedule_name(m), sync_interval=n,
                                     episode=range(len(s)), seed=seeds_[:len(s)]))

    run("compiled", "none", None, "reset", 1, None, ep_seeds)
    for f, mode, n, m in _grid(t.name, p):
        run("compiled", f, compiled[f], mode, n, m, ep_seeds)
    faithful_seeds = ep_seeds[:p.faithful_episodes]
    run("paper-faithful", "none", None, "reset", 1, None, faithful_seeds)
    for f, step in faithful.items():
        for n in sorted(x for x in p.sync_intervals if x > 1):
            run("paper-faithful", f, step, "reset", n, None, faithful_seeds)
    df = pd.DataFrame(rows)
    base = df[df.sync_interval == 1].set_index("path").cpu_s_per_episode_median
    df = df.assign(speedup=base.reindex(df.path).to_numpy() / df.cpu_s_per_episode_median.to_numpy())
    return df, pd.concat(episodes, ignore_index=True)


def contact_jobs(ctx: Context) -> list[ContactJob]:
    c = ctx.cfg.contact
    study = study_from(ContactStudy, c, seed=seeds.episode_base(ctx.cfg, "contact_dataset"),
                       train_seed=seeds.training_seed(ctx.cfg),
                       eval_seed=seeds.episode_base(ctx.cfg, "contact_controller"),
                       bench_seed=seeds.episode_base(ctx.cfg, "contact_benchmark"))
    return [ContactJob(ctx.store, task, study) for task in c.tasks]


class ContactResults(TaskResults):
    """Section 9's artifacts by task."""


def controller_table(res: ContactResults) -> pd.DataFrame:
    """The scripted controllers on the protocol's episodes (fixed horizon, a fresh environment each)."""
    df = res.frames("controller")
    rows = []
    for task, g in df.groupby("task", sort=False):
        rows.append({"env": ENV_NAMES[task], "controller": CONTROLLER_NAMES[task], "episodes": len(g),
                     "any_time_success": g.simulator_any_time_success.mean(),
                     "final_state_success": g.simulator_final_state_success.mean()})
    return pd.DataFrame(rows)


def one_step_tables(res: ContactResults) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One-step accuracy: the arm on both tasks, and the cube (PandaPush only: Reach has no object)."""
    df = res.frames("one_step")
    arm = df[["task", "model", "transitions", "arm_r2_x", "arm_r2_y", "arm_r2_z"]]
    cube = df.dropna(subset=["object_r2_x"])[["task", "model", "object_r2_x", "object_r2_y", "object_r2_z",
                                               "contact_share", "object_mse_mm2_in_contact", "object_mse_mm2_free"]]
    return arm.reset_index(drop=True), cube.reset_index(drop=True)


def hybrid_table(res: ContactResults) -> pd.DataFrame:
    """``contact_hybrid``: every (env, model, sync mode, N) on the compiled path, decided as section 5 decides
    fidelity: the hybrid rollout's own estimate (success on the observed state) against the pure simulator's
    (N = 1) on the same episodes, with a 95% interval of their difference (:func:`hr.report.sections.fidelity.
    paired_error_interval`) and a verdict at :data:`TOLERANCE`. Beside it, named for what it is, the
    simulator's own success under that sync mode (reset: it executed one action in N; teleport: its state
    was placed where the model imagined it), the teleports' placement records and the median-of-runs CPU
    speedup. N = 1 listed once per model and mode so each block reads on its own."""

    df = res.frames("hybrid")
    df = df[df.path == "compiled"]
    eps = res.frames("hybrid_episodes")
    rows = []
    keys = ["task", "model", "sync_mode", "schedule"]
    for (task, model, mode, schedule), g in df[df.sync_interval > 1].groupby(keys, sort=False):
        base = df[(df.task == task) & (df.sync_interval == 1)]
        sim = eps[(eps.task == task) & (eps.sync_interval == 1)].set_index("seed")
        for _, r in pd.concat([base, g]).iterrows():
            e = eps[(eps.task == task) & (eps.sync_interval == r.sync_interval) & (eps.model == r.model) &
                    (eps.sync_mode == r.sync_mode) & (eps.schedule == r.schedule)].set_index("seed")
            row = {"env": ENV_NAMES[task], "controller": CONTROLLER_NAMES[task], "model": model, "sync_mode": mode,
                   "schedule": schedule, "sync_interval": int(r.sync_interval), "episodes": int(r.episodes),
                   "pure_simulator_final_state_success": float(sim.simulator_final_state_success.mean())}
            row.update(_estimate(e, sim))
            row.update({"simulator_own_final_state_success": r.simulator_final_state_success,
                        "simulator_own_any_time_success": r.simulator_any_time_success,
                        "simulator_step_share": float(r.simulator_steps) / float(base.simulator_steps.iloc[0]),
                        **{c: r[c] for c in PLACEMENT_COLUMNS},
                        "imagined_steps_off_surface": int(e.imagined_steps_off_surface.sum()),
                        "runs": int(r.runs), "speedup": r.speedup})
            rows.append(row)
    return pd.DataFrame(rows)


PLACEMENT_COLUMNS = ("teleports", "fallbacks", "fallbacks_arm", "fallbacks_cube_in_arm", "arm_error_mm_mean",
                     "arm_error_mm_max", "placements_beyond_tolerance", "cube_jump_mm_mean", "cubes_lifted",
                     "cubes_lowered", "cubes_separated")


def _estimate(e: pd.DataFrame, sim: pd.DataFrame) -> dict:
    """The hybrid estimate ``e`` (per episode, by seed) against the pure simulator's ``sim`` on the same episodes:
    success, error, its 95% interval and the verdict, final-state and any-time."""
    from .fidelity import paired_error_interval

    row = {}
    for kind in ("final_state", "any_time"):
        mine = e[f"{kind}_success"].to_numpy(bool)
        truth = sim[f"simulator_{kind}_success"].reindex(e.index).to_numpy(bool)
        low, high = paired_error_interval(mine, truth)
        row[f"{kind}_success"] = float(mine.mean())
        row[f"{kind}_error"] = abs(float(mine.mean()) - float(truth.mean()))
        row[f"{kind}_error_low"], row[f"{kind}_error_high"] = low, high
        if kind == "final_state":
            row["hybrid_only_successes"] = int((mine & ~truth).sum())
            row["simulator_only_successes"] = int((~mine & truth).sum())
    row["estimate_verdict"] = verdict(row["final_state_error_low"], row["final_state_error_high"], len(e))
    return row


NOT_SHOWN = "not within: not shown within the margin"


def verdict(low: float, high: float, episodes: int, tolerance: float = TOLERANCE) -> str:
    """within / not within, as section 5 decides its goal (an equivalence test): "within" only where the 95%
    interval of the difference lies at or below ``tolerance``; "not within: outside the margin" where it lies
    above it; "not within: not shown within the margin" where it reaches above it (this sample cannot show
    the estimate within the tolerance)."""
    from .fidelity import equivalence

    test = equivalence(low, high, tolerance)
    if test != "not shown":
        return {"within": "within", "outside": "not within: outside the margin"}[test]
    return f"{NOT_SHOWN} ([{low:.3f}, {high:.3f}] on {episodes} episodes)"


def sample_note(ctx: Context) -> str:
    """What this profile's episode count can show at :data:`TOLERANCE`, and what narrowing the interval below
    the margin costs (the section's job cost at the count the margin needs, as --plan prices it)."""
    from .fidelity import decided_up_to, sample_size

    n, episodes = sample_size(TOLERANCE), ctx.cfg.contact.episodes
    share = decided_up_to(episodes)
    rule = ("Decided as section 5 decides its goal, an equivalence test: \"within\" only where the whole 95% "
            f"interval lies at or below {TOLERANCE}, otherwise \"not within\" (outside the margin, or not shown "
            "within it by this sample).")
    if episodes >= n["for_width"]:
        return (f"**Sample size.** {rule} {episodes} episodes per configuration: the interval is narrower than the "
                f"{TOLERANCE} margin (from {n['for_width']}); \"within\" needs at most "
                f"{share:.1%} of the episodes to disagree with the simulator.")
    jobs = contact_jobs(ctx)
    now = sum(j.cost for j in jobs) / 3600
    need = sum(ContactJob(j.store, j.task, dataclasses.replace(j.params, episodes=n["for_width"])).cost for j in jobs) / 3600
    can = ("so no configuration can be shown within it and every N > 1 reads \"not within\""
           if episodes < n["fewest_to_meet"] else
           ("so \"within\" is shown only where " + (f"at most {share:.1%} of the episodes disagree with the simulator "
                                                    "(evenly both ways) and the difference is near 0" if share > 0 else
                                                    "no episode disagrees with the simulator")
            + ", and \"keeps up to N\" is a lower bound"))
    return (f"**Sample size.** {rule} This profile runs {episodes} episodes per configuration, below the "
            f"{n['for_width']} from which the interval is narrower than the {TOLERANCE} margin (for every share "
            f"of disagreeing episodes up to the margin; \"within\" can be shown at all from {n['fewest_to_meet']}), "
            f"{can}. `-p contact.episodes={n['for_width']}` narrows every interval below the margin; `--plan` "
            f"prices this section's grid at {need:.2f} core-hours then, against {now:.2f} now. The selection grid "
            "only chooses what is decided: the answer rests on the choice's and the decision's own episodes "
            "(`contact_candidates`, `contact_decision`), sized from the margin.")


def faithful_table(res: ContactResults) -> pd.DataFrame:
    """Speedups of the paper-faithful path (batch-1 torch calls, env.step, reset sync) beside the compiled
    path's: medians over runs of the CPU seconds per episode."""
    df = res.frames("hybrid")
    f = df[df.path == "paper-faithful"][["task", "model", "sync_interval", "episodes", "runs", "cpu_s_per_episode_median",
                                         "speedup"]]
    c = df[(df.path == "compiled") & (df.sync_mode == "reset")][["task", "model", "sync_interval", "runs", "speedup"]]
    return f.merge(c, on=["task", "model", "sync_interval"], suffixes=("_faithful", "_compiled")).rename(
        columns={"cpu_s_per_episode_median": "faithful_cpu_s_per_episode"})


def keeps_up_to(table: pd.DataFrame) -> pd.DataFrame:
    """Per (env, model, sync mode): the largest N of the grid up to which the hybrid estimate's final-state
    success is shown within the tolerance of the pure simulator's at every N (:func:`verdict`; 1: not even
    at the smallest hybrid N), the largest error up to there, what stopped it (the first N not "within":
    outside the margin or not shown within it), and the simulator's own final-state success there (named for
    what it is: under teleport a state the model placed)."""
    rows = []
    for (env, model, mode, schedule), g in table.groupby(["env", "model", "sync_mode", "schedule"], sort=False):
        n_max, worst, stopped = 1, 0.0, "every N of the grid"
        for _, r in g[g.sync_interval > 1].sort_values("sync_interval").iterrows():
            if r.estimate_verdict != "within":
                stopped = f"N = {int(r.sync_interval)}: {r.estimate_verdict}"
                break
            n_max, worst = int(r.sync_interval), max(worst, float(r.final_state_error))
        there = g[g.sync_interval == n_max].iloc[0]
        rows.append({"env": env, "model": model, "sync_mode": mode, "schedule": schedule,
                     "pure_simulator_final_state_success": float(there.pure_simulator_final_state_success),
                     "keeps_up_to_n": n_max, "largest_error_up_to_there": worst, "stopped_by": stopped,
                     "simulator_own_final_state_success_there": float(there.simulator_own_final_state_success),
                     "speedup_there": float(there.speedup)})
    return pd.DataFrame(rows)


def _num(v, digits: int) -> str:
    """A number with ``digits`` decimals, or the reason in its place."""
    return f"{v:.{digits}f}" if isinstance(v, (int, float, np.floating)) else str(v)


def answer(decision: pd.DataFrame, table: pd.DataFrame, claim: dict | None = None) -> str:
    """The section's answer in words: the chosen configuration decided on fresh PandaPush episodes (its estimate
    against the pure simulator's, interval, verdict, speedup), whether it reaches 3x, and the controller choice."""
    if decision.empty:
        return "PandaPush was not run in this profile, so this run has no answer on contact."
    d = decision.iloc[0]
    sel = table[(table.env == ENV_NAMES["push"]) & (table.sync_interval > 1)]
    within = d.estimate_verdict == "within"
    fast = d.speedup >= 3.0
    head = (f"**{'Yes' if within and fast else 'No'}.** On {int(d.episodes)} fresh PandaPush episodes, the "
            f"configuration chosen on the selection episodes ({d.model}, {d.sync_mode} sync, {d.schedule} schedule, "
            f"N = {int(d.sync_interval)}) estimates final-state success at {d.final_state_success:.3f} against the pure "
            f"simulator's {d.pure_simulator_final_state_success:.3f}: error {d.final_state_error:.3f}, 95% interval "
            f"[{d.final_state_error_low:.3f}, {d.final_state_error_high:.3f}], {d.estimate_verdict}, at "
            f"{d.speedup:.2f}x in CPU seconds ({d.simulator_step_share:.0%} of the steps on the simulator).")
    bar = (" That clears the bar of 3x" + (" and the goal of 5x." if d.speedup >= 5 else ", short of the goal of 5x.")
           if within and fast else f" The bar is within {TOLERANCE:g} at 3x or more.")
    frontier = (f" Of {len(sel)} configurations on {int(sel.episodes.max())} selection episodes, "
                f"{int((sel.estimate_verdict == 'within').sum())} are already shown within the margin there.") if len(sel) else ""
    choice = ""
    if claim and claim.get("controllers", 0) >= 3:
        choice = (f" Choosing among {claim['controllers']} push controllers, the claim that the hybrid estimate ranks "
                  f"them as the simulator does {claim['claim']} (Spearman {_num(claim['spearman_rho'], 2)}; largest "
                  f"error {_num(claim['largest_error'], 3)}, {claim['largest_error_controller']}).")
    return head + bar + frontier + choice


# --- the decision: chosen on the selection episodes, decided on fresh ones -------------------------------


def projected_high(b: int, c: int, n: int, n_decide: int) -> float:
    """The high end of the paired error interval (:func:`hr.report.sections.fidelity.paired_error_interval`) that
    ``n_decide`` episodes would give were the selection's shares of one-way disagreements (``b`` hybrid-only and
    ``c`` simulator-only successes of ``n``) to hold."""
    from .fidelity import Z95

    b_, c_ = b * n_decide / n + 0.5, c * n_decide / n + 0.5
    m = n_decide + 2.0
    diff = (b_ - c_) / m
    se = np.sqrt(max(b_ + c_ - (b_ - c_) ** 2 / m, 0.0)) / m
    return float(min(max(abs(diff - Z95 * se), abs(diff + Z95 * se)), 1.0))


def choose(table: pd.DataFrame, decision_episodes: int) -> pd.Series:
    """The configuration to decide (PandaPush, any family, schedule and mode, N > 1), from ``table`` (the
    candidates measured on the choice episodes, :func:`candidate_table`): the fastest whose interval would lie
    within the margin at ``decision_episodes`` were its disagreement shares to hold (:func:`projected_high`);
    where none would, the one nearest to it. Ties: the smaller error."""
    push = table[(table.env == ENV_NAMES["push"]) & (table.sync_interval > 1)].copy()
    if push.empty:
        raise ValueError("contact: no PandaPush configuration with N > 1 to choose from")
    push["projected_high"] = [projected_high(r.hybrid_only_successes, r.simulator_only_successes, r.episodes,
                                             decision_episodes) for r in push.itertuples()]
    ok = push[push.projected_high <= TOLERANCE]
    if len(ok):
        return ok.sort_values(["speedup", "final_state_error"], ascending=[False, True]).iloc[0]
    return push.sort_values(["projected_high", "speedup"], ascending=[True, False]).iloc[0]


BAR = 3.0  # the bar: a configuration within the margin at this speedup or more (the goal: 5x)


def candidates(table: pd.DataFrame, k: int, decision_episodes: int) -> pd.DataFrame:
    """The ``k`` PandaPush configurations (N > 1) measured again on the choice episodes, from the selection grid:
    those at :data:`BAR` or faster, nearest to passing first (:func:`projected_high` at ``decision_episodes``,
    then the faster); where fewer than ``k`` are that fast, the nearest of the slower ones fill the list."""
    push = table[(table.env == ENV_NAMES["push"]) & (table.sync_interval > 1)].copy()
    if push.empty:
        raise ValueError("contact: no PandaPush configuration with N > 1 to choose from")
    push["projected_high"] = [projected_high(r.hybrid_only_successes, r.simulator_only_successes, r.episodes,
                                             decision_episodes) for r in push.itertuples()]
    push["fast"] = push.speedup >= BAR
    ranked = push.sort_values(["fast", "projected_high", "speedup"], ascending=[False, True, False])
    return ranked.head(k).drop(columns=["fast"]).reset_index(drop=True)


Z_POWER = 0.8416  # one-sided normal quantile of 0.8: the decision's sample is sized for 80% power


def decision_size(b: int, c: int, n: int, floor: int, cap: int) -> int:
    """Episodes for the decision, sized from the margin: were the choice's shares of one-way disagreements
    (``b`` hybrid-only and ``c`` simulator-only successes of ``n``) to hold, the count at which the 95% interval
    of the paired error lies within :data:`TOLERANCE` with probability 0.8 (the usual power calculation for an
    equivalence margin: n = ((z_0.975 + z_0.8) sd / (margin - |difference|))^2), at least ``floor``; ``cap``
    where the difference leaves no room below the margin or the count would exceed it."""
    from .fidelity import Z95

    diff, disc = (b - c) / n, (b + c) / n
    room = TOLERANCE - abs(diff)
    if room <= 0:
        return cap
    need = ((Z95 + Z_POWER) * np.sqrt(max(disc - diff ** 2, 1.0 / n)) / room) ** 2
    return int(min(max(floor, np.ceil(need)), cap))


def _config(row) -> tuple[str, str, str, int]:
    return (str(row.model), str(row.sync_mode), str(row.schedule), int(row.sync_interval))


@dataclass(frozen=True)
class DecisionJob(Job):
    """PandaPush runs beyond the selection grid, each on its own seeds: ``runs`` names what it runs, the pure
    simulator and/or the hybrid rollout of ``config`` (model, sync mode, schedule, N), with the push controller
    ``controller`` (an index into :data:`hr.push.CONTROLLERS`; 0 is the scripted pusher). Kinds: "candidates-sim"
    and "candidate-<i>" (the choice, on the ``contact_choice`` seeds), "decide" and "controller-<i>" (the
    decision and the controller ranking, on the fresh ``contact_decision`` seeds)."""

    store: Store
    kind: str
    params: ContactStudy
    upstream: Artifact
    episodes: int
    seed: int
    runs: tuple[str, ...]
    config: tuple[str, str, str, int] | None = None
    controller: int = 0
    simulator_share: ClassVar[float] = 0.8

    @property
    def spec(self) -> Spec:
        # the study's own fields first: its ``episodes`` (the selection grid's) must not override this job's
        return Spec("contact_decision", f"push-{self.kind}", {**dataclasses.asdict(self.params), "kind": self.kind,
                                                            "job_episodes": self.episodes, "runs": list(self.runs),
                                                            "config": self.config, "controller": self.controller},
                    {"contact": self.upstream}, VERSION, self.seed)

    @property
    def cost(self) -> float:
        share = 0.0 if "pure simulator" not in self.runs else 1.0
        if "hybrid" in self.runs:
            share += 1.0 / BAR  # about what a configuration near the bar costs
        return self.episodes * self.params.steps * (DIRECT_STEP_S * 1.1 + 0.3e-3) * 1.25 * share

    def build(self, folder):
        import torch
        from threadpoolctl import threadpool_limits

        from ... import push as push_mod
        from ... import world_model as wm

        torch.set_num_threads(1)
        p, t = self.params, contact.task("push")
        scene = contact.Scene(**json.loads(self.upstream.file("scene.json").read_text()))
        controller = push_mod.CONTROLLERS[self.controller]
        family, mode, schedule, n = self.config or ("mlp", "reset", "fixed", 1)
        m = None if schedule == "fixed" else int(schedule.split("=")[1])
        seeds_ = [self.seed + i for i in range(self.episodes)]
        rows, runs = [], []
        with threadpool_limits(limits=1):
            for label in self.runs:
                if label == "pure simulator":
                    step, run_mode, run_n, run_m = None, "reset", 1, None
                else:
                    step = CompiledWorldModel(wm.load(self.upstream.file(f"{family}.pt")))
                    run_mode, run_n, run_m = mode, n, m
                s, pl, per_episode = run_configuration(t, step, family, run_mode, run_n, run_m, seeds_, p, scene,
                                                       controller=controller)
                rows.append(s.assign(run=label, seed=seeds_, controller=controller.name, model=family,
                                     sync_mode=mode, schedule=schedule, sync_interval=n))
                runs.append({"run": label, "controller": controller.name, "runs": len(per_episode),
                             "cpu_s_per_episode_median": float(np.median(per_episode)),
                             **_placement_columns(pl, p.placement_tolerance)})
        pd.concat(rows, ignore_index=True).to_csv(folder / "episodes.csv", index=False)
        pd.DataFrame(runs).to_csv(folder / "runs.csv", index=False)
        return {}


def _contact_push(up) -> tuple[ContactResults, Artifact] | None:
    res = up["contact"]
    return (res, res.artifacts["push"]) if "push" in res.artifacts else None


def candidate_jobs(ctx: Context, up) -> list[DecisionJob]:
    """The choice: the pure simulator and :func:`candidates` on ``contact.choice_episodes`` episodes of the
    ``contact_choice`` seeds (none of the selection grid's, none of the decision's)."""
    found = _contact_push(up)
    if found is None:
        return []
    res, art = found
    c = ctx.cfg.contact
    study = contact_jobs(ctx)[0].params
    base = seeds.episode_base(ctx.cfg, "contact_choice")
    if all(_built(a) for a in res.artifacts.values()):
        configs = [_config(r) for r in candidates(hybrid_table(res), c.candidates, c.decision_episodes).itertuples()]
    else:  # --plan before the grid is built: as many candidates, which ones not known yet
        configs = [None] * c.candidates
    jobs = [DecisionJob(ctx.store, "candidates-sim", study, art, c.choice_episodes, base, ("pure simulator",))]
    jobs += [DecisionJob(ctx.store, f"candidate-{i}", study, art, c.choice_episodes, base, ("hybrid",), config)
             for i, config in enumerate(configs)]
    return jobs


def _built(a: Artifact) -> bool:
    """Whether an upstream artifact is on disk (``--plan`` hands on planned ones, whose results do not exist)."""
    return a.file("manifest.json").exists()


def decision_jobs(ctx: Context, up) -> list[DecisionJob]:
    """The decision: the configuration :func:`choose` takes from the candidates, against the pure simulator on
    fresh episodes (seed purpose ``contact_decision``), as many as :func:`decision_size` sizes from the choice
    (``contact.decision_episodes`` to ``contact.decision_episodes_max``), and every other push controller on
    the first ``contact.decision_episodes`` of them under it (the ranking)."""
    found = _contact_push(up)
    if found is None:
        return []
    _, art = found
    c = ctx.cfg.contact
    study = contact_jobs(ctx)[0].params
    from ...push import CONTROLLERS

    cand = up["contact_candidates"]
    if all(_built(a) for a in cand.artifacts.values()):
        row = choose(candidate_table(cand), c.decision_episodes)
        chosen = _config(row)
        n = decision_size(int(row.hybrid_only_successes), int(row.simulator_only_successes), int(row.episodes),
                          c.decision_episodes, c.decision_episodes_max)
    else:  # --plan before the choice is made: priced at the smallest decision (the run sizes it from the choice)
        chosen, n = None, c.decision_episodes
    base = seeds.episode_base(ctx.cfg, "contact_decision")
    both = ("pure simulator", "hybrid")
    jobs = [DecisionJob(ctx.store, "decide", study, art, n, base, both, chosen, 0)]
    jobs += [DecisionJob(ctx.store, f"controller-{i}", study, art, c.decision_episodes, base, both, chosen, i)
             for i in range(1, len(CONTROLLERS))]  # controller 0, the scripted pusher, is the decision's own run
    return jobs


@dataclass
class DecisionResults:
    artifacts: dict[str, Artifact]

    def frames(self, name: str) -> pd.DataFrame:
        return pd.concat([pd.read_csv(a.file(f"{name}.csv"), keep_default_na=False, na_values=[""]).assign(job=k)
                          for k, a in self.artifacts.items()], ignore_index=True)


def _decided_row(sim_art: Artifact, hyb_art: Artifact) -> dict:
    """One configuration's hybrid estimate against the pure simulator on the same episodes (the two runs from
    one job's artifact or two jobs' on the same seeds): estimate, error, interval, verdict, CPU speedup (the
    medians over runs of the CPU seconds per episode), the simulator's share of the steps and the placements."""
    def read(a, run):
        eps = pd.read_csv(a.file("episodes.csv"))
        runs = pd.read_csv(a.file("runs.csv"), keep_default_na=False, na_values=[""]).set_index("run")
        return eps[eps.run == run].set_index("seed"), runs.loc[run]

    (sim, sim_run), (hyb, hyb_run) = read(sim_art, "pure simulator"), read(hyb_art, "hybrid")
    first = hyb.iloc[0]
    return {"env": ENV_NAMES["push"], "controller": first.controller, "model": first.model,
            "sync_mode": first.sync_mode, "schedule": first.schedule, "sync_interval": int(first.sync_interval),
            "episodes": len(hyb), "pure_simulator_final_state_success": float(sim.simulator_final_state_success.mean()),
            **_estimate(hyb, sim),
            "speedup": float(sim_run.cpu_s_per_episode_median / hyb_run.cpu_s_per_episode_median),
            "simulator_step_share": float(hyb.simulator_steps.mean() / sim.simulator_steps.mean()),
            "imagined_steps_off_surface": int(hyb.imagined_steps_off_surface.sum()),
            **{c: hyb_run[c] for c in PLACEMENT_COLUMNS}}


def candidate_table(cand: DecisionResults) -> pd.DataFrame:
    """``contact_candidates``: each candidate configuration against the pure simulator on the choice episodes."""
    if "candidates-sim" not in cand.artifacts:
        return pd.DataFrame()
    sim = cand.artifacts["candidates-sim"]
    return pd.DataFrame([_decided_row(sim, a) for k, a in sorted(cand.artifacts.items()) if k.startswith("candidate-")])


def decision_table(dec: DecisionResults) -> pd.DataFrame:
    """``contact_decision``: the chosen configuration against the pure simulator on the fresh decision episodes:
    the estimate, its error with the 95% interval and the verdict at :data:`TOLERANCE`, and the speedup in CPU
    seconds (the median over runs of the CPU seconds per episode, as the selection grid measures it)."""
    if "decide" not in dec.artifacts:
        return pd.DataFrame()
    a = dec.artifacts["decide"]
    return pd.DataFrame([_decided_row(a, a)]).drop(columns=["controller"])


def choice_table(dec: DecisionResults) -> pd.DataFrame:
    """``contact_controller_choice``: every push controller's final-state success on the simulator and its hybrid
    estimate under the chosen configuration, on the same episodes, with the error, its interval and both ranks."""
    rows = []
    for k, a in sorted(dec.artifacts.items(), key=lambda kv: (kv[0] != "decide", kv[0])):
        if k != "decide" and not k.startswith("controller-"):
            continue
        eps = pd.read_csv(a.file("episodes.csv"))
        sim, hyb = (eps[eps.run == r].set_index("seed") for r in ("pure simulator", "hybrid"))
        est = _estimate(hyb, sim)
        rows.append({"controller": hyb.controller.iloc[0], "episodes": len(hyb),
                     "simulator_final_state_success": float(sim.simulator_final_state_success.mean()),
                     "hybrid_final_state_success": est["final_state_success"], "error": est["final_state_error"],
                     "error_low": est["final_state_error_low"], "error_high": est["final_state_error_high"]})
    df = pd.DataFrame(rows)
    if len(df):
        df["simulator_rank"] = df.simulator_final_state_success.rank(ascending=False, method="min").astype(int)
        df["hybrid_rank"] = df.hybrid_final_state_success.rank(ascending=False, method="min").astype(int)
    return df


def choice_claim(choice: pd.DataFrame) -> dict:
    """The claim "the hybrid estimate ranks the push controllers as the simulator does": Spearman's rank
    correlation, whether it picks the simulator's best controller, and the largest single error."""
    from scipy.stats import rankdata, spearmanr

    if len(choice) < 3:
        few = "not defined: fewer than 3 controllers"
        return {"controllers": len(choice), "spearman_rho": few, "same_order": False, "same_best": False,
                "largest_error": few, "claim": "not decided: fewer than 3 controllers"}
    rho = float(spearmanr(choice.simulator_final_state_success, choice.hybrid_final_state_success).statistic)
    rho_shown = round(rho, 12) if rho == rho else "not defined: one of the two rankings is constant"
    best_sim = choice.loc[choice.simulator_final_state_success.idxmax(), "controller"]
    best_hyb = choice.loc[choice.hybrid_final_state_success.idxmax(), "controller"]
    worst = choice.loc[choice.error.idxmax()]
    same = bool(best_sim == best_hyb)
    same_order = bool((rankdata(choice.simulator_final_state_success) == rankdata(choice.hybrid_final_state_success)).all())
    claim = ("holds: the same order and the same best controller" if same_order else
             "partly: the same best controller, another order" if same else "does not hold")
    return {"controllers": len(choice), "spearman_rho": rho_shown, "same_order": same_order, "same_best": same,
            "best_on_simulator": best_sim, "best_on_hybrid": best_hyb,
            "largest_error": float(worst.error), "largest_error_controller": worst.controller,
            "largest_error_high": float(worst.error_high), "claim": claim}


# --- the section's stages (hr.report.pipeline walks them) -----------------------------------------------------------

STAGES: tuple[Stage, ...] = (
    # one job per task (controller, dataset, models, validation, benchmark), side by side
    Stage("contact", "09_contact", "contact", (), lambda ctx, up: contact_jobs(ctx),
          lambda ctx, jobs, arts, up: ContactResults({j.task: a for j, a in zip(jobs, arts)}), longest_first=True),
    # PandaPush: the chosen configuration decided on fresh episodes, and the controller choice, side by side
    Stage("contact_candidates", "09_contact", "contact choice", ("contact",), lambda ctx, up: candidate_jobs(ctx, up),
          lambda ctx, jobs, arts, up: DecisionResults({j.kind: a for j, a in zip(jobs, arts)}), longest_first=True),
    Stage("contact_decision", "09_contact", "contact decision", ("contact", "contact_candidates"),
          lambda ctx, up: decision_jobs(ctx, up),
          lambda ctx, jobs, arts, up: DecisionResults({j.kind: a for j, a in zip(jobs, arts)}), longest_first=True),
)
