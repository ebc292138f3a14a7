"""PandaReach-v3 construction (headless PyBullet, DIRECT mode).

panda-gym 3.0.7 with gymnasium 1.x: wrappers no longer forward attributes, so the simulator is reached
through ``env.unwrapped`` (``.sim``, ``.robot``, ``.task``). Observations are dictionaries:
``observation`` = end-effector xyz + velocity, ``achieved_goal`` = end-effector xyz, ``desired_goal``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from . import guards
from .panda import CachingClient, fast_client, quiet_native_output  # noqa: F401  (hr.envs' names for them)

ENV_ID = "PandaReach-v3"
SUCCESS_THRESHOLD = 0.05  # m, eq. 1 of the paper; panda-gym's distance_threshold
ACTION_STEP = 0.05  # metres per unit action (panda-gym's end-effector control)


class ReproducibleResets(gym.Wrapper):
    """Make ``reset()`` without a seed reproducible.

    panda-gym 3.0.7 re-seeds its task from OS entropy on every ``reset(seed=None)`` (its issues 93/94), and
    SB3's vectorized environments reset that way after every episode, so training was not repeatable for
    a seed. Here an unseeded reset gets a seed drawn from a generator that the last explicit seed started.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._seeds = np.random.default_rng(0)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None:
            seed = int(self._seeds.integers(2**31 - 1))
        else:
            self._seeds = np.random.default_rng(seed)
        return self.env.reset(seed=seed, options=options)


class FiniteSteps(gym.Wrapper):
    """Refuse non-finite numbers at the simulator's door (:mod:`hr.guards`).

    A NaN or infinite action is refused before PyBullet sees it; an observation that comes back non-finite
    marks the simulator poisoned, and a poisoned environment refuses every later ``reset`` and ``step``
    (PyBullet stays NaN even after ``reset(seed)``). Costs about 5 us a step (a step is about 1.2 ms).
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._t = 0

    def reset(self, **kwargs):
        guards.check_usable(self.env)
        self._t = 0
        obs, info = self.env.reset(**kwargs)
        self._check(obs, "the reset observation")
        return obs, info

    def step(self, action):
        guards.check_usable(self.env)
        guards.check_finite("action", action, self._t)
        out = self.env.step(action)
        self._check(out[0], "the simulator's observation")
        self._t += 1
        return out

    def _check(self, obs, what: str) -> None:
        for part in obs.values():
            if not np.isfinite(part).all():
                why = f"step {self._t}: {what} is not finite"
                guards.poison(self.env, why)
                raise guards.NonFiniteError(f"{why}; this environment cannot be used again")


def make_env(max_episode_steps: int | None = None) -> gym.Env:
    """A PandaReach-v3 environment, rendering off, optionally with another time limit, reproducible resets,
    non-finite actions and states refused (:class:`FiniteSteps`)."""
    return make_panda_env(ENV_ID, max_episode_steps)


def make_panda_env(env_id: str, max_episode_steps: int | None = None, wrap=None) -> gym.Env:
    """A panda-gym environment as hr makes every one (PandaReach, PandaPush, PandaReachJoints): rendering off,
    optionally another time limit, ``wrap`` (a task's own wrapper) around panda-gym's, then reproducible resets,
    non-finite actions and states refused, the caching PyBullet client."""
    if max_episode_steps is not None:
        guards.positive_int("max_episode_steps", max_episode_steps)
    kwargs = {} if max_episode_steps is None else {"max_episode_steps": int(max_episode_steps)}
    with quiet_native_output():
        env = gym.make(env_id, **kwargs)
        return fast_client(FiniteSteps(ReproducibleResets(env if wrap is None else wrap(env))))


def goal_distance(obs: dict) -> float:
    """Euclidean distance between the end-effector (achieved goal) and the goal."""
    return float(np.linalg.norm(np.asarray(obs["achieved_goal"]) - np.asarray(obs["desired_goal"])))


class ActionRepeat(gym.Wrapper):
    """The coarse-timestep baseline as action repeat (frame skip k): one step of this wrapper applies the
    same action for k simulator steps and returns the last observation and the summed reward.

    The policy is queried once per k simulator steps while the physics still runs every step. This fits the
    paper's measured speedups (1.10-1.26x at k = 20: only the policy calls are saved); a coarser physics
    step would have saved simulator time and sped up far more. Termination is reported but does not stop
    the repetition (fixed-length rollouts).
    """

    def __init__(self, env: gym.Env, frame_skip: int):
        super().__init__(env)
        if isinstance(frame_skip, bool) or not isinstance(frame_skip, (int, np.integer)) or frame_skip < 1:
            raise ValueError(f"frame_skip: must be an integer >= 1, got {frame_skip!r}")
        self.frame_skip = int(frame_skip)

    def step(self, action):
        total = 0.0
        terminated = truncated = False
        closest = np.inf
        for _ in range(self.frame_skip):
            obs, reward, term, truncated, info = self.env.step(action)
            total += float(reward)
            terminated = terminated or bool(term)
            closest = min(closest, goal_distance(obs))
            if truncated:
                break
        info = dict(info, closest_distance=closest)  # over every simulator step of the block, not only the last
        return obs, total, terminated, truncated, info


def scripted_reach(obs: dict) -> np.ndarray:
    """PandaReach's scripted controller: straight to the goal, proportional, clipped."""
    o = np.asarray(obs["observation"], dtype=np.float64)
    return np.clip((np.asarray(obs["desired_goal"], dtype=np.float64) - o[:3]) / ACTION_STEP, -1.0, 1.0).astype(np.float32)
