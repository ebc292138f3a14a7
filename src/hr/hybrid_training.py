"""Training a controller in the hybrid environment (beyond the paper; report section 8).

:func:`train_hybrid` trains PPO or SAC on :class:`hr.hybrid_env.HybridVecEnv` at sync interval N, with a
world model that keeps up (:class:`ModelRefresh`: every step is real until ``warmup`` real transitions
are in the replay, then the model is fitted on the real transitions and refitted every ``refresh_every``
real steps; N = 1 never fits one), and evaluates the policy on the **pure simulator** every ``eval_freq``
learner steps (:func:`hr.controllers.evaluation.run_episodes`, the protocol's episodes). Evaluation time
is left out of the wall clock; model fitting is in it, since it is a cost of the method.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pandas as pd
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from . import metrics
from . import world_model as wm
from .controllers.evaluation import run_episodes, summarize
from .controllers.training import _Progress, make_model
from .datasets import DELTA
from .envs import make_env
from .hybrid_env import HybridVecEnv

ALGOS = ("ppo", "sac")
SUCCESS_TARGET = 0.95


class ModelRefresh(BaseCallback):
    """Fits the world model from the replay of real transitions: first after ``warmup`` of them, then every
    ``refresh_every``; each fit is logged with the new model's one-step R² on the held-out real
    transitions (every tenth) and its cost in seconds."""

    def __init__(self, venv: HybridVecEnv, inputs: str, warmup: int, refresh_every: int, fit: dict[str, Any],
                 seed: int, clock: "_Clock"):
        super().__init__()
        self.venv, self.inputs, self.warmup, self.every = venv, inputs, warmup, refresh_every
        self.fit_params, self.seed, self.clock = fit, seed, clock
        self.last_fit: int | None = None
        self.log: list[dict[str, Any]] = []

    def _on_step(self) -> bool:
        replay = self.venv.members.replay
        if self.venv.members.n == 1:
            return True
        due = replay.count >= self.warmup if self.last_fit is None else replay.count - self.last_fit >= self.every
        if due:
            self.refit()
        return True

    def refit(self) -> None:
        replay = self.venv.members.replay
        t0 = time.perf_counter()
        rng = th.get_rng_state()  # fitting must not change the learner's random stream
        model, _ = wm.fit(replay.train_frame(), seed=self.seed + len(self.log), inputs=self.inputs, **self.fit_params)
        th.set_rng_state(rng)
        self.venv.set_model(model)
        self.last_fit = replay.count
        held = replay.held_frame()
        pred = model.predict_delta(held[["x", "y", "z"]].to_numpy(), held[["a_x", "a_y", "a_z"]].to_numpy(),
                                   held[["vx", "vy", "vz"]].to_numpy() if self.inputs == "position_velocity" else None)
        r2 = metrics.r2_per_axis(held[DELTA].to_numpy(), pred)
        self.log.append({"learner_steps": int(self.num_timesteps), "real_transitions": int(replay.count),
                         "trained_on": int(len(replay.rows)), "held_out": int(len(held)),
                         **{f"r2_{k}": float(v) for k, v in zip("xyz", r2)}, "r2_mean": float(np.mean(r2)),
                         "fit_s": time.perf_counter() - t0, "wall_s": self.clock.elapsed()})


class _Clock:
    """Training wall time with evaluations left out."""

    def __init__(self):
        self.start, self.paused = time.perf_counter(), 0.0

    def elapsed(self) -> float:
        return time.perf_counter() - self.start - self.paused


class _SimulatorCheckpoints(BaseCallback):
    """Every ``eval_freq`` learner steps: success on the pure simulator, and what the hybrid environment's
    own finished episodes said meanwhile (observed and simulator success). Stops after ``stop_after``
    checkpoints in a row at or above :data:`SUCCESS_TARGET` (0: never)."""

    def __init__(self, venv: HybridVecEnv, eval_freq: int, episodes: int, seed: int, max_episode_steps: int,
                 stop_after: int, clock: _Clock):
        super().__init__()
        self.venv, self.eval_freq, self.episodes, self.seed = venv, eval_freq, episodes, seed
        self.stop_after, self.clock = stop_after, clock
        self.env = make_env(max_episode_steps)
        self.max_episode_steps = max_episode_steps
        self.next_at = eval_freq
        self.in_a_row = 0
        self.seen = 0
        self.history: list[dict[str, Any]] = []

    def _evaluate(self) -> None:
        wall = self.clock.elapsed()
        t0 = time.perf_counter()
        rng = th.get_rng_state()
        s = summarize(run_episodes(self.model, "deterministic", self.episodes, self.seed, self.max_episode_steps,
                                   self.env))
        th.set_rng_state(rng)
        finished = self.venv.finished[self.seen:]
        self.seen = len(self.venv.finished)
        m = self.venv.members
        self.history.append({"learner_steps": int(self.num_timesteps), "simulator_steps": int(m.simulator_steps),
                             "imagined_steps": int(m.imagined_steps), "wall_s": wall,
                             "success": s["success_rate"], "reward_mean": s["reward_mean"],
                             "hybrid_episodes": len(finished),
                             "hybrid_success": float(np.mean([f["success"] for f in finished])) if finished else np.nan,
                             "hybrid_simulator_success": (float(np.mean([f["simulator_success"] for f in finished]))
                                                          if finished else np.nan)})
        self.in_a_row = self.in_a_row + 1 if s["success_rate"] >= SUCCESS_TARGET else 0
        self.clock.paused += time.perf_counter() - t0

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_at:
            self.next_at += self.eval_freq
            self._evaluate()
            if self.stop_after and self.in_a_row >= self.stop_after:
                return False
        return True

    def _on_training_end(self) -> None:
        if not self.history or self.history[-1]["learner_steps"] != self.num_timesteps:
            self._evaluate()


def learner_hyper(algo: str, hyper: dict[str, Any], batch: int) -> dict[str, Any]:
    """The final hyperparameters for B parallel members: PPO's rollout of ``n_steps`` is split over them
    (n_steps / B each, the same update size); SAC keeps one gradient step per member step."""
    out = dict(hyper)
    if algo == "ppo":
        if out["n_steps"] % batch:
            raise ValueError(f"batch: PPO's n_steps {out['n_steps']} must split evenly over {batch} members")
        out["n_steps"] = out["n_steps"] // batch
    elif algo == "sac":
        out["gradient_steps"] = batch
    return out


def train_hybrid(algo: str, hyper: dict[str, Any], sync_interval: int, inputs: str, seed: int, timesteps: int,
                 batch: int, eval_freq: int, eval_episodes: int, eval_seed: int, warmup: int, refresh_every: int,
                 fit: dict[str, Any], max_episode_steps: int = 50, stop_after: int = 0,
                 stage: str = "") -> dict[str, pd.DataFrame]:
    """One training run; returns ``curve`` (one row per simulator checkpoint) and ``refresh`` (one row per
    world-model fit)."""
    if algo not in ALGOS:
        raise ValueError(f"algo: hybrid training supports {', '.join(ALGOS)}, got {algo!r}")
    if inputs not in wm.INPUTS:
        raise ValueError(f"inputs: unknown {inputs!r}; allowed: {', '.join(wm.INPUTS)}")
    th.set_num_threads(1)
    venv = HybridVecEnv(batch, sync_interval, None, max_episode_steps)
    venv.seed(seed)
    model = make_model(algo, learner_hyper(algo, hyper, batch), seed, env=venv)
    clock = _Clock()
    refresh = ModelRefresh(venv, inputs, warmup, refresh_every, fit, seed, clock)
    checkpoints = _SimulatorCheckpoints(venv, eval_freq, eval_episodes, eval_seed, max_episode_steps, stop_after, clock)
    callbacks: list[BaseCallback] = [refresh, checkpoints]
    if stage:
        callbacks.append(_Progress(stage, timesteps))
    model.learn(total_timesteps=timesteps, callback=CallbackList(callbacks))
    return {"curve": pd.DataFrame(checkpoints.history), "refresh": pd.DataFrame(refresh.log, columns=REFRESH_COLUMNS)}


REFRESH_COLUMNS = ["learner_steps", "real_transitions", "trained_on", "held_out", "r2_x", "r2_y", "r2_z", "r2_mean",
                   "fit_s", "wall_s"]


def first_reaching(curve: pd.DataFrame, column: str, target: float = SUCCESS_TARGET) -> float:
    """``column`` (simulator steps, wall seconds) at the first checkpoint whose success reached ``target``;
    NaN when none did."""
    hit = curve[curve.success >= target]
    return float(hit[column].iloc[0]) if len(hit) else float("nan")
