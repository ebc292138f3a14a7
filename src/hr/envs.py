"""PandaReach-v3 construction (headless PyBullet, DIRECT mode).

panda-gym 3.0.7 with gymnasium 1.x: wrappers no longer forward attributes, so the simulator is reached
through ``env.unwrapped`` (``.sim``, ``.robot``, ``.task``). Observations are dictionaries:
``observation`` = end-effector xyz + velocity, ``achieved_goal`` = end-effector xyz, ``desired_goal``.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from typing import Iterator

import gymnasium as gym
import numpy as np

ENV_ID = "PandaReach-v3"
SUCCESS_THRESHOLD = 0.05  # m, eq. 1 of the paper; panda-gym's distance_threshold


@contextlib.contextmanager
def quiet_native_output() -> Iterator[None]:
    """Silence what PyBullet's C code prints on import and connect (it would land in notebook outputs)."""
    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    sys.stderr.flush()
    libc.fflush(None)
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in saved:
            os.dup2(devnull, fd)
        yield
    finally:
        libc.fflush(None)
        for fd, copy in saved.items():
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)


with quiet_native_output():
    import panda_gym  # noqa: F401  (registers PandaReach-v3; imported here so spawned workers see it)


def make_env(max_episode_steps: int | None = None) -> gym.Env:
    """A PandaReach-v3 environment, rendering off, optionally with another time limit."""
    kwargs = {} if max_episode_steps is None else {"max_episode_steps": int(max_episode_steps)}
    with quiet_native_output():
        return gym.make(ENV_ID, **kwargs)


def goal_distance(obs: dict) -> float:
    """Euclidean distance between the end-effector (achieved goal) and the goal."""
    return float(np.linalg.norm(np.asarray(obs["achieved_goal"]) - np.asarray(obs["desired_goal"])))
