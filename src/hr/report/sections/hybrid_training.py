"""Beyond the paper: hybrid rollout as a training environment (report section 8).

PPO and SAC with the paper's final hyperparameters train in :class:`hr.hybrid_env.HybridVecEnv` at every N
of ``hybrid_training.sync_intervals`` with each world model of ``hybrid_training.models`` and every seed of
``hybrid_training.seeds``; each run is an independent trial (:func:`hr.hybrid_training.train_hybrid`).
N = 1 is plain simulation, trained here too: one job per learner and seed trains every N of that seed in
turns in one process (:func:`hr.hybrid_training.train_interleaved`), so the N = 1 they are compared with ran
on the same clock (the same neighbours on the other core, the same hour). The runs take the learner's own
budget, environments side by side (``ppo.n_envs``), checkpoint episodes and cadence, and early stop (section
1's settings), so they differ in N alone. Success is always measured on the pure simulator.

Artifacts: ``data/<profile>/hybrid_training/<algo>-s<seed>`` with ``<run>-checkpoints.csv`` (one row per
evaluation, as section 1's) and ``<run>-refresh.csv`` (one row per world-model fit) for every run
``<algo>-N<n>-<model>-s<seed>`` (N = 1: model ``none``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import pandas as pd

from .. import progress, seeds
from ..context import Context
from ..jobs import DIRECT_STEP_S, Job, Stage
from ..store import Artifact, Spec, Store
from .controllers import EPISODE_COST_S, SIMULATOR_SHARE, SOLVED_AT, THROUGHPUT, final_hyper, n_envs

if TYPE_CHECKING:  # hr.hybrid_training loads torch and SB3: imported where a run is made, trained or read
    from ...hybrid_training import HybridTraining

VERSION = 4  # 2: one job per learner and seed, every N of it in turns (N = 1 no longer section 1's); 3: the simulator
# steps' own CPU seconds in every checkpoint (simulator_cpu_s: section 10's break-even prices a step from them); 4: every
# run's arithmetic on one thread (numpy's BLAS and OpenMP too: idle threads had spun on the clock of the runs at N > 1)
IMAGINED_STEP_S = 0.55e-3  # a member's imagined step in HybridVecEnv during PPO's training, besides the learner
NO_MODEL = "none"  # N = 1 trains on the simulator alone
TURN_STEPS = 2048  # learner steps a run trains before it hands on to the next (one PPO rollout of the paper)


# the artifact key's parameter names for the run's fields (the key predates HybridTraining: kept as it was)
_KEY_FIELDS = ("hyper", "timesteps", "batch", "eval_freq", "eval_episodes", "eval_seed", "warmup", "refresh_every",
               "fit", "max_episode_steps", "stop_after")


def run_of(run: HybridTraining) -> dict:
    """(algo, N, model, seed) of a section 8 run (N = 1: model ``none``, it fits none)."""
    return {"algo": run.algo, "sync_interval": run.sync_interval,
            "model": NO_MODEL if run.sync_interval == 1 else run.inputs, "seed": run.seed}


def run_label(run: HybridTraining) -> str:
    """A run's name: ``<algo>-N<n>-<model>-s<seed>``."""
    r = run_of(run)
    return f"{r['algo']}-N{r['sync_interval']}-{r['model']}-s{r['seed']}"


def run_cost(r: HybridTraining) -> float:
    """Estimated core-seconds of one run: the learner's own cost, less what an imagined step saves over a
    simulator step at 1 - 1/N of the steps (PPO; SAC's gradient steps dominate), and the evaluations. An early
    stop is foreseen at N = 1 as for section 1's trainings (:data:`~hr.report.sections.controllers.SOLVED_AT`),
    not at N > 1 (their runs took most of the budget). An imagined step still costs :data:`IMAGINED_STEP_S` (the model call and the
    environment's bookkeeping; calibrated on the quick cold run at 63df11b: 301 CPU s for two N = 10 runs,
    where pricing it at nothing gave 191)."""
    steps = r.timesteps
    if r.sync_interval == 1 and r.stop_after and r.eval_freq:  # plain simulation stops where section 1's runs do
        steps = min(r.timesteps, SOLVED_AT[r.algo] + (r.stop_after - 1) * r.eval_freq)
    saved = steps * (1 - 1 / r.sync_interval) * (DIRECT_STEP_S - IMAGINED_STEP_S) * (r.algo == "ppo")
    evals = steps // r.eval_freq + 1
    return steps / THROUGHPUT[r.algo] - saved + evals * r.eval_episodes * EPISODE_COST_S


@dataclass(frozen=True)
class HybridTrainJob(Job):
    """One learner and seed: its runs at every N (N = 1 first), trained in turns in one process."""

    store: Store
    configs: tuple[HybridTraining, ...]  # the seed's runs (not "run": Job.run builds the artifact)
    numerics: str | None = None

    @property
    def algo(self) -> str:
        return self.configs[0].algo

    @property
    def seed(self) -> int:
        return self.configs[0].seed

    @property
    def simulator_share(self) -> float:  # imagined steps replace 1 - 1/N of PPO's simulator share (--plan)
        costs = [run_cost(r) for r in self.configs]
        return sum(c * SIMULATOR_SHARE[self.algo] / r.sync_interval for c, r in zip(costs, self.configs)) / sum(costs)

    @property
    def label(self) -> str:
        return f"{self.algo}-s{self.seed}"

    @property
    def spec(self) -> Spec:
        key = {"algo": self.algo, "seed": self.seed, "turn_steps": TURN_STEPS,
               "runs": [{"sync_interval": r.sync_interval, "model": run_of(r)["model"],
                         **{k: getattr(r, k) for k in _KEY_FIELDS}} for r in self.configs]}
        return Spec("hybrid_training", self.label, key, {}, VERSION, self.seed, self.numerics)

    @property
    def cost(self) -> float:
        """Estimated core-seconds: the sum of its runs' (:func:`run_cost`)."""
        return sum(run_cost(r) for r in self.configs)

    def build(self, folder):
        from ...hybrid_training import train_interleaved

        outs = train_interleaved(self.configs, TURN_STEPS,
                                 progress=lambda r: progress.reporter(f"hybrid_training/{run_label(r)}"))
        for run, out in zip(self.configs, outs):
            for name, df in out.items():
                df.to_csv(folder / f"{run_label(run)}-{name}.csv", index=False)
        return {}


def describe(cfg, target: float) -> str:
    """What this profile runs in section 8, in words."""
    t = cfg.hybrid_training
    parts = []
    for algo in t.algos:
        c = getattr(cfg, algo)
        stop = (f"stops after {c.stop_after_perfect} checkpoints in a row solved every episode" if c.stop_after_perfect
                else "trains its whole budget")
        parts.append(f"{algo.upper()}: {c.final_timesteps:,} learner steps, {n_envs(cfg, algo)} environment(s) side "
                     f"by side, {c.eval_episodes} pure-simulator checkpoint episodes every {c.eval_freq:,} steps, "
                     f"a run {stop}")
    return (f"Profile **{cfg.name}**: {', '.join(a.upper() for a in t.algos)} at N in {list(t.sync_intervals)}, "
            f"world models {', '.join(t.models)}, seeds {list(t.seeds)}; every N of a seed, N = 1 included, trains in "
            f"turns of {TURN_STEPS:,} learner steps in one process (one clock); {'; '.join(parts)} (section 1's "
            f"settings, so that the runs differ in N alone). The target is {target} pure-simulator success.")


def hybrid_training_jobs(ctx: Context) -> list[HybridTrainJob]:
    """The grid: every algorithm x N x world model (N = 1 needs none) x seed, one job per algorithm and seed
    holding that seed's runs (N = 1 first), trained in turns."""
    from ...hybrid_training import HybridTraining

    cfg, t = ctx.cfg, ctx.cfg.hybrid_training
    wm = cfg.world_model
    fit = {"hidden": wm.hidden, "epochs": t.fit_epochs, "batch_size": wm.batch_size, "learning_rate": wm.learning_rate,
           "validation_fraction": wm.validation_fraction}
    jobs: list[HybridTrainJob] = []
    for algo in t.algos:
        c = getattr(cfg, algo)
        common = {"hyper": final_hyper(ctx, algo), "timesteps": c.final_timesteps, "batch": n_envs(cfg, algo),
                  "eval_freq": c.eval_freq, "eval_episodes": c.eval_episodes,
                  "eval_seed": seeds.episode_base(cfg, "checkpoint"), "warmup": t.warmup,
                  "refresh_every": t.refresh_every, "fit": fit, "max_episode_steps": cfg.evaluation.max_episode_steps,
                  "stop_after": c.stop_after_perfect}
        for seed in t.seeds:
            runs = tuple(HybridTraining(algo=algo, sync_interval=n, inputs=model, seed=seed, **common)
                         for n in sorted(t.sync_intervals) for model in (t.models[:1] if n == 1 else t.models))
            jobs.append(HybridTrainJob(ctx.store, runs, c.numerics))
    return jobs


@dataclass
class HybridTrainingResults:
    jobs: list[Job]
    artifacts: list[Artifact]

    def frames(self, name: str) -> pd.DataFrame:
        """Every run's ``curve`` (its checkpoints, the learner's steps as ``learner_steps`` and the pure
        simulator's success as ``success``) or ``refresh`` rows (none at N = 1), with the run's algo, N, model
        and seed in front."""
        out = []
        for j, a in zip(self.jobs, self.artifacts):
            for run in j.configs:
                if name == "curve":
                    df = pd.read_csv(a.file(f"{run_label(run)}-checkpoints.csv")).rename(
                        columns={"timesteps": "learner_steps", "success_rate": "success"})
                else:
                    df = pd.read_csv(a.file(f"{run_label(run)}-{name}.csv"))
                    if df.empty:  # N = 1 fits no world model
                        continue
                out.append(df.assign(**run_of(run)))
        if not out:
            from ...hybrid_training import REFRESH_COLUMNS

            return pd.DataFrame(columns=["algo", "sync_interval", "model", "seed", *REFRESH_COLUMNS])
        df = pd.concat(out, ignore_index=True)
        return df[["algo", "sync_interval", "model", "seed"] + [c for c in df.columns
                                                               if c not in ("algo", "sync_interval", "model", "seed")]]


QUANTITIES = ("learner_steps", "simulator_steps", "cpu_s", "wall_s")  # what the crossing is measured in


def summary_table(res: HybridTrainingResults) -> pd.DataFrame:
    """``hybrid_training``: one row per run: learner and simulator steps, CPU and wall seconds (evaluations
    left out) to 0.95 pure-simulator success (interpolated between checkpoints, :func:`first_reaching`; NaN:
    never within the budget), whether it reached it, the success of its last checkpoint (with an early stop
    that is where the run stopped, not the full budget) and the run's totals there."""
    from ...hybrid_training import SUCCESS_TARGET, first_reaching

    curves = res.frames("curve")
    rows = []
    for (algo, n, model, seed), c in curves.groupby(["algo", "sync_interval", "model", "seed"], sort=False):
        last = c.iloc[-1]
        row = {"algo": algo, "sync_interval": int(n), "model": model, "seed": int(seed)}
        row.update({f"{q}_to_095": first_reaching(c, q, success="success") for q in QUANTITIES})
        row.update({"reached_095": bool(c.success.max() >= SUCCESS_TARGET),
                    "last_checkpoint_success": float(last.success)})
        row.update({q: float(last[q]) for q in QUANTITIES})
        row["simulator_cpu_s"] = float(last["simulator_cpu_s"]) if "simulator_cpu_s" in c else float("nan")
        rows.append(row)
    return pd.DataFrame(rows)


def step_cost_s(summary: pd.DataFrame) -> float:
    """A simulator step's CPU seconds in these runs: their simulator steps' own CPU time (the stepping thread's,
    :attr:`hr.stepper.BatchStepper.simulator_cpu_s`) over their count, every run pooled; on the clock the runs'
    CPU seconds were measured on. NaN where the runs did not record it (an artifact before version 3)."""
    if "simulator_cpu_s" not in summary or summary.simulator_cpu_s.isna().any() or not summary.simulator_steps.sum():
        return float("nan")
    return float(summary.simulator_cpu_s.sum() / summary.simulator_steps.sum())


def _censored_median(g: pd.DataFrame, q: str) -> tuple[float, bool]:
    """The median over seeds of ``q`` to 0.95, a seed that never reached it entered at its run's total (it
    would have needed more); decided only where more than half of the seeds reached it (the median is then
    a measured crossing, not a censored one)."""
    values = g[f"{q}_to_095"].where(g.reached_095, g[q])
    return float(values.median()), bool(g.reached_095.sum() * 2 > len(g))


def gains_table(summary: pd.DataFrame) -> pd.DataFrame:
    """Per (algo, N, model), a survival-style summary: seeds that reached 0.95 (k of n), the median simulator
    steps, CPU and wall seconds to it with the censored seeds at their budget (:func:`_censored_median`),
    and the ratio to N = 1 only where every seed here and at N = 1 reached it (else NaN, shown as "not
    decided"). The comparison is made on CPU seconds: runs share the cores, two at a time."""
    rows = []
    for (algo, n, model), g in summary.groupby(["algo", "sync_interval", "model"], sort=False):
        base = summary[(summary.algo == algo) & (summary.sync_interval == 1)]
        row = {"algo": algo, "sync_interval": int(n), "model": model, "seeds": int(len(g)),
               "seeds_reaching_095": int(g.reached_095.sum())}
        every = bool(g.reached_095.all() and len(base) and base.reached_095.all())
        for q in ("simulator_steps", "cpu_s", "wall_s"):
            med, decided = _censored_median(g, q)
            row[f"median_{q}_to_095"] = med if decided else float("nan")
            row[f"{q}_vs_n1"] = med / _censored_median(base, q)[0] if every else float("nan")
        row["last_checkpoint_success_mean"] = float(g.last_checkpoint_success.mean())
        rows.append(row)
    return pd.DataFrame(rows)


def misled_table(res: HybridTrainingResults, hybrid_at: float = 0.9, simulator_below: float = 0.5) -> pd.DataFrame:
    """Where imagined steps mislead the learner: evaluations at which the hybrid environment's own episodes
    succeeded at >= ``hybrid_at`` (observed state) while the same policy reached < ``simulator_below`` on the
    pure simulator; per (algo, N, model), their count and share of the evaluations, and the largest gap
    between the hybrid environment's success and the pure simulator's at one evaluation."""
    curves = res.frames("curve")
    curves = curves[curves.sync_interval > 1]
    rows = []
    for (algo, n, model), c in curves.groupby(["algo", "sync_interval", "model"], sort=False):
        bad = (c.hybrid_success >= hybrid_at) & (c.success < simulator_below)
        rows.append({"algo": algo, "sync_interval": int(n), "model": model, "evaluations": int(len(c)),
                     "misled": int(bad.sum()), "misled_share": float(bad.mean()),
                     "largest_gap": float((c.hybrid_success - c.success).max()),
                     "hybrid_success_mean": float(c.hybrid_success.mean()),
                     "hybrid_simulator_success_mean": float(c.hybrid_simulator_success.mean()),
                     "simulator_success_mean": float(c.success.mean())})
    return pd.DataFrame(rows)


NOT_REACHED = {  # what an empty number means, written in its place in the report's tables
    **{f"{q}_to_095": "not reached within the budget" for q in QUANTITIES},
    **{f"median_{q}_to_095": "not decided: half of the seeds or more never reached 0.95"
       for q in ("simulator_steps", "cpu_s", "wall_s")},
    **{f"{q}_vs_n1": "not decided: a seed here or at N = 1 never reached 0.95" for q in ("simulator_steps", "cpu_s",
                                                                                          "wall_s")},
}


def shown(table: pd.DataFrame) -> pd.DataFrame:
    """A summary or gains table as the report writes it: an empty number says why (:data:`NOT_REACHED`)."""
    out = table.copy()
    for col, why in NOT_REACHED.items():
        if col in out and out[col].isna().any():
            out[col] = out[col].astype(object).where(out[col].notna(), why)
    return out


def answer(gains: pd.DataFrame, misled: pd.DataFrame) -> str:
    """The section's answer in words, from the measured tables: a configuration is faster only where its
    CPU-seconds ratio to N = 1 is decided (every seed of both reached 0.95) and below 1."""
    decided = gains[(gains.sync_interval > 1) & gains.cpu_s_vs_n1.notna()]
    faster = decided[decided.cpu_s_vs_n1 < 1.0]
    parts = []
    for algo, g in gains.groupby("algo", sort=False):
        base = g[g.sync_interval == 1].iloc[0]
        if base.seeds_reaching_095 < base.seeds:
            parts.append(f"{algo.upper()} at N = 1 reached 0.95 on {base.seeds_reaching_095} of {base.seeds} seeds, "
                         "so no configuration's ratio to it is decided")
            continue
        hybrid = g[g.sync_interval > 1]
        ok = hybrid[hybrid.cpu_s_vs_n1.notna()].sort_values("cpu_s_vs_n1")
        if ok.empty:
            counts = ", ".join(f"N = {r.sync_interval} {r.seeds_reaching_095} of {r.seeds}" for r in hybrid.itertuples())
            parts.append(f"{algo.upper()}: no hybrid configuration reached 0.95 pure-simulator success on every seed "
                         f"({counts}), so none is decided faster (N = 1: median {base.median_cpu_s_to_095:.0f} CPU s)")
            continue
        b = ok.iloc[0]
        verdict = "faster" if b.cpu_s_vs_n1 < 1 else "slower"
        parts.append(f"{algo.upper()}: the best hybrid configuration, N = {b.sync_interval} with the {b.model} model, "
                     f"reached 0.95 on {b.seeds_reaching_095} of {b.seeds} seeds in a median {b.median_cpu_s_to_095:.0f} "
                     f"CPU s and {b.median_simulator_steps_to_095:.0f} simulator steps: {b.cpu_s_vs_n1:.2f}x the CPU time "
                     f"({b.wall_s_vs_n1:.2f}x the wall time) and {b.simulator_steps_vs_n1:.2f}x the simulator steps of "
                     f"N = 1 ({base.median_cpu_s_to_095:.0f} CPU s, {base.median_simulator_steps_to_095:.0f} steps; {verdict})")
    misled_runs = int(misled.misled.sum()) if len(misled) else 0
    evaluations = int(misled.evaluations.sum()) if len(misled) else 0
    gap = float(misled.largest_gap.max()) if len(misled) else float("nan")
    tail = (f"Imagined steps misled the learner at {misled_runs} of {evaluations} hybrid evaluations (the hybrid "
            "environment's episodes at >= 0.9 success while the pure simulator gave < 0.5); the largest gap between "
            f"the success the hybrid environment reported and the pure simulator's at one evaluation was {gap:.2f}.")
    head = (f"{len(faster)} hybrid configuration(s) reached 0.95 on every seed in less CPU time than plain simulation. "
            if len(faster) else "No hybrid configuration is decided to reach 0.95 in less CPU time than plain simulation. ")
    return head + "; ".join(parts) + ". " + tail


# --- the section's stages (hr.report.pipeline walks them) -----------------------------------------------------------

STAGES: tuple[Stage, ...] = (
    # training in the hybrid environment: independent runs, each timing itself on one core
    Stage("hybrid_training", "08_hybrid_training", "hybrid training", (), lambda ctx, up: hybrid_training_jobs(ctx),
          lambda ctx, jobs, arts, up: HybridTrainingResults(list(jobs), list(arts)), longest_first=True),
)
