"""The world model that keeps up with a hybrid training environment (report section 8): :class:`ModelRefresh`, an
SB3 callback. Apart from :mod:`hr.hybrid_training` because it loads torch and SB3 (``hr.ModelRefresh`` and
``hr.hybrid_training.ModelRefresh`` name it), while the training's configuration and analysis there do not."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from . import metrics
from . import world_model as wm
from .controllers.training import TrainingClock
from .datasets import DELTA, INPUTS
from .guards import positive_int
from .hybrid_env import HybridVecEnv


class ModelRefresh(BaseCallback):
    """Fits the world model of a :class:`~hr.hybrid_env.HybridVecEnv` from its replay of real transitions:
    first after ``warmup`` of them, then every ``refresh_every``; each fit is logged with the new model's
    one-step R² on the held-out real transitions (every tenth) and its cost in seconds. An SB3 callback::

        venv = hr.HybridVecEnv(8, sync_interval=5)
        PPO("MultiInputPolicy", venv).learn(50_000, callback=hr.ModelRefresh())

    ``venv``: default the learner's own training environment (a HybridVecEnv, or a VecEnv wrapper around
    one); ``inputs``: the world model's (``position``, the paper's, or ``position_velocity``); ``fit``:
    keyword arguments of :func:`hr.world_model.fit` (default its own, the paper's); ``seed``: of the first
    fit, the k-th fit uses seed + k; ``clock``: whose wall time the log records (default one started here)."""

    def __init__(self, venv: HybridVecEnv | None = None, inputs: str = "position", warmup: int = 2000,
                 refresh_every: int = 5000, fit: dict[str, Any] | None = None, seed: int = 0,
                 clock: TrainingClock | None = None):
        super().__init__()
        if inputs not in INPUTS:
            raise ValueError(f"inputs: unknown {inputs!r}; allowed: {', '.join(INPUTS)}")
        self.venv, self.inputs = venv, inputs
        self.warmup, self.every = positive_int("warmup", warmup), positive_int("refresh_every", refresh_every)
        self.fit_params, self.seed, self.clock = dict(fit or {}), seed, clock or TrainingClock()
        self.last_fit: int | None = None
        self.log: list[dict[str, Any]] = []

    def _init_callback(self) -> None:
        if self.venv is None:
            env = self.training_env
            while not isinstance(env, HybridVecEnv) and hasattr(env, "venv"):  # VecNormalize and other wrappers
                env = env.venv
            if not isinstance(env, HybridVecEnv):
                raise ValueError(f"venv: ModelRefresh needs an hr.HybridVecEnv to refresh, the learner trains on "
                                 f"{type(self.training_env).__name__}; pass venv= or train on a HybridVecEnv")
            self.venv = env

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
