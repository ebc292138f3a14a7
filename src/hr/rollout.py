"""Rollouts that replace simulator steps with world-model predictions.

State s is the end-effector position. An imagined step predicts s + f(s, a) (eqs. 10-11) and builds a
synthetic observation: position and achieved_goal replaced, desired_goal unchanged, velocity left as in
the last real observation (the paper replaces position only). Which state each quantity is measured on is
said in its name: ``imagined`` (the model's state), ``simulator`` (PyBullet's).

- :func:`drift`: the same actions to simulator and model from the same start (paper eq. 14/15); the
  policy acts on the imagined state, open loop.
- :func:`imagination`: the controller acts on predicted states only, no simulator after the reset; the
  actions are then replayed on the simulator to show where the arm really ends up.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import pandas as pd

from .envs import make_env
from .world_model import WorldModel


def synthetic_observation(obs: dict, position: np.ndarray) -> dict:
    """The observation of an imagined step: position and achieved goal replaced, goal unchanged."""
    position = np.asarray(position, dtype=np.float32)
    if position.shape != (3,):
        raise ValueError(f"position: need an end-effector xyz of shape (3,), got {position.shape}")
    out = dict(obs)
    out["observation"] = np.array(obs["observation"], dtype=np.float32, copy=True)
    out["observation"][:3] = position
    out["achieved_goal"] = position.copy()
    return out


def drift(policy: Callable, model: WorldModel, trials: int, horizon: int, seed: int) -> np.ndarray:
    """Euclidean drift ||s_simulator(t) - s_imagined(t)||, shape (trials, horizon), t = 1..horizon."""
    env = make_env(horizon)
    out = np.zeros((trials, horizon))
    for i in range(trials):
        obs, _ = env.reset(seed=seed + i)
        imagined = np.asarray(obs["observation"][:3], dtype=np.float64)
        imagined_obs = obs
        for t in range(horizon):
            action = np.clip(policy(imagined_obs), -1, 1)
            real_obs, *_ = env.step(action)  # termination ignored: fixed horizon
            imagined = imagined + model.predict_delta(imagined, action)
            imagined_obs = synthetic_observation(obs, imagined)  # the last real observation is the reset
            out[i, t] = np.linalg.norm(np.asarray(real_obs["observation"][:3]) - imagined)
    return out


def imagination(policy: Callable, model: WorldModel, trials: int, horizons: Sequence[int], seed: int,
                replay: bool = True) -> pd.DataFrame:
    """Imagination-only control: one row per (trial, horizon).

    One rollout of max(horizons) steps per trial; the row for H reads its first H steps (the controller
    never sees the future, so this equals a separate H-step rollout for deterministic controllers).
    Distances to the goal: ``initial_distance``, ``final_distance`` (imagined state), and with ``replay``
    ``simulator_final_distance`` (the same actions replayed on PyBullet from the same reset).
    """
    horizons = sorted(set(int(h) for h in horizons))
    longest = horizons[-1]
    env = make_env(longest)
    rows = []
    for i in range(trials):
        obs, _ = env.reset(seed=seed + i)
        goal = np.asarray(obs["desired_goal"], dtype=np.float64)
        start = np.asarray(obs["observation"][:3], dtype=np.float64)
        state, state_obs, actions, dist = start.copy(), obs, [], []
        for _ in range(longest):
            action = np.clip(policy(state_obs), -1, 1)
            actions.append(action)
            state = state + model.predict_delta(state, action)
            state_obs = synthetic_observation(obs, state)
            dist.append(np.linalg.norm(state - goal))
        sim_dist = []
        if replay:
            for action in actions:
                real_obs, *_ = env.step(action)
                sim_dist.append(np.linalg.norm(np.asarray(real_obs["achieved_goal"]) - goal))
        initial = float(np.linalg.norm(start - goal))
        for h in horizons:
            row = {"trial": i, "horizon": h, "initial_distance": initial, "final_distance": float(dist[h - 1])}
            if replay:
                row["simulator_final_distance"] = float(sim_dist[h - 1])
            rows.append(row)
    return pd.DataFrame(rows)
