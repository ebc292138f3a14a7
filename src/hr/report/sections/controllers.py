"""The controllers section: sweeps, final controllers, the evaluation protocol, the lambda probe.

Every trained controller and every evaluation is a cached artifact built by a job that a worker process
can run (``hr.report.executor.map_trials``); the functions here only assemble jobs and tables.

Artifacts (under ``data/<profile>/``):
    sweeps/<algo>-lr..-g..-<n_steps|bs>..-<key>/   model.zip, metrics.json   (one per sweep configuration)
    controllers/<algo>-final-s<seed>-<key>/        model.zip, checkpoints.csv   (one per final seed)
    controllers/grpo-untrained-<key>/              model.zip                 (the control: no learning)
    evaluations/<controller>-<mode>-<key>/         episodes.csv
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import pandas as pd

from ...controllers.evaluation import check_mode, run_episodes, summarize
from .. import progress, seeds
from ..context import Context
from ..jobs import Job, Stage, algo_of_controller
from ..store import Artifact, Spec, Store

# measured training throughput (env steps/s, one thread, two trainings at once on a 2-core machine, portable
# numerics; PPO with ppo.n_envs = 8 environments); orders jobs, longest first, and feeds --plan
THROUGHPUT = {"ppo": 550.0, "sac": 50.0, "grpo": 450.0}  # SAC: native numerics (portable: ~14); quick cold run
# training steps at which the final controllers first solved every checkpoint episode in the quick profile's
# cold runs (the largest over seeds): with an early stop, --plan prices a training at this plus the checkpoints
# it then waits for, not at its whole budget
SOLVED_AT = {"ppo": 70_000, "sac": 15_000, "grpo": 8_192}
TASK_THROUGHPUT = {"FetchReach-v4": 150.0}  # SAC with HER, the RL Zoo's recipe (64-64 networks): steps/s here, measured
SIMULATOR_SHARE = {"ppo": 0.55, "sac": 0.1, "grpo": 0.45}  # of a training's cost, checkpoints included (--plan)
EPISODE_COST_S = 0.02  # one evaluation episode, ~15 steps of simulator + policy (quick cold run)
TRAIN_VERSION = 2  # 2: reproducible resets (hr.envs.ReproducibleResets)
EVAL_VERSION = 1


# --- jobs ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Checkpoints:
    """A final training's checkpoint evaluations (:func:`hr.controllers.training.train`'s keyword
    arguments): every ``eval_freq`` steps ``eval_episodes`` episodes from ``eval_seed``, the best kept; an early
    stop after ``stop_after_perfect`` perfect checkpoints in a row (0: none)."""

    eval_freq: int
    eval_episodes: int
    eval_seed: int
    eval_mode: str
    stop_after_perfect: int


@dataclass(frozen=True)
class Scoring:
    """How a sweep configuration is scored: ``episodes`` deterministic episodes from ``seed``."""

    episodes: int
    seed: int


@dataclass(frozen=True)
class SharedSweep:
    """The sweep configuration a final training also is (the same settings and seed): its hyperparameters,
    the sweep budget at which it is read, and its scoring (``sweep_metrics.json``)."""

    hyper: Mapping[str, Any]
    timesteps: int
    score: Scoring


def _fields(obj) -> dict[str, Any]:
    """A parameter object as the artifact key has always had it: its fields, or {} for none."""
    return dataclasses.asdict(obj) if obj is not None else {}


@dataclass(frozen=True)
class TrainJob(Job):
    store: Store
    stage: str  # "sweeps" or "controllers"
    label: str
    algo: str
    hyper: Mapping[str, Any]  # SB3's keyword arguments
    timesteps: int
    seed: int
    checkpoint: Checkpoints | None = None  # final trainings
    score: Scoring | None = None  # sweep configurations
    max_episode_steps: int = 50
    numerics: str | None = None  # the training's numerical mode (hr.numerics); None: the run's
    n_envs: int = 1  # environments collected side by side (PPO: ppo.n_envs)
    sweep: SharedSweep | None = None  # a final training that is also a sweep configuration
    task: str | None = None  # another task than PandaReach-v3 (hr.task): section 10's trained controller

    @property
    def simulator_share(self) -> float:  # PandaReach's step in a training step: PPO 1.0 of 1.8 ms, SAC's gradient step dominates
        return SIMULATOR_SHARE[self.algo]

    @property
    def params(self) -> dict[str, Any]:
        extra = {"n_envs": self.n_envs} if self.n_envs != 1 else {}  # one environment: the key as before
        if self.task is not None:
            extra["task"] = self.task
        if self.sweep is not None:
            extra["sweep"] = {"timesteps": self.sweep.timesteps, "score": _fields(self.sweep.score)}
        return {"algo": self.algo, "hyper": dict(self.hyper), "timesteps": self.timesteps, "seed": self.seed,
                "checkpoint": _fields(self.checkpoint), "score": _fields(self.score),
                "max_episode_steps": self.max_episode_steps, **extra}

    @property
    def spec(self) -> Spec:
        return Spec(self.stage, self.label, self.params, {}, TRAIN_VERSION, self.seed, self.numerics)

    @property
    def steps_expected(self) -> int:
        """The steps this training is expected to run: its budget, or with an early stop (and the quick
        profile's checkpoint cadence) about where the quick profile's seeds stopped (:data:`SOLVED_AT`)."""
        c = self.checkpoint
        stop, freq = (c.stop_after_perfect, c.eval_freq) if c is not None else (0, 0)
        if not (stop and freq):
            return self.timesteps
        return min(self.timesteps, max(SOLVED_AT[self.algo] + (stop - 1) * freq,
                                       self.sweep.timesteps if self.sweep is not None else 0))

    @property
    def cost(self) -> float:
        """Estimated core-seconds on a 2-core machine like the one the profiles were sized on."""
        c = self.checkpoint
        freq = c.eval_freq if c is not None else 0
        steps = self.steps_expected
        evals = (steps // freq if freq else 1) if c is not None else 0
        episodes = evals * (c.eval_episodes if c is not None else 0) + (
            self.score.episodes if self.score is not None else 0) + (
            self.sweep.score.episodes if self.sweep is not None else 0)
        rate = THROUGHPUT[self.algo] if self.task is None else TASK_THROUGHPUT[self.task]
        return steps / rate + episodes * EPISODE_COST_S


    def build(self, folder):
        from ...controllers.training import load_model, make_model, train

        job = self
        if job.timesteps == 0:  # the untrained control: the initial policy of this seed
            make_model(job.algo, job.hyper, job.seed).save(folder / "model.zip")
            return {}
        result = train(job.algo, job.hyper, job.timesteps, job.seed, max_episode_steps=job.max_episode_steps,
                       progress=progress.reporter(f"{job.stage}/{job.label}"), n_envs=job.n_envs,
                       snapshot_at=job.sweep.timesteps if job.sweep is not None else 0,
                       task=job.task, **_fields(job.checkpoint))
        result.model.save(folder / "model.zip")
        if job.sweep is not None:  # the sweep configuration this training also is: its model at the sweep budget
            (folder / "sweep-model.zip").write_bytes(result.snapshot.saved)
            swept = load_model(job.algo, folder / "sweep-model.zip")
            s = job.sweep.score
            m = summarize(run_episodes(swept, "deterministic", s.episodes, s.seed, job.max_episode_steps))
            (folder / "sweep_metrics.json").write_text(json.dumps(
                {**m, "timesteps": job.sweep.timesteps, "train_wall_s": result.snapshot.wall_s}, indent=2))
        if len(result.checkpoints):
            result.checkpoints.to_csv(folder / "checkpoints.csv", index=False)
        if job.score is not None:
            episodes = run_episodes(result.model, "deterministic", job.score.episodes, job.score.seed,
                                    job.max_episode_steps)
            (folder / "metrics.json").write_text(json.dumps(summarize(episodes), indent=2))
        return {}


@dataclass(frozen=True)
class EvalJob(Job):
    store: Store
    controller: str  # table name: ppo, sac, grpo, grpo_untrained
    algo: str
    model: Artifact
    mode: str
    episodes: int
    seed: int
    max_episode_steps: int
    policy_overrides: dict[str, Any] = field(default_factory=dict)
    purpose: str = "evaluation"

    @property
    def label(self) -> str:
        extra = "".join(f"-{k}{v}" for k, v in sorted(self.policy_overrides.items()))
        return f"{self.controller}-{self.mode}{extra}"

    @property
    def spec(self) -> Spec:
        params = {"mode": self.mode, "episodes": self.episodes, "seed": self.seed,
                  "max_episode_steps": self.max_episode_steps, "policy_overrides": self.policy_overrides}
        return Spec("evaluations", self.label, params, {"model": self.model}, EVAL_VERSION, self.seed)

    @property
    def cost(self) -> float:
        return self.episodes * EPISODE_COST_S * (3 if self.mode == "deterministic" and self.algo == "grpo" else 1)


    def check(self) -> None:
        check_mode(self.algo, self.mode)

    def build(self, folder):
        from ...controllers.training import load_model

        model = load_model(self.algo, self.model.file("model.zip"))
        for name, value in self.policy_overrides.items():
            setattr(model.policy, name, value)
        run_episodes(model, self.mode, self.episodes, self.seed, self.max_episode_steps).to_csv(
            folder / "episodes.csv", index=False)
        return {}


# --- hyperparameters from the profile -----------------------------------------------------------------


def final_hyper(ctx: Context, algo: str) -> dict[str, Any]:
    c = getattr(ctx.cfg, algo)
    if algo == "ppo":
        return {"learning_rate": c.learning_rate, "gamma": c.gamma, "n_steps": c.n_steps, "batch_size": c.batch_size}
    if algo == "sac":
        return {"learning_rate": c.learning_rate, "gamma": c.gamma, "batch_size": c.batch_size,
                "learning_starts": c.learning_starts}
    return {"learning_rate": c.learning_rate, "n_steps": c.n_steps, "batch_size": c.batch_size,
            "n_epochs": c.n_epochs, "gamma": c.gamma, "gae_lambda": c.gae_lambda, "ent_coef": c.ent_coef,
            "clip_range": c.clip_range, "vf_coef": c.vf_coef, "group_size": c.group_size, "top_k": c.top_k,
            "step_scale": c.step_scale, "action_penalty": c.action_penalty}


SWEEP_AXES = {"ppo": ("learning_rate", "gamma", "n_steps"), "sac": ("learning_rate", "gamma", "batch_size")}


def _sweep_axes(cfg, algo: str) -> tuple[tuple, tuple, tuple]:
    """The sweep grid's three axes (as :data:`SWEEP_AXES` names them) under profile ``cfg``."""
    c = getattr(cfg, algo)
    return c.sweep_learning_rates, c.sweep_gammas, c.sweep_n_steps if algo == "ppo" else c.sweep_batch_sizes


def sweep_grid(ctx: Context, algo: str) -> list[dict[str, Any]]:
    base = final_hyper(ctx, algo)
    grid = []
    for lr, gamma, x in itertools.product(*_sweep_axes(ctx.cfg, algo)):
        hyper = dict(base, learning_rate=lr, gamma=gamma, **{SWEEP_AXES[algo][2]: x})
        if algo == "ppo":  # keep SB3's constraint that a rollout splits into whole minibatches
            hyper["batch_size"] = min(hyper["batch_size"], x)
        grid.append(hyper)
    return grid


def _grid_size(cfg, algo: str) -> int:
    return math.prod(len(axis) for axis in _sweep_axes(cfg, algo))


def _sweep_label(algo: str, hyper: dict[str, Any]) -> str:
    a, b, c = SWEEP_AXES[algo]
    return f"{algo}-lr{hyper[a]:g}-g{hyper[b]:g}-{'ns' if c == 'n_steps' else 'bs'}{hyper[c]}"


def n_envs(cfg, algo: str) -> int:
    """Environments an algorithm's trainings collect from side by side: PPO ``ppo.n_envs``, else one."""
    return cfg.ppo.n_envs if algo == "ppo" else 1


def _shared_sweep(ctx: Context, algo: str, seed: int) -> SharedSweep | None:
    """The sweep configuration that the final training of ``seed`` also is (the final hyperparameters at the
    sweep's seed, budget within the final's), as ``TrainJob.sweep``; None when none is."""
    cfg = ctx.cfg
    c = getattr(cfg, algo)
    if algo not in SWEEP_AXES or seed != seeds.training_seed(cfg) or c.sweep_timesteps > c.final_timesteps:
        return None
    final = final_hyper(ctx, algo)
    if final not in sweep_grid(ctx, algo):
        return None
    return SharedSweep(final, c.sweep_timesteps, Scoring(c.sweep_eval_episodes, seeds.episode_base(cfg, "sweep")))


def final_training_job(ctx: Context, algo: str, seed: int) -> TrainJob:
    """The final training of ``algo`` with ``seed``: the final hyperparameters and budget, checkpoint
    evaluations (best kept, early stop) on the checkpoint episodes. The sweep configuration with the final
    hyperparameters at the sweep's seed is this same job (read at the sweep budget)."""
    cfg = ctx.cfg
    c = getattr(cfg, algo)
    checkpoint = Checkpoints(c.eval_freq, c.eval_episodes, seeds.episode_base(cfg, "checkpoint"),
                             "grouped" if algo == "grpo" else "deterministic", c.stop_after_perfect)
    return TrainJob(ctx.store, "controllers", f"{algo}-final-s{seed}", algo, final_hyper(ctx, algo), c.final_timesteps,
                    seed, checkpoint=checkpoint, max_episode_steps=cfg.evaluation.max_episode_steps,
                    numerics=c.numerics, n_envs=n_envs(cfg, algo), sweep=_shared_sweep(ctx, algo, seed))


def training_jobs(ctx: Context) -> list[TrainJob]:
    """Every training of the section: sweep configurations (but the one a final training also is), one final
    training per seed of ``<controller>.final_seeds``, the untrained control."""
    cfg, store = ctx.cfg, ctx.store
    seed = seeds.training_seed(cfg)
    jobs = []
    for algo in cfg.run.controllers:
        c = getattr(cfg, algo)
        finals = [final_training_job(ctx, algo, s) for s in c.final_seeds]
        shared = [f.sweep.hyper for f in finals if f.sweep is not None]
        if algo in SWEEP_AXES:
            score = Scoring(c.sweep_eval_episodes, seeds.episode_base(cfg, "sweep"))
            for hyper in sweep_grid(ctx, algo):
                if hyper in shared:
                    continue
                jobs.append(TrainJob(store, "sweeps", _sweep_label(algo, hyper), algo, hyper, c.sweep_timesteps, seed,
                                     score=score, max_episode_steps=cfg.evaluation.max_episode_steps,
                                     numerics=c.numerics, n_envs=n_envs(cfg, algo)))
        jobs += finals
        if algo == "grpo":
            jobs.append(TrainJob(store, "controllers", "grpo-untrained", algo, final_hyper(ctx, algo), 0, seed,
                                 max_episode_steps=cfg.evaluation.max_episode_steps, numerics=c.numerics))
    return jobs


@dataclass
class Controllers:
    """The section's trained artifacts.

    ``finals``: the controller each later section uses, by name (``ppo``, ``sac``, ``grpo``, and the
    untrained control ``grpo_untrained``): for a trained controller, the seed that :func:`select` kept.
    ``seeds``: every final training, by algorithm, as (seed, artifact). ``selection``: one row per
    (controller, seed) with its checkpoint record and whether it was selected. ``gate``: one row per
    controller, whether the selected seed reached ``evaluation.min_success`` on the checkpoint episodes.
    """

    finals: dict[str, Artifact]
    sweeps: dict[str, list[tuple[dict[str, Any], Artifact]]]
    seeds: dict[str, list[tuple[int, Artifact]]] = field(default_factory=dict)
    selection: pd.DataFrame = field(default_factory=pd.DataFrame)
    gate: pd.DataFrame = field(default_factory=pd.DataFrame)

    def model(self, controller: str):
        from ...controllers.training import load_model

        algo = algo_of_controller(controller)
        return load_model(algo, self.finals[controller].file("model.zip"))

    @property
    def failed(self) -> dict[str, str]:
        """Controllers below the gate, with the reason as the report states it."""
        if self.gate.empty:
            return {}
        return {r.controller: r.reason for r in self.gate.itertuples() if not r.passed}

    @property
    def usable(self) -> dict[str, Artifact]:
        """The controllers later sections build on: every selected controller that passed the gate (the
        untrained control stays in section 1)."""
        return {k: a for k, a in self.finals.items() if k not in self.failed and not k.endswith("_untrained")}


def collect_controllers(jobs: list[TrainJob], arts: dict[int, Artifact], min_success: float = 0.0) -> Controllers:
    """The section's artifacts by role, from the training jobs and their artifacts (by job index); the
    final controller of each algorithm is the seed :func:`select` keeps. Planned (not yet built)
    artifacts have no checkpoints: the first seed stands in for them."""
    finals: dict[str, Artifact] = {}
    sweeps: dict[str, list] = {}
    per_seed: dict[str, list[tuple[int, Artifact]]] = {}
    for i, job in enumerate(jobs):
        if job.sweep is not None:  # also a sweep configuration
            sweeps.setdefault(job.algo, []).append((job.sweep.hyper, arts[i]))
        if job.stage == "sweeps":
            sweeps.setdefault(job.algo, []).append((job.hyper, arts[i]))
        elif job.timesteps == 0:
            finals[f"{job.algo}_untrained"] = arts[i]
        else:
            per_seed.setdefault(job.algo, []).append((job.seed, arts[i]))
    if any(a.manifest.get("planned") for runs in per_seed.values() for _, a in runs):
        for algo, runs in per_seed.items():
            finals[algo] = runs[0][1]
        return Controllers(finals, sweeps, per_seed)
    selection = seed_table(per_seed)
    for algo, runs in per_seed.items():
        kept = int(selection[(selection.controller == algo) & selection.selected].seed.iloc[0])
        finals[algo] = dict(runs)[kept]
    return Controllers(finals, sweeps, per_seed, selection, gate_table(selection, min_success))


def sweep_by_learning_rate(sweep: pd.DataFrame) -> pd.DataFrame:
    """Mean sweep success per learning rate (what the paper states about the PPO sweep)."""
    return sweep.groupby("learning_rate", as_index=False)["success_rate"].mean()


def sweep_minimum(sweep: pd.DataFrame) -> pd.DataFrame:
    """The lowest success over the grid (the paper: SAC reached 100% in every configuration)."""
    return pd.DataFrame([{"statistic": "min_over_grid", "success_rate": float(sweep["success_rate"].min())}])


def sweep_budget_note(cfg, controllers: "Controllers", algo: str) -> str:
    """Why the sweep is not comparable under a profile that cuts its budget ('' under the paper's)."""
    from ..profiles import load

    mine, paper = getattr(cfg, algo).sweep_timesteps, getattr(load("paper"), algo).sweep_timesteps
    if mine >= paper:
        return ""
    reached = [checkpoint_record(a)["steps_to_100"] for _, a in controllers.seeds.get(algo, [])
               if not a.manifest.get("planned") and a.file("checkpoints.csv").exists()]
    steps = sorted(s for s in reached if isinstance(s, int))
    here = (f" (the final {algo.upper()}'s seeds first solved every checkpoint episode at {steps[0]:,}-{steps[-1]:,} "
            "steps here)") if steps else ""
    grid = _grid_size(cfg, algo)
    which = ("each configuration trained" if grid > 1 else
             "this profile runs only the final configuration (the paper's choice, read from the final training of "
             "seed `run.seed` at the sweep budget, so no sweep training runs), at")
    return (f"Not comparable in this profile: {which} {mine:,} steps, the paper's {paper:,}{here}. "
            "At this budget a sweep shows early learning speed only and cannot rank its configurations; "
            f"`--profile paper` runs the paper's grid of {_grid_size(load('paper'), algo)} configurations at "
            f"{paper:,} steps (`python run_all.py --profile paper --plan` prices it).")


def penalty_probe_note(probe: pd.DataFrame, action_penalty: float) -> str:
    """The lambda this run uses beside the probe's best on the trained actor."""
    trained = probe[probe.actor == "trained"]
    best = trained.sort_values(["success_rate", "reward_mean"]).iloc[-1]
    used = trained[trained.action_penalty == action_penalty]
    used_text = (f"mean reward {used.reward_mean.iloc[0]:.2f} +- {used.reward_sem.iloc[0]:.2f} (s.e.)" if len(used)
                 else "not in the probe grid")
    return (f"This run trains and evaluates GRPO with lambda = {action_penalty:g} ({used_text}); on the trained actor "
            f"the probe's best is lambda = {best.action_penalty:g} (success {best.success_rate:.2f}, mean reward "
            f"{best.reward_mean:.2f} +- {best.reward_sem:.2f}).")


def checkpoint_record(art: Artifact) -> dict[str, Any]:
    """What a final training's checkpoint evaluations say: the kept checkpoint's success and reward, and the
    training steps at which the checkpoint episodes were first all solved."""
    cp = pd.read_csv(art.file("checkpoints.csv"))
    best = cp.sort_values(["success_rate", "reward_mean", "timesteps"]).iloc[-1]
    perfect = cp[cp.success_rate >= 1.0]
    return {"checkpoint_success": float(best.success_rate), "checkpoint_reward": float(best.reward_mean),
            "kept_at_steps": int(best.timesteps),
            "steps_to_100": int(perfect.timesteps.iloc[0]) if len(perfect) else "not reached",
            "checkpoint_episodes": int(best.episodes)}


def seed_table(per_seed: dict[str, list[tuple[int, Artifact]]]) -> pd.DataFrame:
    """One row per (controller, seed), with ``selected`` marking the seed later sections use: the best
    checkpoint-episode success, then the best checkpoint reward, then the lowest seed. Checkpoint episodes
    are disjoint from the evaluation protocol's, so the choice does not peek at the reported numbers."""
    rows = []
    for algo, runs in per_seed.items():
        recs = [{"controller": algo, "seed": s, **checkpoint_record(a), "artifact": a.path.name} for s, a in runs]
        best = max(recs, key=lambda r: (r["checkpoint_success"], r["checkpoint_reward"], -r["seed"]))
        for r in recs:
            r["selected"] = r is best
        rows += recs
    return pd.DataFrame(rows)


def gate_table(selection: pd.DataFrame, min_success: float) -> pd.DataFrame:
    """``controller_gate``: the selected seed of each controller against ``evaluation.min_success``."""
    rows = []
    for r in selection[selection.selected].itertuples():
        passed = r.checkpoint_success >= min_success
        seeds_run = int((selection.controller == r.controller).sum())
        reason = "" if passed else (
            f"{r.controller.upper()} failed the gate: its best seed ({r.seed} of {seeds_run}) reached success "
            f"{r.checkpoint_success:.2f} on the checkpoint episodes, below evaluation.min_success = {min_success:g}")
        rows.append({"controller": r.controller, "selected_seed": int(r.seed), "seeds": seeds_run,
                     "checkpoint_success": r.checkpoint_success, "min_success": min_success, "passed": passed,
                     "reason": reason or "passed"})
    return pd.DataFrame(rows)


def announce_gate(controllers: Controllers) -> None:
    """One line per controller below the gate, in the driver's terminal (and the notebook's stderr)."""
    for reason in controllers.failed.values():
        progress.notice(f"GATE: {reason}; later sections leave it out")


# --- tables -------------------------------------------------------------------------------------------


def sweep_table(controllers: Controllers, algo: str) -> pd.DataFrame:
    rows = []
    for hyper, art in controllers.sweeps.get(algo, []):
        shared = art.file("sweep_metrics.json")  # a final training that is also this configuration
        m = json.loads((shared if shared.exists() else art.file("metrics.json")).read_text())
        rows.append({**{k: hyper[k] for k in SWEEP_AXES[algo]},
                     "timesteps": m["timesteps"] if shared.exists() else art.manifest["params"]["timesteps"],
                     "eval_episodes": m["episodes"], "success_rate": m["success_rate"],
                     "reward_mean": m["reward_mean"],
                     "train_wall_s": m["train_wall_s"] if shared.exists() else art.wall_time_s,
                     "trained_as": f"final seed {art.manifest['seed']} (read at the sweep budget)" if shared.exists()
                     else "sweep run"})
    df = pd.DataFrame(rows)
    return df.sort_values(list(SWEEP_AXES[algo]), kind="stable").reset_index(drop=True) if len(df) else df


def checkpoint_table(controllers: Controllers) -> pd.DataFrame:
    """Every checkpoint evaluation of every final seed; ``selected`` marks the seed later sections use."""
    frames = []
    chosen = {a.key for a in controllers.finals.values()}
    for algo, runs in controllers.seeds.items():
        for seed, art in runs:
            p = art.file("checkpoints.csv")
            if p.exists():
                cp = pd.read_csv(p).drop(columns=list(HYBRID_ONLY), errors="ignore")  # section 8's, not section 1's
                frames.append(cp.assign(controller=algo, seed=seed, selected=art.key in chosen))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


# checkpoint columns that only a hybrid training environment fills (section 8 reads them)
HYBRID_ONLY = ("imagined_steps", "hybrid_episodes", "hybrid_success", "hybrid_simulator_success", "simulator_cpu_s")


def _trained_steps(art: Artifact) -> int:
    """Steps a final training ran: its budget, or fewer where it stopped early (``stop_after_perfect``)."""
    p = art.file("checkpoints.csv")
    return int(pd.read_csv(p).timesteps.max()) if p.exists() else int(art.manifest["params"]["timesteps"])


def training_table(controllers: Controllers) -> pd.DataFrame:
    """``controller_training``: budget and training wall time of every final training (one core each)."""
    chosen = {a.key for a in controllers.finals.values()}
    rows = [{"controller": algo, "seed": seed, "timesteps": a.manifest["params"]["timesteps"],
             "trained_steps": _trained_steps(a), "train_wall_s": a.wall_time_s, "selected": a.key in chosen, "artifact": a.path.name}
            for algo, runs in controllers.seeds.items() for seed, a in runs]
    if "grpo_untrained" in controllers.finals:
        a = controllers.finals["grpo_untrained"]
        rows.append({"controller": "grpo_untrained", "seed": a.manifest.get("seed"), "timesteps": 0,
                     "trained_steps": 0, "train_wall_s": a.wall_time_s, "selected": True, "artifact": a.path.name})
    return pd.DataFrame(rows)


def evaluation_jobs(ctx: Context, controllers: Controllers) -> list[EvalJob]:
    """The protocol: PPO/SAC deterministic; GRPO deterministic and grouped; the untrained control."""
    cfg = ctx.cfg
    base = dict(store=ctx.store, episodes=cfg.evaluation.episodes, seed=seeds.episode_base(cfg, "evaluation"),
                max_episode_steps=cfg.evaluation.max_episode_steps)
    jobs = []
    for name in ("ppo", "sac", "grpo", "grpo_untrained"):
        if name not in controllers.finals:
            continue
        algo = algo_of_controller(name)
        modes = ("deterministic", "grouped") if algo == "grpo" else ("deterministic",)
        for mode in modes:
            jobs.append(EvalJob(controller=name, algo=algo, model=controllers.finals[name], mode=mode, **base))
    return jobs


def penalty_probe_jobs(ctx: Context, controllers: Controllers) -> list[EvalJob]:
    """Grouped selection at every lambda of the probe grid, over the untrained and the trained actor."""
    cfg = ctx.cfg
    jobs = []
    for name in ("grpo_untrained", "grpo"):
        if name not in controllers.finals:
            continue
        for lam in cfg.grpo.penalty_probe_grid:
            jobs.append(EvalJob(ctx.store, name, "grpo", controllers.finals[name], "grouped",
                                cfg.grpo.penalty_probe_episodes, seeds.episode_base(cfg, "probe"),
                                cfg.evaluation.max_episode_steps, policy_overrides={"action_penalty": float(lam)},
                                purpose="probe"))
    return jobs


def evaluation_table(jobs: list[EvalJob], arts: list[Artifact]) -> pd.DataFrame:
    """``controller_evaluation``: one row per controller and mode."""
    rows = []
    for job, art in zip(jobs, arts):
        s = summarize(pd.read_csv(art.file("episodes.csv")))
        rows.append({"controller": job.controller, "mode": job.mode, "seed": job.model.manifest.get("seed"), **s})
    cols = ["controller", "mode", "seed", "episodes", "success_rate", "reward_mean", "reward_std", "length_mean",
            "length_std", "final_distance_mean"]
    return pd.DataFrame(rows, columns=cols)


def penalty_probe_table(jobs: list[EvalJob], arts: list[Artifact]) -> pd.DataFrame:
    rows = []
    for job, art in zip(jobs, arts):
        s = summarize(pd.read_csv(art.file("episodes.csv")))
        rows.append({"actor": "untrained" if job.controller.endswith("untrained") else "trained",
                     "action_penalty": job.policy_overrides["action_penalty"], "episodes": s["episodes"],
                     "success_rate": s["success_rate"], "reward_mean": s["reward_mean"],
                     "reward_sem": s["reward_std"] / max(s["episodes"] - 1, 1) ** 0.5,
                     "length_mean": s["length_mean"]})
    return pd.DataFrame(rows)


# --- every seed on the evaluation protocol, and the across-seed figures --------------------------------

PRIMARY_MODE = {"ppo": "deterministic", "sac": "deterministic", "grpo": "grouped"}  # the mode the paper reports


def seed_evaluation_jobs(ctx: Context, controllers: Controllers) -> list[EvalJob]:
    """Every final seed on the 300-episode protocol, in the controller's reported mode (the selected seed's
    job is the same artifact as its row in :func:`evaluation_jobs`)."""
    cfg = ctx.cfg
    base = dict(store=ctx.store, episodes=cfg.evaluation.episodes, seed=seeds.episode_base(cfg, "evaluation"),
                max_episode_steps=cfg.evaluation.max_episode_steps)
    return [EvalJob(controller=algo, algo=algo, model=art, mode=PRIMARY_MODE[algo], **base)
            for algo, runs in controllers.seeds.items() for _, art in runs]


def controller_seed_table(controllers: Controllers, jobs: list[EvalJob], arts: list[Artifact]) -> pd.DataFrame:
    """``controller_seeds``: one row per (controller, seed): checkpoint-episode success, evaluation-protocol
    success, reward and length, training steps to first solve every checkpoint episode, ``selected``."""
    by_model = {job.model.key: summarize(pd.read_csv(art.file("episodes.csv"))) for job, art in zip(jobs, arts)}
    rows = []
    for r in controllers.selection.itertuples():
        art = dict(controllers.seeds[r.controller])[r.seed]
        s = by_model[art.key]
        rows.append({"controller": r.controller, "seed": int(r.seed), "mode": PRIMARY_MODE[r.controller],
                     "checkpoint_episodes": r.checkpoint_episodes, "checkpoint_success": r.checkpoint_success,
                     "checkpoint_reward": r.checkpoint_reward,
                     "kept_at_steps": r.kept_at_steps, "steps_to_100": r.steps_to_100,
                     "evaluation_episodes": s["episodes"], "evaluation_success": s["success_rate"],
                     "reward_mean": s["reward_mean"], "length_mean": s["length_mean"], "selected": bool(r.selected)})
    return pd.DataFrame(rows)


def selection_reason(seed_table: pd.DataFrame, controller: str) -> str:
    """Why the kept seed was kept, in words (best checkpoint success; ties broken by reward, then seed)."""
    g = seed_table[seed_table.controller == controller]
    kept = g[g.selected].iloc[0]
    best = g[g.checkpoint_success == kept.checkpoint_success]
    text = (f"seed {kept.seed} kept: the best checkpoint-episode success of {len(g)} seeds "
            f"({kept.checkpoint_success:.2f} on {kept.checkpoint_episodes} episodes)")
    if len(best) > 1:
        ties = best[best.checkpoint_reward == kept.checkpoint_reward]
        text += f", shared by {len(best)} seeds; the best checkpoint reward ({kept.checkpoint_reward:.2f}) decided"
        if len(ties) > 1:
            text += f", then the lowest seed ({len(ties)} seeds had that reward)"
    return text


IQM_MIN_SEEDS = 4  # below this the interquartile mean trims nothing: it is the mean


def _iqm(x, axis=-1):
    from scipy.stats import trim_mean

    return trim_mean(x, 0.25, axis=axis)


def _interval(values, statistic, seed: int) -> tuple[float, float]:
    """95% percentile-bootstrap interval of ``statistic`` over seeds (scipy; 10,000 resamples). With every
    seed equal the interval is that value."""
    import numpy as np
    from scipy.stats import bootstrap

    x = np.asarray(values, dtype=float)
    if np.ptp(x) == 0:
        return float(x[0]), float(x[0])
    res = bootstrap((x,), statistic, n_resamples=10_000, confidence_level=0.95, method="percentile",
                    random_state=np.random.default_rng(seed), vectorized=True)
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def paper_success() -> dict[str, float]:
    """The paper's evaluation success of each controller in the mode it reports (:data:`PRIMARY_MODE`), from
    ``data/paper_reference.yaml``."""
    from .. import reference

    return {r.controller: float(r.success_rate) for r in reference.frame("controller_evaluation").itertuples()
            if PRIMARY_MODE.get(r.controller) == r.mode}


def seed_summary(seed_table: pd.DataFrame, paper_success: dict[str, float], seed: int = 0) -> pd.DataFrame:
    """``controller_seed_summary``: across seeds, per controller: mean and interquartile mean (IQM, as the
    rliable library recommends for few-run RL results) of the evaluation-protocol success, each with a 95%
    bootstrap interval over seeds, and how many seeds reached the paper's success (within 0.01). With a
    handful of seeds the interval is wide: that is the honest answer, not a defect; with 2 seeds the mean's
    percentile-bootstrap interval is [min, max]. Below :data:`IQM_MIN_SEEDS` seeds the IQM trims nothing and
    its columns say so instead of repeating the mean (the paper profile's 5 seeds give real IQMs)."""
    import numpy as np

    rows = []
    for c, g in seed_table.groupby("controller", sort=False):
        x = g.evaluation_success.to_numpy()
        paper = paper_success.get(c, float("nan"))
        lo, hi = _interval(x, np.mean, seed)
        if len(x) >= IQM_MIN_SEEDS:
            ilo, ihi = _interval(x, _iqm, seed)
            iqm: dict[str, Any] = {"success_iqm": float(_iqm(x)), "iqm_ci_low": ilo, "iqm_ci_high": ihi}
        else:  # the 25% trim of scipy's trim_mean removes int(0.25 n) seeds from each end: none for n <= 3
            same = f"n = {len(x)}: IQM = mean"
            iqm = {"success_iqm": same, "iqm_ci_low": same, "iqm_ci_high": same}
        rows.append({"controller": c, "mode": g["mode"].iloc[0], "seeds": len(x),
                     "success_mean": float(x.mean()), "mean_ci_low": lo, "mean_ci_high": hi, **iqm,
                     "success_min": float(x.min()), "success_max": float(x.max()),
                     "paper_success": paper, "seeds_at_paper_success": int((x >= paper - 0.01).sum()),
                     "selected_seed": int(g[g.selected].seed.iloc[0]),
                     "selected_success": float(g[g.selected].evaluation_success.iloc[0]),
                     "note": ("one seed: no spread can be estimated, the interval is the value itself" if len(x) < 2
                              else "every seed equal: the interval is that value" if np.ptp(x) == 0 else "")})
    return pd.DataFrame(rows)


def seed_summary_note(r, reason: str) -> str:
    """One controller's row of :func:`seed_summary` in words (``reason``: why its seed was kept)."""
    iqm = (f"IQM {r.success_iqm:.3f} [{r.iqm_ci_low:.3f}, {r.iqm_ci_high:.3f}]" if not isinstance(r.success_iqm, str)
           else f"IQM: {r.success_iqm} (too few seeds to trim)")
    return (f"{r.controller.upper()}: {reason}; its protocol success {r.selected_success:.3f}. Across seeds: mean "
            f"{r.success_mean:.3f} [{r.mean_ci_low:.3f}, {r.mean_ci_high:.3f}], {iqm}; {r.seeds_at_paper_success} of "
            f"{r.seeds} seeds reached the paper's {r.paper_success:.2f}." + (f" ({r.note}.)" if r.note else ""))


@dataclass
class Evaluations:
    """Every evaluation of section 1, run together: the protocol (``evaluation``), the lambda probe
    (``probe``) and every final seed (``seeds``), each as (jobs, artifacts)."""

    evaluation: tuple[list[EvalJob], list[Artifact]]
    probe: tuple[list[EvalJob], list[Artifact]]
    seeds: tuple[list[EvalJob], list[Artifact]]


# --- the section's stages (hr.report.pipeline walks them) -----------------------------------------------------------


def _controllers(ctx, jobs, arts, up):
    return collect_controllers(list(jobs), dict(enumerate(arts)), ctx.cfg.evaluation.min_success)


def _evaluation_groups(ctx, up) -> dict[str, list]:
    c = up["controllers"]
    return {"evaluation": evaluation_jobs(ctx, c), "probe": penalty_probe_jobs(ctx, c),
            "seeds": seed_evaluation_jobs(ctx, c)}


def _evaluations(ctx, jobs, arts, up):
    """Every evaluation of the section, run together; the selected seed's protocol run is one artifact."""
    by_key = {j.spec.key: a for j, a in zip(jobs, arts)}
    return Evaluations(**{k: (g, [by_key[j.spec.key] for j in g]) for k, g in _evaluation_groups(ctx, up).items()})


STAGES: tuple[Stage, ...] = (
    Stage("controllers", "01_controllers", "train controllers", (), lambda ctx, up: training_jobs(ctx),
          _controllers, longest_first=True),
    Stage("evaluations", "01_controllers", "evaluate controllers", ("controllers",),
          lambda ctx, up: [j for g in _evaluation_groups(ctx, up).values() for j in g], _evaluations),
)
