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

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from .envs import ACTION_STEP, make_panda_env
from .panda import renew_object  # noqa: F401  (hr.push's name for it)

PUSH_ENV_ID = "PandaPush-v3"
CUBE_HALF = 0.02  # the cube's half size, m
HOVER = 0.10  # approach height of the end effector, m (the fingers reach below it)
PUSH_HEIGHT = 0.022  # the end effector at the cube's centre height while pushing
STEP = ACTION_STEP  # metres per unit action (panda-gym's end-effector control)
HOLD = 0.015  # the cube this close to the goal (m): the controller stops
PUSH_SPEED = 0.5  # the largest action while pushing: the cube must not slide past the goal
SLOW_WITHIN = 0.08  # closer than this to the goal (m), the push slows in proportion


class FreshContacts(gym.Wrapper):
    """Every ``reset`` starts from a cube with no contact history, so one environment serves many episodes.

    PyBullet keeps a persistent contact manifold for every pair of touching bodies (the points and their
    accumulated impulses, the solver's warm start), and resetting a body's pose and velocity leaves it in
    place: after another pushing episode, the same seed and the same actions gave a first step 2 mm apart
    and a cube metres apart by the end (``saveState`` / ``restoreState`` and zeroing the cube's velocities did
    not change that, measured). Removing the cube and creating it again, as panda-gym's scene creates it,
    drops its manifolds; the task's reset then places it. Measured: an episode after 3 or 20 others repeats
    a fresh environment's first episode bit for bit (``tests/test_contact.py``), and the renewal costs about
    0.1 ms against about 50 ms to make an environment."""

    def reset(self, **kwargs):
        renew_object(self.env.unwrapped)
        return self.env.reset(**kwargs)


def make_push_env(max_episode_steps: int | None = None) -> gym.Env:
    """PandaPush-v3 with the project's wrappers: reproducible resets, a cube without contact history at
    every reset (:class:`FreshContacts`: one environment serves many episodes, each as a fresh environment's
    first), non-finite actions and states refused."""
    return make_panda_env(PUSH_ENV_ID, max_episode_steps, FreshContacts)


def scripted_push(obs: dict, gain: float = 1.0, hover: float = HOVER, push_height: float = PUSH_HEIGHT) -> np.ndarray:
    """The scripted controller's action for one observation (module docstring); ``hover`` and ``push_height``
    set its approach and pushing heights (section 9's weaker variants, :class:`PushController`)."""
    HOVER, PUSH_HEIGHT = hover, push_height  # noqa: N806  (the module's constants, overridable)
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


@dataclass(frozen=True)
class PushController:
    """A push controller of the scripted family (section 9's controller choice): the scripted pusher with
    Gaussian action noise of std ``noise`` (drawn per episode from a generator seeded by the episode's seed,
    so the simulator and a hybrid rollout of the same episode see the same draws), approach and pushing
    heights ``hover`` and ``push_height``, and ``delay`` steps of no action before it starts."""

    name: str
    noise: float = 0.0
    hover: float = HOVER
    push_height: float = PUSH_HEIGHT
    delay: int = 0

    def draws(self, seeds, steps: int) -> np.ndarray | None:
        """Each episode's noise (B, steps, 3), or None without noise."""
        if self.noise == 0.0:
            return None
        return np.stack([np.random.default_rng([int(s), 38]).standard_normal((steps, 3)) for s in seeds])

    def act(self, obs: dict, step: int, draw: np.ndarray | None) -> np.ndarray:
        if step < self.delay:
            return np.zeros(3, np.float32)
        a = scripted_push(obs, hover=self.hover, push_height=self.push_height)
        if draw is not None:
            a = np.clip(a + self.noise * draw, -1.0, 1.0).astype(np.float32)
        return a


SCRIPTED = PushController("scripted")
# five controllers of clearly different quality (section 9's choice; their success on the simulator: the report)
CONTROLLERS = (SCRIPTED, PushController("late by 20 steps", delay=20), PushController("low hover (3.5 cm)", hover=0.035),
               PushController("high push (4.5 cm)", push_height=0.045), PushController("action noise 0.3", noise=0.3))
