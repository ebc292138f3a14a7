"""PandaPush-v3: the contact-rich task of report section 9, and a scripted controller for it.

The arm (gripper blocked closed) pushes a 4 cm cube across the table to a goal; the observation holds 18
values: end-effector position and velocity (0:6), the cube's position (6:9), rotation (9:12), linear
velocity (12:15) and angular velocity (15:18). Success is the cube within 5 cm of the goal.

:func:`scripted_push` approaches the cube from behind along the goal direction at hover height, lowers to
the cube's centre height, and pushes through it toward the goal, correcting its line as it goes; it
never reads the simulator, only the observation, so it runs on imagined observations as well; it stops once the cube
is within 1.5 cm of the goal.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from . import guards
from .envs import FiniteSteps, ReproducibleResets, fast_client, quiet_native_output

PUSH_ENV_ID = "PandaPush-v3"
CUBE_HALF = 0.02  # the cube's half size, m
HOVER = 0.10  # approach height of the end effector, m (the fingers reach below it)
PUSH_HEIGHT = 0.022  # the end effector at the cube's centre height while pushing
STEP = 0.05  # metres per unit action (panda-gym's end-effector control)
HOLD = 0.015  # the cube this close to the goal (m): the controller stops
PUSH_SPEED = 0.5  # the largest action while pushing: the cube must not slide past the goal
SLOW_WITHIN = 0.08  # closer than this to the goal (m), the push slows in proportion


def make_push_env(max_episode_steps: int | None = None) -> gym.Env:
    """PandaPush-v3 with the project's wrappers: reproducible resets, non-finite actions and states refused.

    One episode per environment where results must repeat: PyBullet carries hidden contact state from one
    episode into the next (measured: the same seed and the same actions after another pushing episode gave
    a different first step, 2 mm, and the cube metres apart by the end; ``saveState`` / ``restoreState``
    did not remove it), while the first episode of a fresh environment repeats exactly."""
    import panda_gym  # noqa: F401  (registers the environments)

    if max_episode_steps is not None:
        guards.positive_int("max_episode_steps", max_episode_steps)
    kwargs = {} if max_episode_steps is None else {"max_episode_steps": int(max_episode_steps)}
    with quiet_native_output():
        return fast_client(FiniteSteps(ReproducibleResets(gym.make(PUSH_ENV_ID, **kwargs))))


def scripted_push(obs: dict, gain: float = 1.0) -> np.ndarray:
    """The scripted controller's action for one observation (module docstring)."""
    o = np.asarray(obs["observation"], dtype=np.float64)
    ee, cube, goal = o[:3], o[6:9], np.asarray(obs["desired_goal"], dtype=np.float64)
    to_goal = goal[:2] - cube[:2]
    dist = np.linalg.norm(to_goal)
    direction = to_goal / dist if dist > 1e-6 else np.array([1.0, 0.0])
    normal = np.array([-direction[1], direction[0]])
    rel = ee[:2] - cube[:2]
    along, across = rel @ direction, rel @ normal
    if dist < HOLD:
        return np.zeros(3, np.float32)  # the cube is at the goal: stop (a fixed horizon would push it past)
    behind = CUBE_HALF + 0.03  # where the push starts, behind the cube's centre
    start = cube[:2] - direction * behind
    if along < -CUBE_HALF and abs(across) < 0.015:
        if ee[2] > PUSH_HEIGHT + 0.012:  # behind the cube and on its line: lower, gently
            target = np.array([*start, PUSH_HEIGHT])
            return np.clip(0.5 * gain * (target - ee) / STEP, -1.0, 1.0).astype(np.float32)
        # pushing: through the cube toward the goal, steering back onto the line
        target_xy = cube[:2] + direction * min(0.05, dist) - normal * across * 2.0
        target = np.array([*target_xy, PUSH_HEIGHT])
        step = np.clip(gain * (target - ee) / STEP, -1.0, 1.0)
        speed = PUSH_SPEED * min(1.0, dist / SLOW_WITHIN)  # slower as the cube nears the goal
        return (step * min(1.0, speed / max(np.linalg.norm(step), 1e-9))).astype(np.float32)
    if ee[2] < HOVER - 0.03 and np.linalg.norm(rel) < behind + 0.04:
        target = np.array([*ee[:2], HOVER])  # low beside or in front of the cube: lift before moving over
    else:
        target = np.array([*start, HOVER])
    return np.clip(gain * (target - ee) / STEP, -1.0, 1.0).astype(np.float32)
