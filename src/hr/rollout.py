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

import contextlib
from typing import TYPE_CHECKING, Iterator, Sequence

import numpy as np
import pandas as pd

from . import guards
from .datasets import as_index
from .envs import SUCCESS_THRESHOLD, make_env
from .guards import check_finite
from .policies import Policy, as_callable
from .records import HybridRecord

if TYPE_CHECKING:  # annotations only: hr.world_model loads torch
    from .world_model import WorldModel


@contextlib.contextmanager
def seed_controller(seed: int) -> Iterator[None]:
    """Within the block, torch's generator (from which GRPO's grouped selection draws) is seeded with
    ``seed``, so every rollout repeats; the caller's generator state is restored afterwards."""
    import torch

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield


def check_time_limit(env, horizon: int) -> None:
    """A rollout of ``horizon`` steps needs an environment that allows them (its TimeLimit)."""
    limit = getattr(getattr(env, "spec", None), "max_episode_steps", None)
    if limit is not None and limit < horizon:
        raise ValueError(f"env: its time limit is {limit} steps, the rollout needs {horizon}; "
                         f"make it with hr.make_env({horizon})")


def synthetic_observation(obs: dict, position: np.ndarray, positions: slice | tuple = slice(0, 3)) -> dict:
    """The observation of an imagined step: position and achieved goal replaced, goal unchanged. ``positions``:
    where the state's values go in the observation row (a task's layout's; the first 3, the end effector's, are
    the achieved goal)."""
    position = np.asarray(position, dtype=np.float32)
    count = len(range(len(obs["observation"]))[positions]) if isinstance(positions, slice) else len(positions)
    if position.shape != (count,) or count < 3:
        raise ValueError(f"position: need the state's {count} positions (an end-effector xyz first), shape ({count},), "
                         f"got {position.shape}")
    out = dict(obs)
    out["observation"] = np.array(obs["observation"], dtype=np.float32, copy=True)
    out["observation"][as_index(positions)] = position
    out["achieved_goal"] = position[:3].copy()
    return out


def _check_common(trials: int, seed: int) -> tuple[int, int]:
    trials = guards.positive_int("trials", trials)
    seed = guards.positive_int("seed", seed, minimum=0)
    return trials, seed


def drift(policy: Policy, model: WorldModel, trials: int, horizon: int, seed: int) -> np.ndarray:
    """Euclidean drift ||s_simulator(t) - s_imagined(t)||, shape (trials, horizon), t = 1..horizon."""
    trials, seed = _check_common(trials, seed)
    policy = as_callable(policy)
    horizon = guards.positive_int("horizon", horizon)
    env = make_env(horizon)
    out = np.zeros((trials, horizon))
    for i in range(trials):
        obs, _ = env.reset(seed=seed + i)
        with seed_controller(seed + i):
            imagined = np.asarray(obs["observation"][:3], dtype=np.float64)
            imagined_obs = obs
            for t in range(horizon):
                action = np.clip(policy(imagined_obs), -1, 1)
                real_obs, *_ = env.step(action)  # termination ignored: fixed horizon
                imagined = imagined + model.predict_delta(imagined, action)
                check_finite("world-model state", imagined, t)
                imagined_obs = synthetic_observation(obs, imagined)  # the last real observation is the reset
                out[i, t] = np.linalg.norm(np.asarray(real_obs["observation"][:3]) - imagined)
    return out


def imagination(policy: Policy, model: WorldModel, trials: int, horizons: Sequence[int], seed: int,
                replay: bool = True) -> pd.DataFrame:
    """Imagination-only control: one row per (trial, horizon).

    One rollout of max(horizons) steps per trial; the row for H reads its first H steps (the controller
    never sees the future, so this equals a separate H-step rollout for deterministic controllers).
    Distances to the goal: ``initial_distance``, ``final_distance`` (imagined state), and with ``replay``
    ``simulator_final_distance`` (the same actions replayed on PyBullet from the same reset).
    """
    trials, seed = _check_common(trials, seed)
    policy = as_callable(policy)
    if isinstance(horizons, (int, np.integer)) or not len(horizons):
        raise ValueError(f"horizons: need a non-empty list of integers >= 1, got {horizons!r}")
    horizons = sorted(set(guards.positive_int("horizons entry", h) for h in horizons))
    longest = horizons[-1]
    env = make_env(longest)
    rows = []
    for i in range(trials):
        obs, _ = env.reset(seed=seed + i)
        with seed_controller(seed + i):
            goal = np.asarray(obs["desired_goal"], dtype=np.float64)
            start = np.asarray(obs["observation"][:3], dtype=np.float64)
            state, state_obs, actions, dist = start.copy(), obs, [], []
            for _ in range(longest):
                action = np.clip(policy(state_obs), -1, 1)
                check_finite("action", action, len(actions))
                actions.append(action)
                state = state + model.predict_delta(state, action)
                check_finite("world-model state", state, len(actions) - 1)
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


# --- hybrid rollout (paper, "Hybrid Rollout Control Framework") ---------------------------------------




def sparse_reward(distance: float) -> float:
    """PandaReach's sparse reward on a goal distance: -1 unless within 0.05 m (panda-gym's ``compute_reward``).
    A NaN distance is refused (panda-gym would score it 0.0, the best reward)."""
    check_finite("goal distance", distance)
    return -float(distance > SUCCESS_THRESHOLD)


def hybrid_rollout(env, policy: Policy, model, sync_interval: int, horizon: int, seed: int,
                   record: bool = True, start: dict | None = None, task=None) -> HybridRecord | None:
    """Run T = ``horizon`` steps; step t is a simulator step when t mod N == 0, else a world-model step.

    At a real step the simulator executes the action and its observation becomes the current one (the
    observation jumps back to the simulator's own state). At an imagined step the model predicts
    s + f(s, a) and a synthetic observation replaces position and achieved goal, desired goal unchanged.
    Reaching the goal does not end the rollout. ``env`` must allow ``horizon`` steps without truncation.
    With ``record=False`` nothing is kept (the timing path); ``start`` is the observation of a reset the
    caller already made with ``seed`` (so that timing can leave the reset out). ``task``: None, PandaReach-v3;
    else a reach task's name or :class:`hr.tasks.Task` (:data:`hr.tasks.ROLLOUT_TASKS`): the policy gives the
    task's action (the end effector's 3 values, PandaReachJoints' 7), the environment steps
    :meth:`hr.tasks.Task.env_action` of it, and the state is the task's positions (the end effector's, and
    PandaReachJoints' joint angles after it); the record holds the end effector's.
    """
    n = guards.positive_int("sync_interval", sync_interval)
    from .tasks import reach_task

    t_ = reach_task(task)
    ix = slice(0, 3) if t_ is None else as_index(t_.layout.positions)
    policy = as_callable(policy, t_)
    t_max = guards.positive_int("horizon", horizon)
    check_time_limit(env, -(-t_max // n))  # the simulator is stepped at t = 0, N, 2N, ...
    obs = start if start is not None else env.reset(seed=seed)[0]
    with seed_controller(seed):  # step 0 is real, so last_real is set before an imagined step reads it
        state = np.asarray(obs["observation"][ix], dtype=np.float64)
        if record:
            goal = np.asarray(obs["desired_goal"], dtype=np.float64)
            real = np.zeros(t_max, dtype=bool)
            observed = np.empty((t_max + 1, 3))
            simulator = np.empty((t_max + 1, 3))
            actions = np.empty((t_max, 3 if t_ is None else t_.actions))
            rewards = np.empty(t_max)
            observed[0] = simulator[0] = state[:3]
        for t in range(t_max):
            action = np.clip(policy(obs), -1.0, 1.0)
            check_finite("action", action, t)
            if t == 0 and t_ is not None:
                t_.check_action(action, "policy")  # the task's action width, one line before the simulator sees it
            if t % n == 0:
                obs, reward, *_ = env.step(action if t_ is None else t_.env_action(action))
                last_real = obs
                state = np.asarray(obs["observation"][ix], dtype=np.float64)
            else:
                state = state + model.predict_delta(state, action)
                check_finite("world-model state", state, t)
                obs = synthetic_observation(last_real, state, ix)
                reward = None
            if record:
                real[t] = t % n == 0
                observed[t + 1] = state[:3]
                simulator[t + 1] = np.asarray(last_real["observation"][ix], dtype=np.float64)[:3]
                actions[t] = action
                rewards[t] = float(reward) if reward is not None else sparse_reward(np.linalg.norm(state[:3] - goal))
        if not record:
            return None
        return HybridRecord(real, observed, simulator, actions, rewards, goal)


def frame_skip_rollout(env, policy: Policy, frame_skip: int, horizon: int, seed: int,
                       start: dict | None = None) -> dict:
    """The coarse-timestep baseline: ``horizon`` simulator steps, the policy queried every ``frame_skip``-th.

    ``env`` is a plain PandaReach (with a time limit >= horizon); it is wrapped in :class:`ActionRepeat`.
    Success and distance are measured on the states the policy observes (after each repeated block);
    ``any_time_success_every_step`` also counts the simulator steps inside a block (passing through the goal).
    """
    from .envs import ActionRepeat

    k = guards.positive_int("frame_skip", frame_skip)
    policy = as_callable(policy)
    t_max = guards.positive_int("horizon", horizon)
    check_time_limit(env, t_max)
    wrapped = ActionRepeat(env, k)
    obs = start if start is not None else wrapped.reset(seed=seed)[0]
    with seed_controller(seed):
        goal = np.asarray(obs["desired_goal"], dtype=np.float64)
        distances, closest, reward, steps = [], np.inf, 0.0, 0
        while steps < t_max:
            action = np.clip(policy(obs), -1.0, 1.0)
            wrapped.frame_skip = min(k, t_max - steps)
            obs, r, _, _, info = wrapped.step(action)
            steps += wrapped.frame_skip
            reward += r
            closest = min(closest, info["closest_distance"])
            distances.append(np.linalg.norm(np.asarray(obs["achieved_goal"], dtype=np.float64) - goal))
        d = np.asarray(distances)
        return {"any_time_success": bool((d < SUCCESS_THRESHOLD).any()),
                "any_time_success_every_step": bool(closest < SUCCESS_THRESHOLD),
                "final_state_success": bool(d[-1] < SUCCESS_THRESHOLD), "reward": float(reward), "length": steps,
                "final_distance": float(d[-1]), "policy_calls": int(len(d))}
