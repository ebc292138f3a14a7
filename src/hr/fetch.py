"""The MuJoCo adapter: gymnasium-robotics' Fetch tasks (FetchReach-v4, FetchPush-v4) for the one batched stepper.

gymnasium-robotics 1.4.2 with ``mujoco`` 3.3.7 (``mujoco`` 4.x fails in ``set_joint_qpos`` when FetchReach is
made). A Fetch environment is reached through ``env.unwrapped`` (``.model``, ``.data``: MuJoCo's own
``MjModel`` / ``MjData``). Its observation (float64) starts with the gripper site's position (0-2); FetchReach's
(10 values) goes on with the two finger joints (3-4), the site's velocity times the step's duration (5-7: metres
per step, not m/s) and the fingers' (8-9). FetchPush's (25 values) is the site's position (0-2), the object's
(3-5), the object relative to the site (6-8), the fingers (9-10), the object's rotation (11-13, Euler angles),
its velocity relative to the site's (14-16, metres per step), its angular velocity (17-19, radians per step),
the site's velocity (20-22) and the fingers' (23-24). The action is 4 values, the end-effector displacement
(x 0.05 m) and the gripper, which both tasks block: the stepper's 3-value actions get a zero gripper.

:class:`FetchLayout` is the task's state for :class:`hr.stepper.BatchStepper`; FetchReach's is the gripper site,
FetchPush's the site and the object (positions 0-5; velocities 20-22 and 14-16):

- a **real step** is ``env.step``'s own calls on the unwrapped environment (``_set_action``, ``_mujoco_step``:
  20 MuJoCo substeps, ``_step_callback``, ``_get_obs``), without its reward, info and wrappers: the same
  physics and the same observation, bit for bit;
- a **teleport** writes MuJoCo's state: the seven arm joints that put the gripper site at the imagined position
  with the gripper's orientation kept (Newton steps on MuJoCo's own kinematics, ``mj_jacSite``, on a scratch
  ``MjData``: nothing is stepped), their velocities so that the site moves at the imagined velocity, and the
  mocap target on the gripper (the weld that moves the arm is satisfied at the write), then ``mj_forward``.
  The joints read back are the ones written, exactly; the site lands within :data:`PLACEMENT_TOLERANCE` of the
  imagined position where the arm reaches it with that orientation (PyBullet's IK, :func:`hr.panda.place`,
  lands 1e-4 to 1e-2 m off and zeroes the velocities); beyond that reach (FetchPush: a gripper imagined far out
  and low, the elbow straight) the Newton steps stop after :data:`PLACEMENT_ITERATIONS` near the closest
  reachable point (measured: 2.5 mm off, where the best solution keeping the orientation is 2.2 mm off), and
  ``arm_error_m`` records how far. On FetchPush the object's free joint is written too (:func:`place_object`): its position the
  imagined one, exactly (the object's site is its body's origin), its orientation kept, and at rest (velocity and
  angular velocity zero, as :mod:`hr.contact`'s PandaPush teleport leaves the cube): the observation's object
  velocity is relative to the site, and a Markov model's imagined velocity there is the object's own step, so
  neither is a velocity to write. Nothing is separated: an imagined object inside the gripper or the table is
  written there, and MuJoCo's contacts push it out during the next step.

Between real steps the observation's other values (FetchPush: the relative position, the rotation, the angular
velocity) stay as the last real step left them; :func:`scripted_fetch_push` reads the positions only.

:func:`read_state` / :func:`write_state` copy and restore MuJoCo's whole state (time, joints, velocities,
mocap, actuators, the solver's warm start): a write then a step gives what the step from the read state gave,
bit for bit.
"""

from __future__ import annotations

import contextlib
import io
from typing import Sequence

import gymnasium as gym
import mujoco
import numpy as np

from . import guards
from .envs import FiniteSteps
from .stepper import Layout

FETCH_REACH, FETCH_PUSH = "FetchReach-v4", "FetchPush-v4"
REACH_WIDTH, PUSH_WIDTH = 10, 25  # the observation's values
GRIP_SITE, GRIPPER_BODY = "robot0:grip", "robot0:gripper_link"
OBJECT_JOINT, OBJECT_SITE = "object0:joint", "object0"
ARM_JOINTS = tuple(f"robot0:{j}_joint" for j in ("shoulder_pan", "shoulder_lift", "upperarm_roll", "elbow_flex",
                                                 "forearm_roll", "wrist_flex", "wrist_roll"))
PLACEMENT_TOLERANCE = 1e-9  # m: the Newton steps stop once the site is this close to the imagined position
PLACEMENT_ITERATIONS, DAMPING = 50, 1e-9
STATE_FIELDS = ("qpos", "qvel", "act", "ctrl", "mocap_pos", "mocap_quat", "qacc_warmstart")


def make_fetch_env(max_episode_steps: int | None = None, env_id: str = FETCH_REACH) -> gym.Env:
    """A gymnasium-robotics Fetch environment (default FetchReach-v4), rendering off, optionally with another
    time limit, non-finite actions and states refused (:class:`hr.envs.FiniteSteps`)."""
    with contextlib.redirect_stderr(io.StringIO()):  # a release notice it prints on import (notebook outputs)
        import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    kwargs = {} if max_episode_steps is None else {"max_episode_steps": guards.positive_int("max_episode_steps",
                                                                                             max_episode_steps)}
    return FiniteSteps(gym.make(env_id, **kwargs))


def make_fetch_push_env(max_episode_steps: int | None = None) -> gym.Env:
    """FetchPush-v4 as :func:`make_fetch_env` makes it."""
    return make_fetch_env(max_episode_steps, FETCH_PUSH)


def fetch_action(action: np.ndarray) -> np.ndarray:
    """A 3-value end-effector action as Fetch's 4 (float32, the gripper 0: FetchReach blocks it)."""
    out = np.zeros(4, np.float32)
    out[:3] = action
    return out


def scripted_fetch_reach(obs: dict, step: float = 0.05) -> np.ndarray:
    """FetchReach's scripted controller for ``env.step``: straight to the goal, proportional (an action of 1 asks
    for ``step`` metres, Fetch's action scale), clipped, the gripper 0."""
    o = np.asarray(obs["observation"], np.float64)
    return fetch_action(np.clip((np.asarray(obs["desired_goal"], np.float64) - o[:3]) / step, -1.0, 1.0))


# FetchPush's scripted controller (as hr.push.scripted_push for PandaPush)
OBJECT_HALF = 0.025  # the object's half size, m (a 5 cm box)
HOVER = 0.06  # approach height of the gripper site above the object's centre, m
BELOW = 0.01  # the site this far below the object's centre while pushing, m
HOLD = 0.01  # the object this close to the goal (m): the controller stops
PUSH_SPEED = 0.6  # the largest action while pushing: the object must not slide past the goal
SLOW_WITHIN = 0.08  # closer than this to the goal (m), the push slows in proportion


def fetch_push_step(observation: np.ndarray, goal: np.ndarray, step: float = 0.05) -> np.ndarray:
    """FetchPush's scripted end-effector action (3,) for one observation row and goal: up to :data:`HOVER` above
    the object, over to behind it on the line from the goal through it, down to the pushing height, then push
    along the line, steering back onto it and slower near the goal; stop within :data:`HOLD` of it."""
    o, goal = np.asarray(observation, np.float64), np.asarray(goal, np.float64)
    site, obj = o[:3], o[3:6]
    to_goal = goal[:2] - obj[:2]
    dist = float(np.linalg.norm(to_goal))
    if dist < HOLD:
        return np.zeros(3)
    direction = to_goal / dist
    normal = np.array([-direction[1], direction[0]])
    rel = site[:2] - obj[:2]
    along, across = rel @ direction, rel @ normal
    low, behind = obj[2] - BELOW, OBJECT_HALF + 0.035
    start = obj[:2] - direction * behind  # where the push starts
    if along < -OBJECT_HALF and abs(across) < 0.015:
        if site[2] > low + 0.012:  # behind the object and on its line: lower, gently
            return np.clip(0.7 * (np.array([*start, low]) - site) / step, -1.0, 1.0)
        # pushing: through the object toward the goal, steering back onto the line
        target = np.array([*(obj[:2] + direction * min(0.05, dist) - normal * across * 2.0), low])
        move = np.clip((target - site) / step, -1.0, 1.0)
        speed = PUSH_SPEED * min(1.0, dist / SLOW_WITHIN)
        return move * min(1.0, speed / max(float(np.linalg.norm(move)), 1e-9))
    if site[2] < obj[2] + HOVER - 0.03 and np.linalg.norm(rel) < behind + 0.04:
        target = np.array([*site[:2], obj[2] + HOVER])  # low beside or in front of the object: lift first
    else:
        target = np.array([*start, obj[2] + HOVER])
    return np.clip((target - site) / step, -1.0, 1.0)


def scripted_fetch_push(obs: dict) -> np.ndarray:
    """FetchPush's scripted controller for ``env.step`` (:func:`fetch_push_step`), the gripper 0."""
    return fetch_action(fetch_push_step(obs["observation"], obs["desired_goal"]))


def read_state(env) -> dict[str, np.ndarray | float]:
    """MuJoCo's whole state of ``env`` (copies)."""
    data = env.unwrapped.data
    return {"time": float(data.time), **{f: getattr(data, f).copy() for f in STATE_FIELDS}}


def write_state(env, state: dict) -> None:
    """Restore a state from :func:`read_state`, exactly, then ``mj_forward``."""
    u = env.unwrapped
    u.data.time = state["time"]
    for f in STATE_FIELDS:
        getattr(u.data, f)[:] = state[f]
    mujoco.mj_forward(u.model, u.data)


class _Arm:
    """A Fetch model's indices for placement, and a scratch ``MjData`` to solve in (kept on the environment)."""

    def __init__(self, model):
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in ARM_JOINTS]
        self.qpos = np.array([model.jnt_qposadr[i] for i in ids])
        self.dofs = np.array([model.jnt_dofadr[i] for i in ids])
        limited = np.array([bool(model.jnt_limited[i]) for i in ids])
        ranges = np.array([model.jnt_range[i] for i in ids])
        self.low = np.where(limited, ranges[:, 0], -np.inf)
        self.high = np.where(limited, ranges[:, 1], np.inf)
        self.site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, GRIP_SITE)
        self.body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, GRIPPER_BODY)
        self.mocap = int(model.body_mocapid[model.eq_obj1id[0]])
        self.scratch = mujoco.MjData(model)
        self.jacp, self.jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        self.rotation = np.zeros(3)

    def jacobian(self, model, data) -> np.ndarray:
        """(6, 7): the site's translation and rotation against the arm joints (kinematics done on ``data``)."""
        mujoco.mj_jacSite(model, data, self.jacp, self.jacr, self.site)
        return np.vstack([self.jacp[:, self.dofs], self.jacr[:, self.dofs]])


def _arm(u) -> _Arm:
    arm = u.__dict__.get("_hr_arm")
    if arm is None:
        arm = u._hr_arm = _Arm(u.model)
    return arm


def _damped(jac: np.ndarray, error: np.ndarray) -> np.ndarray:
    """Damped least squares: the joint change (7,) that best moves by ``error`` (6,)."""
    return jac.T @ np.linalg.solve(jac @ jac.T + DAMPING * np.eye(len(error)), error)


def place_gripper(env, position: np.ndarray, velocity: np.ndarray | None = None,
                  tolerance: float = PLACEMENT_TOLERANCE, iterations: int = PLACEMENT_ITERATIONS) -> dict:
    """Write MuJoCo's state so that the gripper site is at ``position`` (m), the gripper's orientation kept, and
    (``velocity``, metres per step as Fetch observes it) the site moving at it; the other joints keep their
    positions and velocities (module docstring). Returns the site's error (m), its velocity's (m per step) and
    the Newton steps taken."""
    u = env.unwrapped
    model, data, arm = u.model, u.data, _arm(u)
    s = arm.scratch
    s.qpos[:] = data.qpos
    target = np.asarray(position, np.float64)
    keep = data.xquat[arm.body].copy()  # the orientation the mocap weld holds
    error = np.zeros(6)
    done = 0
    for done in range(iterations + 1):
        mujoco.mj_kinematics(model, s)
        mujoco.mj_comPos(model, s)
        error[:3] = target - s.site_xpos[arm.site]
        mujoco.mju_subQuat(arm.rotation, keep, s.xquat[arm.body])  # in the body's frame
        error[3:] = s.xmat[arm.body].reshape(3, 3) @ arm.rotation
        if np.linalg.norm(error[:3]) <= tolerance or done == iterations:
            break
        s.qpos[arm.qpos] = np.clip(s.qpos[arm.qpos] + _damped(arm.jacobian(model, s), error), arm.low, arm.high)
    data.qpos[arm.qpos] = s.qpos[arm.qpos]
    if velocity is not None:  # the site's velocity from the arm joints, the others' contribution kept
        jac = arm.jacobian(model, s)
        s.qvel[:] = data.qvel
        s.qvel[arm.dofs] = 0.0
        others = np.concatenate([arm.jacp @ s.qvel, arm.jacr @ s.qvel])
        wanted = np.concatenate([np.asarray(velocity, np.float64) / u.dt, np.zeros(3)]) - others
        data.qvel[arm.dofs] = _damped(jac, wanted)
    data.mocap_pos[arm.mocap] = s.xpos[arm.body]
    data.mocap_quat[arm.mocap] = s.xquat[arm.body]
    mujoco.mj_forward(model, data)
    placed = {"arm_error_m": float(np.linalg.norm(data.site_xpos[arm.site] - target)), "iterations": done}
    if velocity is not None:
        mujoco.mj_jacSite(model, data, arm.jacp, arm.jacr, arm.site)
        placed["velocity_error"] = float(np.linalg.norm(arm.jacp @ data.qvel * u.dt - velocity))
    return placed


def place_object(env, position: np.ndarray) -> dict:
    """Write the object's free joint (FetchPush): at ``position`` (m) exactly, its orientation kept, at rest
    (module docstring); no ``mj_forward`` (:func:`place_gripper`'s follows). Returns how far it moved (m)."""
    u = env.unwrapped
    joint = mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_JOINT, OBJECT_JOINT)
    q, v = u.model.jnt_qposadr[joint], u.model.jnt_dofadr[joint]
    before = u.data.qpos[q:q + 3].copy()
    u.data.qpos[q:q + 3] = position
    u.data.qvel[v:v + 6] = 0.0
    return {"object_moved_m": float(np.linalg.norm(u.data.qpos[q:q + 3] - before))}


class FetchLayout(Layout):
    """A Fetch task's state for :class:`hr.stepper.BatchStepper` (module docstring): the whole observation,
    float64 as MuJoCo gives it; ``width`` :data:`REACH_WIDTH` (FetchReach) the gripper site's position and
    velocity, :data:`PUSH_WIDTH` (FetchPush) the site's and the object's (velocities in metres per step, so a
    Markov model's imagined velocity is its delta: :meth:`velocity_dt` 1); real steps through the unwrapped
    environment; teleports written into MuJoCo's state (:func:`place_gripper`, velocities too;
    :func:`place_object`)."""

    dtype = np.float64
    writes_velocity = True

    def __init__(self, width: int = REACH_WIDTH):
        if width not in (REACH_WIDTH, PUSH_WIDTH):
            raise ValueError(f"width: a Fetch observation has {REACH_WIDTH} (FetchReach) or {PUSH_WIDTH} (FetchPush) "
                             f"values, got {width!r}")
        self.width, self.has_object = width, width == PUSH_WIDTH
        if self.has_object:
            self.positions, self.velocities = slice(0, 6), (20, 21, 22, 14, 15, 16)
        else:
            self.positions, self.velocities = slice(0, 3), slice(width - 5, width - 2)

    def handles(self, envs: Sequence) -> list[tuple]:
        from gymnasium_robotics.envs.fetch.fetch_env import MujocoFetchEnv

        for e in envs:
            guards.check_usable(e)
            if not isinstance(e.unwrapped, MujocoFetchEnv):
                raise ValueError(f"envs: the Fetch task needs gymnasium-robotics Fetch environments (hr.fetch."
                                 f"make_fetch_env), got {type(e.unwrapped).__name__}")
        return [(e.unwrapped, e.unwrapped.data) for e in envs]

    def velocity_dt(self, _env) -> float:
        return 1.0

    def real_step(self, _env, robot, _data, action: np.ndarray) -> np.ndarray:
        a = np.clip(fetch_action(action), robot.action_space.low, robot.action_space.high)
        robot._set_action(a)
        robot._mujoco_step(a)
        robot._step_callback()
        return robot._get_obs()["observation"]

    def teleport(self, env, _robot, _data, positions: np.ndarray, velocities: np.ndarray | None = None) -> dict:
        if not self.has_object:
            return place_gripper(env, positions[:3], velocities)
        moved = place_object(env, positions[3:6])
        return {**place_gripper(env, positions[:3], None if velocities is None else velocities[:3]), **moved}
