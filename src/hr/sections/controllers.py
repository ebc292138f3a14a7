"""The controllers section: sweeps, final controllers, the evaluation protocol, the lambda probe.

Every trained controller and every evaluation is a cached artifact built by a job that a worker process
can run (``hr.executor.map_trials``); the functions here only assemble jobs and tables.

Artifacts (under ``data/<profile>/``):
    sweeps/<algo>-lr..-g..-<n_steps|bs>..-<key>/   model.zip, metrics.json   (one per sweep configuration)
    controllers/<algo>-final-<key>/                model.zip, checkpoints.csv
    controllers/grpo-untrained-<key>/              model.zip                 (the control: no learning)
    evaluations/<controller>-<mode>-<key>/         episodes.csv
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from .. import seeds
from ..context import Context
from ..executor import map_trials
from ..store import cached
from ..store import Artifact, Spec, Store
from ..controllers.evaluation import check_mode, run_episodes, summarize
from ..controllers.training import load_model, make_model, train

# measured single-thread training throughput (env steps/s) on a 2-core machine; orders jobs, longest first
THROUGHPUT = {"ppo": 500.0, "sac": 70.0, "grpo": 400.0}
EPISODE_COST_S = 0.03  # one evaluation episode, ~20 steps of simulator + policy
TRAIN_VERSION = 2  # 2: reproducible resets (hr.envs.ReproducibleResets)
EVAL_VERSION = 1


# --- jobs ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrainJob:
    store: Store
    stage: str  # "sweeps" or "controllers"
    label: str
    algo: str
    hyper: dict[str, Any]
    timesteps: int
    seed: int
    checkpoint: dict[str, Any] = field(default_factory=dict)  # eval_freq, eval_episodes, eval_seed, eval_mode
    score: dict[str, Any] = field(default_factory=dict)  # sweep scoring: episodes, seed, max_episode_steps
    max_episode_steps: int = 50

    @property
    def params(self) -> dict[str, Any]:
        return {"algo": self.algo, "hyper": self.hyper, "timesteps": self.timesteps, "seed": self.seed,
                "checkpoint": self.checkpoint, "score": self.score, "max_episode_steps": self.max_episode_steps}

    @property
    def spec(self) -> Spec:
        return Spec(self.stage, self.label, self.params, {}, TRAIN_VERSION, self.seed)

    @property
    def cost(self) -> float:
        """Estimated core-seconds on a 2-core machine like the one the profiles were sized on."""
        evals = self.timesteps // self.checkpoint["eval_freq"] if self.checkpoint else 0
        episodes = evals * self.checkpoint.get("eval_episodes", 0) + self.score.get("episodes", 0)
        return self.timesteps / THROUGHPUT[self.algo] + episodes * EPISODE_COST_S


def run_train_job(job: TrainJob) -> Artifact:
    def build(folder):
        if job.timesteps == 0:  # the untrained control: the initial policy of this seed
            make_model(job.algo, job.hyper, job.seed).save(folder / "model.zip")
            return {}
        result = train(job.algo, job.hyper, job.timesteps, job.seed, max_episode_steps=job.max_episode_steps,
                       stage=f"{job.stage}/{job.label}", **job.checkpoint)
        result.model.save(folder / "model.zip")
        if len(result.checkpoints):
            result.checkpoints.to_csv(folder / "checkpoints.csv", index=False)
        if job.score:
            episodes = run_episodes(result.model, "deterministic", job.score["episodes"], job.score["seed"],
                                    job.max_episode_steps)
            (folder / "metrics.json").write_text(json.dumps(summarize(episodes), indent=2))
        return {}

    return job.store.build_spec(job.spec, build)


@dataclass(frozen=True)
class EvalJob:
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


def run_eval_job(job: EvalJob) -> Artifact:
    check_mode(job.algo, job.mode)

    def build(folder):
        model = load_model(job.algo, job.model.file("model.zip"))
        for name, value in job.policy_overrides.items():
            setattr(model.policy, name, value)
        run_episodes(model, job.mode, job.episodes, job.seed, job.max_episode_steps).to_csv(
            folder / "episodes.csv", index=False)
        return {}

    return job.store.build_spec(job.spec, build)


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


def sweep_grid(ctx: Context, algo: str) -> list[dict[str, Any]]:
    c = getattr(ctx.cfg, algo)
    third = c.sweep_n_steps if algo == "ppo" else c.sweep_batch_sizes
    base = final_hyper(ctx, algo)
    grid = []
    for lr, gamma, x in itertools.product(c.sweep_learning_rates, c.sweep_gammas, third):
        hyper = dict(base, learning_rate=lr, gamma=gamma, **{SWEEP_AXES[algo][2]: x})
        if algo == "ppo":  # keep SB3's constraint that a rollout splits into whole minibatches
            hyper["batch_size"] = min(hyper["batch_size"], x)
        grid.append(hyper)
    return grid


def _sweep_label(algo: str, hyper: dict[str, Any]) -> str:
    a, b, c = SWEEP_AXES[algo]
    return f"{algo}-lr{hyper[a]:g}-g{hyper[b]:g}-{'ns' if c == 'n_steps' else 'bs'}{hyper[c]}"


def training_jobs(ctx: Context) -> list[TrainJob]:
    """Every training of the section: sweep configurations, final controllers, the untrained control."""
    cfg, store = ctx.cfg, ctx.store
    seed = seeds.training_seed(cfg)
    jobs = []
    for algo in cfg.run.controllers:
        c = getattr(cfg, algo)
        if algo in SWEEP_AXES:
            score = {"episodes": c.sweep_eval_episodes, "seed": seeds.episode_base(cfg, "sweep")}
            for hyper in sweep_grid(ctx, algo):
                jobs.append(TrainJob(store, "sweeps", _sweep_label(algo, hyper), algo, hyper, c.sweep_timesteps, seed,
                                     score=score, max_episode_steps=cfg.evaluation.max_episode_steps))
        checkpoint = {}
        if c.eval_freq > 0:
            checkpoint = {"eval_freq": c.eval_freq, "eval_episodes": c.eval_episodes,
                          "eval_seed": seeds.episode_base(cfg, "checkpoint"),
                          "eval_mode": "grouped" if algo == "grpo" else "deterministic"}
        jobs.append(TrainJob(store, "controllers", f"{algo}-final", algo, final_hyper(ctx, algo), c.final_timesteps,
                             seed, checkpoint=checkpoint, max_episode_steps=cfg.evaluation.max_episode_steps))
        if algo == "grpo":
            jobs.append(TrainJob(store, "controllers", "grpo-untrained", algo, final_hyper(ctx, algo), 0, seed,
                                 max_episode_steps=cfg.evaluation.max_episode_steps))
    return jobs


@dataclass
class Controllers:
    """The section's trained artifacts, by label (``ppo-final``, ``sweeps`` per algo, ...)."""

    finals: dict[str, Artifact]
    sweeps: dict[str, list[tuple[dict[str, Any], Artifact]]]

    def model(self, controller: str):
        algo = controller.split("_")[0]
        return load_model(algo, self.finals[controller].file("model.zip"))


def build_controllers(ctx: Context) -> Controllers:
    """Build or load every training of the section, in parallel workers, longest first."""
    jobs = training_jobs(ctx)
    order = sorted(range(len(jobs)), key=lambda i: -jobs[i].cost)
    done = map_trials(run_train_job, [jobs[i] for i in order], ctx.cfg.run.workers, label="train controllers",
                      cached=cached)
    return collect_controllers(jobs, {order[j]: a for j, a in enumerate(done)})


def collect_controllers(jobs: list[TrainJob], arts: dict[int, Artifact]) -> Controllers:
    """The section's artifacts by role, from the training jobs and their artifacts (by job index)."""
    finals: dict[str, Artifact] = {}
    sweeps: dict[str, list] = {}
    for i, job in enumerate(jobs):
        if job.stage == "sweeps":
            sweeps.setdefault(job.algo, []).append((job.hyper, arts[i]))
        else:
            name = job.algo if job.label.endswith("final") else f"{job.algo}_untrained"
            finals[name] = arts[i]
    return Controllers(finals, sweeps)


# --- tables -------------------------------------------------------------------------------------------


def sweep_table(controllers: Controllers, algo: str) -> pd.DataFrame:
    rows = []
    for hyper, art in controllers.sweeps.get(algo, []):
        m = json.loads(art.file("metrics.json").read_text())
        rows.append({**{k: hyper[k] for k in SWEEP_AXES[algo]}, "timesteps": art.manifest["params"]["timesteps"],
                     "eval_episodes": m["episodes"], "success_rate": m["success_rate"],
                     "reward_mean": m["reward_mean"], "train_wall_s": art.wall_time_s})
    return pd.DataFrame(rows)


def checkpoint_table(controllers: Controllers) -> pd.DataFrame:
    frames = []
    for name, art in controllers.finals.items():
        p = art.file("checkpoints.csv")
        if p.exists():
            frames.append(pd.read_csv(p).assign(controller=name))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def evaluation_jobs(ctx: Context, controllers: Controllers) -> list[EvalJob]:
    """The protocol: PPO/SAC deterministic; GRPO deterministic and grouped; the untrained control."""
    cfg = ctx.cfg
    base = dict(store=ctx.store, episodes=cfg.evaluation.episodes, seed=seeds.episode_base(cfg, "evaluation"),
                max_episode_steps=cfg.evaluation.max_episode_steps)
    jobs = []
    for name in ("ppo", "sac", "grpo", "grpo_untrained"):
        if name not in controllers.finals:
            continue
        algo = name.split("_")[0]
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


def run_evaluations(ctx: Context, jobs: list[EvalJob]) -> list[Artifact]:
    return map_trials(run_eval_job, jobs, ctx.cfg.run.workers, label="evaluate controllers", cached=cached)


def evaluation_table(jobs: list[EvalJob], arts: list[Artifact]) -> pd.DataFrame:
    """``controller_evaluation``: one row per controller and mode."""
    rows = []
    for job, art in zip(jobs, arts):
        s = summarize(pd.read_csv(art.file("episodes.csv")))
        rows.append({"controller": job.controller, "mode": job.mode, **s})
    cols = ["controller", "mode", "episodes", "success_rate", "reward_mean", "reward_std", "length_mean",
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
