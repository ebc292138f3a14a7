"""The MuJoCo adapter: gymnasium-robotics' Fetch tasks (FetchReach-v4) for the one batched stepper.

gymnasium-robotics 1.4.2 with ``mujoco`` 3.3.7 (``mujoco`` 4.x fails in ``set_joint_qpos`` when FetchReach is
made). A Fetch environment is reached through ``env.unwrapped`` (``.model``, ``.data``: MuJoCo's own
``MjModel`` / ``MjData``). Its observation (FetchReach: 10 values, float64) is the gripper site's position (0-2),
the two finger joints (3-4), the site's velocity times the step's duration (5-7: metres per step, not m/s)
and the fingers' (8-9); its action is 4 values, the end-effector displacement (x 0.05 m) and the gripper,
which FetchReach blocks: the stepper's 3-value actions get a zero gripper.

:class:`FetchLayout` is the task's state for :class:`hr.stepper.BatchStepper`:

- a **real step** is ``env.step``'s own calls on the unwrapped environment (``_set_action``, ``_mujoco_step``:
  20 MuJoCo substeps, ``_step_callback``, ``_get_obs``), without its reward, info and wrappers: the same
  physics and the same observation, bit for bit;
- a **teleport** writes MuJoCo's state: the seven arm joints that put the gripper site at the imagined position
  with the gripper's orientation kept (Newton steps on MuJoCo's own kinematics, ``mj_jacSite``, on a scratch
  ``MjData``: nothing is stepped), their velocities so that the site moves at the imagined velocity, and the
  mocap target on the gripper (the weld that moves the arm is satisfied at the write), then ``mj_forward``.
  The joints read back are the ones written, exactly; the site lands within :data:`PLACEMENT_TOLERANCE` of the
  imagined position (PyBullet's IK, :func:`hr.stepper.place`, lands 1e-4 to 1e-2 m off and zeroes the
  velocities).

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

FETCH_REACH = "FetchReach-v4"
GRIP_SITE, GRIPPER_BODY = "robot0:grip", "robot0:gripper_link"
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


class FetchLayout(Layout):
    """A Fetch task's state for :class:`hr.stepper.BatchStepper` (module docstring): the whole observation,
    float64 as MuJoCo gives it; the gripper site's position and velocity (metres per step, so a Markov model's
    imagined velocity is its delta: :meth:`velocity_dt` 1); real steps through the unwrapped environment;
    teleports written into MuJoCo's state (:func:`place_gripper`, velocities too)."""

    dtype = np.float64
    writes_velocity = True

    def __init__(self, width: int = 10):
        self.width = width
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
        return place_gripper(env, positions[:3], velocities)
