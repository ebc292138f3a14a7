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
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pandas as pd

from ... import contact
from ...engine import CompiledWorldModel
from .. import seeds
from ..context import Context
from ..jobs import DIRECT_STEP_S, Job, Stage
from ..store import Artifact, Spec, Store

VERSION = 3  # 2: the push controller slows near the goal and stops there; 3: section 9's own seeds, the
# simulator read from PyBullet every step, teleports recorded, CPU-time runs, the faithful path through env.step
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
    episodes: int
    batch: int
    controller_episodes: int
    faithful_episodes: int
    seed: int  # the datasets' episodes
    eval_seed: int  # the controller check's
    bench_seed: int  # the benchmark's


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
        sim = DIRECT_STEP_S * (2.0 if self.task == "push" else 1.0)
        episodes = p.dataset_episodes + p.validation_episodes + p.controller_episodes
        configs = 1 + len(p.models) * len(p.sync_modes) * (len(p.sync_intervals) - 1)
        rollouts = configs * p.episodes * sum(1 / n for n in p.sync_intervals) / len(p.sync_intervals)
        # a step: the simulator's and 0.7 ms of the controller and bookkeeping; a fresh environment (PandaPush
        # only, contact.Task.environments) 70 ms; calibrated on the quick profile (reach 86, push 250 CPU s)
        make_s = 0.0 if contact.task(self.task).reusable else 0.07
        return ((episodes + rollouts) * p.steps * (sim + 0.7e-3) + make_s * (episodes + configs * p.episodes) +
                len(p.models) * p.epochs * p.dataset_episodes * p.steps * 2e-5)

    def build(self, folder):
        import torch
        from threadpoolctl import threadpool_limits

        torch.set_num_threads(1)
        with threadpool_limits(limits=1):
            frames = study(self.task, self.params)
        for name, df in frames.items():
            df.to_csv(folder / f"{name}.csv", index=False)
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
    models = {f: contact.fit(f, train, p.hidden, p.epochs, p.batch_size, p.learning_rate, p.seed)
              for f in p.models}
    compiled = {f: CompiledWorldModel(m) for f, m in models.items()}
    probe = t.make(1)
    dt = probe.unwrapped.sim.dt  # the control step, for the Markov model's finite-difference velocity
    probe.close()
    one_step, drift, leave = [], [], []
    for f, step in compiled.items():
        one_step.append(contact.one_step(t, f, step, val))
        imagined = contact.open_loop(f, step, val, p.drift_horizon, dt)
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
    hybrid, episodes = _benchmark(t, compiled, {f: contact.one_at_a_time(m) for f, m in models.items()}, ep_seeds, p)
    ctrl = pd.concat([r.summaries(t) for r in controller], ignore_index=True).assign(
        task=t.name, episode=range(p.controller_episodes))
    return {"controller": ctrl, "one_step": pd.DataFrame(one_step), "drift": pd.DataFrame(drift),
            "leave": pd.DataFrame(leave, columns=["task", "model", "episode", "leaves_at_step"]), "hybrid": hybrid,
            "hybrid_episodes": episodes}


def _benchmark(t, compiled: dict, faithful: dict, ep_seeds: list[int], p: ContactStudy) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Every (family, mode, N) on the compiled path, batches of ``batch`` (each batch a timing run), and the
    paper-faithful path (reset sync, its first ``faithful_episodes`` episodes, one run each): per
    configuration the means, the teleports' placement records and the median CPU seconds per episode over
    the runs; per episode (compiled path) the summaries the section's answer is decided on."""
    rows, episodes = [], []

    def run(path, f, step, mode, n, seeds_):
        size = p.batch if path == "compiled" else 1
        recs = [contact.rollout(t, step, f, n, p.steps, seeds_[lo:lo + size], mode, faithful=path != "compiled")
                for lo in range(0, len(seeds_), size)]
        s = pd.concat([r.summaries(t) for r in recs], ignore_index=True)
        pl = pd.DataFrame([x for r in recs for x in r.placements],
                          columns=["member", "step", "arm_error_m", "cube_jump_m", "cube_lifted_m"])
        per_episode = [r.cpu_seconds / len(r.goal) for r in recs]
        rows.append({"task": t.name, "path": path, "model": f, "sync_mode": mode, "sync_interval": n,
                     "episodes": len(s), **s.mean().to_dict(), "seconds": sum(r.seconds for r in recs),
                     "cpu_seconds": sum(r.cpu_seconds for r in recs), "runs": len(recs),
                     "cpu_s_per_episode_median": float(np.median(per_episode)), "teleports": len(pl),
                     "arm_error_mm_mean": 1e3 * pl.arm_error_m.mean() if len(pl) else np.nan,
                     "arm_error_mm_max": 1e3 * pl.arm_error_m.max() if len(pl) else np.nan,
                     "placements_beyond_tolerance": int((pl.arm_error_m > contact.PLACEMENT_TOLERANCE).sum()),
                     "cube_jump_mm_mean": 1e3 * pl.cube_jump_m.mean() if len(pl) else np.nan,
                     "cube_jump_mm_max": 1e3 * pl.cube_jump_m.max() if len(pl) else np.nan,
                     "cubes_lifted": int((pl.cube_lifted_m > 0).sum())})
        if path == "compiled":
            episodes.append(s.assign(task=t.name, model=f, sync_mode=mode, sync_interval=n, episode=range(len(s)),
                                     seed=seeds_[:len(s)]))

    for path, steps, seeds_ in (("compiled", compiled, ep_seeds), ("paper-faithful", faithful,
                                                                   ep_seeds[:p.faithful_episodes])):
        run(path, "none", None, "reset", 1, seeds_)
        for f, step in steps.items():
            for mode in (p.sync_modes if path == "compiled" else ("reset",)):
                for n in sorted(x for x in p.sync_intervals if x > 1):
                    run(path, f, step, mode, n, seeds_)
    df = pd.DataFrame(rows)
    base = df[df.sync_interval == 1].set_index("path").cpu_s_per_episode_median
    df = df.assign(speedup=base.reindex(df.path).to_numpy() / df.cpu_s_per_episode_median.to_numpy())
    return df, pd.concat(episodes, ignore_index=True)


def contact_jobs(ctx: Context) -> list[ContactJob]:
    c = ctx.cfg.contact
    study = ContactStudy(**{f.name: getattr(c, f.name) for f in dataclasses.fields(ContactStudy)
                            if f.name not in ("seed", "eval_seed", "bench_seed")},
                         seed=seeds.episode_base(ctx.cfg, "contact_dataset"),
                         eval_seed=seeds.episode_base(ctx.cfg, "contact_controller"),
                         bench_seed=seeds.episode_base(ctx.cfg, "contact_benchmark"))
    return [ContactJob(ctx.store, task, study) for task in c.tasks]


@dataclass
class ContactResults:
    artifacts: dict[str, Artifact]

    def frames(self, name: str) -> pd.DataFrame:
        return pd.concat([pd.read_csv(a.file(f"{name}.csv")) for a in self.artifacts.values()], ignore_index=True)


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
    from .fidelity import paired_error_interval

    df = res.frames("hybrid")
    df = df[df.path == "compiled"]
    eps = res.frames("hybrid_episodes")
    rows = []
    for (task, model, mode), g in df[df.sync_interval > 1].groupby(["task", "model", "sync_mode"], sort=False):
        base = df[(df.task == task) & (df.sync_interval == 1)]
        sim = eps[(eps.task == task) & (eps.sync_interval == 1)].set_index("seed")
        for _, r in pd.concat([base, g]).iterrows():
            e = eps[(eps.task == task) & (eps.sync_interval == r.sync_interval) &
                    (eps.model == r.model) & (eps.sync_mode == r.sync_mode)].set_index("seed")
            row = {"env": ENV_NAMES[task], "controller": CONTROLLER_NAMES[task], "model": model, "sync_mode": mode,
                   "sync_interval": int(r.sync_interval), "episodes": int(r.episodes),
                   "pure_simulator_final_state_success": float(sim.simulator_final_state_success.mean())}
            for kind in ("final_state", "any_time"):
                mine = e[f"{kind}_success"].to_numpy(bool)
                truth = sim[f"simulator_{kind}_success"].reindex(e.index).to_numpy(bool)
                low, high = paired_error_interval(mine, truth)
                row[f"{kind}_success"] = float(mine.mean())
                row[f"{kind}_error"] = abs(float(mine.mean()) - float(truth.mean()))
                row[f"{kind}_error_low"], row[f"{kind}_error_high"] = low, high
            row["estimate_verdict"] = verdict(row["final_state_error_low"], row["final_state_error_high"], row["episodes"])
            row.update({"simulator_own_final_state_success": r.simulator_final_state_success,
                        "simulator_own_any_time_success": r.simulator_any_time_success,
                        "teleports": int(r.teleports), "arm_error_mm_mean": r.arm_error_mm_mean,
                        "arm_error_mm_max": r.arm_error_mm_max,
                        "placements_beyond_tolerance": int(r.placements_beyond_tolerance),
                        "cube_jump_mm_mean": r.cube_jump_mm_mean, "cubes_lifted": int(r.cubes_lifted),
                        "runs": int(r.runs), "speedup": r.speedup})
            rows.append(row)
    out = pd.DataFrame(rows)
    for c in ("arm_error_mm_mean", "arm_error_mm_max", "cube_jump_mm_mean"):
        if c in out:
            out[c] = out[c].astype(object).where(out[c].notna(), "no teleport")
    return out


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
            f"prices this section's jobs at {need:.2f} core-hours then, against {now:.2f} now (every PandaPush "
            "episode runs in a fresh PyBullet environment, for each configuration).")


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
    for (env, model, mode), g in table.groupby(["env", "model", "sync_mode"], sort=False):
        n_max, worst, stopped = 1, 0.0, "every N of the grid"
        for _, r in g[g.sync_interval > 1].sort_values("sync_interval").iterrows():
            if r.estimate_verdict != "within":
                stopped = f"N = {int(r.sync_interval)}: {r.estimate_verdict}"
                break
            n_max, worst = int(r.sync_interval), max(worst, float(r.final_state_error))
        there = g[g.sync_interval == n_max].iloc[0]
        rows.append({"env": env, "model": model, "sync_mode": mode,
                     "pure_simulator_final_state_success": float(there.pure_simulator_final_state_success),
                     "keeps_up_to_n": n_max, "largest_error_up_to_there": worst, "stopped_by": stopped,
                     "simulator_own_final_state_success_there": float(there.simulator_own_final_state_success),
                     "speedup_there": float(there.speedup)})
    return pd.DataFrame(rows)


def answer(keeps: pd.DataFrame, table: pd.DataFrame) -> str:
    """The section's answer in words, from :func:`keeps_up_to` and the benchmark table: per sync mode, how far
    the hybrid rollout's own estimate is shown within the tolerance of the pure simulator's; the simulator's
    own success under each mode is context, not the headline."""
    push = keeps[keeps.env == ENV_NAMES["push"]]
    if push.empty:
        return "PandaPush was not run in this profile, so this run has no answer on contact."
    parts = []
    for mode, g in push.groupby("sync_mode", sort=False):
        best = g.sort_values(["keeps_up_to_n", "speedup_there"], ascending=False).iloc[0]
        each = ", ".join(f"{r.model} N = {r.keeps_up_to_n}" for r in g.itertuples())
        if best.keeps_up_to_n == 1:
            parts.append(f"with {mode} sync no model's estimate is shown within {TOLERANCE:g} of the pure simulator's "
                         f"final-state success ({best.pure_simulator_final_state_success:.2f}) at any N > 1 ({each}; "
                         f"{best.stopped_by})")
        else:
            parts.append(f"with {mode} sync the estimate is shown within {TOLERANCE:g} up to N = {best.keeps_up_to_n} "
                         f"for the {best.model} model ({best.speedup_there:.2f}x on the compiled path, CPU seconds; {each})")
    reach = keeps[keeps.env == ENV_NAMES["reach"]]
    reach_text = (f" On PandaReach (no contact) the best estimate is shown within {TOLERANCE:g} up to N = "
                  f"{int(reach.keeps_up_to_n.max())}." if len(reach) else "")
    placed = table[(table.env == ENV_NAMES["push"]) & (table.teleports > 0)]
    teleport_text = ""
    if len(placed):
        teleport_text = (f" Teleports on PandaPush: {int(placed.teleports.sum())} placements, arm error up to "
                         f"{pd.to_numeric(placed.arm_error_mm_max).max():.1f} mm "
                         f"({int(placed.placements_beyond_tolerance.sum())} beyond "
                         f"{1e3 * contact.PLACEMENT_TOLERANCE:.0f} mm), {int(placed.cubes_lifted.sum())} imagined cubes "
                         "lifted out of the table.")
    return ("Decided on the hybrid rollout's own estimate (final-state success on the observed state) against the "
            "pure simulator's on the same episodes, as section 5 decides fidelity: on PandaPush "
            + "; ".join(parts) + "." + reach_text + " The simulator's own success is not the answer: under reset sync "
            "it executed one action in N, under teleport its state is one the model placed." + teleport_text)


# --- the section's stages (hr.report.pipeline walks them) -----------------------------------------------------------

STAGES: tuple[Stage, ...] = (
    # one job per task (controller, dataset, models, validation, benchmark), side by side
    Stage("contact", "09_contact", "contact", (), lambda ctx, up: contact_jobs(ctx),
          lambda ctx, jobs, arts, up: ContactResults({j.task: a for j, a in zip(jobs, arts)}), longest_first=True),
)
