"""PandaReach under joint control (``PandaReachJoints-v3``): the higher-dimensional task of report section 10.

panda-gym's ``control_type="joints"``: the action is 7 values, each joint's target moved by 0.05 rad per unit
(:data:`JOINT_STEP`) from its current angle, and PyBullet's position control drives the arm there. panda-gym's own
observation holds only the end effector's position and velocity, so :class:`JointObservation` appends the 7 arm
joints' angles and velocities, read from PyBullet through panda-gym's robot: the observation is 20 values,
float32 as panda-gym gives its own (:data:`WIDTH`): end-effector position (0-2) and velocity (3-5), joint angles
(6-12, rad) and joint velocities (13-19, rad/s).

The state the world model predicts is the end effector and the joints, 10 positions (:data:`POSITIONS`), their
velocities :data:`VELOCITIES`; the world model's and the policy's action is the 7 joint values. The goal is the end
effector's (the first 3 positions), success within 5 cm as PandaReach's.

:class:`JointLayout` is the task's state for :class:`hr.stepper.BatchStepper`:

- a **real step** is panda-gym's own calls (``robot.set_action``, ``sim.step``, ``robot.get_obs``) and the joints
  read back: the observation ``env.step`` gives, bit for bit;
- a **teleport** writes the 7 imagined joint angles and velocities into PyBullet exactly
  (:func:`hr.panda.set_arm_state`, no IK: the model predicts the joints themselves). The end effector then lands
  where those angles put it, which need not be where the model imagined the end effector: ``arm_error_m`` records
  that distance, the model's disagreement with its own kinematics.

:class:`ScriptedJoints` is the scripted controller: the joint angles that put the end effector at the goal (IK from
the neutral pose, once per goal: :func:`hr.panda.joint_targets`, solved on a kinematics environment of its own), and
joint-space proportional control toward them, clipped.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from .engine import F32, CompiledPolicy
from .envs import make_panda_env
from .panda import joint_targets, set_arm_state
from .stepper import Layout

ENV_ID = "PandaReachJoints-v3"
ARM_JOINTS = 7
JOINT_STEP = 0.05  # rad per unit action (panda-gym's joint control)
WIDTH = 6 + 2 * ARM_JOINTS  # the observation: end effector position and velocity, joint angles and velocities
POSITIONS = (0, 1, 2, *range(6, 6 + ARM_JOINTS))  # the end effector and the joint angles
VELOCITIES = (3, 4, 5, *range(6 + ARM_JOINTS, WIDTH))
STATE_NAMES = ("x", "y", "z", *(f"q{j}" for j in range(1, ARM_JOINTS + 1)))  # a dataset's position columns
ACTION_NAMES = tuple(f"a_q{j}" for j in range(1, ARM_JOINTS + 1))


def arm_state(robot) -> np.ndarray:
    """The 7 arm joints' angles then velocities (14,), float64, read from PyBullet through panda-gym's robot."""
    return np.array([robot.get_joint_angle(j) for j in range(ARM_JOINTS)] +
                    [robot.get_joint_velocity(j) for j in range(ARM_JOINTS)], dtype=np.float64)


def with_joints(row: np.ndarray, robot) -> np.ndarray:
    """The task's observation (:data:`WIDTH`,) float32: panda-gym's own observation ``row`` and the arm's joints."""
    return np.concatenate([np.asarray(row, F32), arm_state(robot).astype(F32)])


class JointObservation(gym.ObservationWrapper):
    """panda-gym's joint-control PandaReach with the arm's joint angles and velocities appended to its
    observation (module docstring)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        spaces = dict(env.observation_space.spaces)
        spaces["observation"] = gym.spaces.Box(-10.0, 10.0, shape=(WIDTH,), dtype=np.float32)
        self.observation_space = gym.spaces.Dict(spaces)

    def observation(self, observation: dict) -> dict:
        out = dict(observation)
        out["observation"] = with_joints(observation["observation"], self.env.unwrapped.robot)
        return out


def make_joints_env(max_episode_steps: int | None = None) -> gym.Env:
    """PandaReachJoints-v3 with the joints in its observation (:class:`JointObservation`), reproducible resets,
    non-finite actions and states refused, rendering off, optionally with another time limit."""
    return make_panda_env(ENV_ID, max_episode_steps, JointObservation)


class JointLayout(Layout):
    """PandaReachJoints' state for the stepper (module docstring): 20 float32 values, the end effector and the
    joints as positions, velocities per second (panda-gym's step, :meth:`velocity_dt`); teleports write the joints."""

    width, positions, velocities, dtype = WIDTH, POSITIONS, VELOCITIES, F32
    writes_velocity = True

    def real_step(self, _env, robot, sim, action: np.ndarray) -> np.ndarray:
        robot.set_action(action)
        sim.step()
        return with_joints(robot.get_obs().astype(F32), robot)

    def teleport(self, _env, robot, _sim, positions: np.ndarray, velocities: np.ndarray | None = None) -> dict:
        imagined = np.asarray(positions, np.float64)
        set_arm_state(robot, _sim, imagined[3:], None if velocities is None else np.asarray(velocities, np.float64)[3:])
        return {"arm_error_m": float(np.linalg.norm(robot.get_ee_position() - imagined[:3]))}


class ScriptedJoints(CompiledPolicy):
    """PandaReachJoints' scripted controller as the batched loop's policy (module docstring): an action of 1 asks
    for :data:`JOINT_STEP` rad; ``speed`` < 1: every action value clipped to +-speed as well (a slow controller).
    The joint targets (IK) are solved once per goal on a kinematics environment of the controller's own."""

    def __init__(self, speed: float = 1.0):
        self.step, self.speed, self.positions = JOINT_STEP, float(speed), slice(6, 6 + ARM_JOINTS)
        self.rest, self.act1, self.squash, self.grouped, self.algo, self.sb3 = None, None, False, None, "scripted", None
        self._solver: gym.Env | None = None
        self._targets: dict[bytes, np.ndarray] = {}

    def slowed(self, speed: float) -> "ScriptedJoints":
        """The same controller with every action value at most ``speed``."""
        return ScriptedJoints(speed)

    def targets(self, goal: np.ndarray) -> np.ndarray:
        """The joint angles (7,) float64 that put the end effector at ``goal`` (3,)."""
        g = np.asarray(goal, np.float64).reshape(3)
        key = g.tobytes()
        if key not in self._targets:
            if self._solver is None:
                self._solver = make_joints_env()
                self._solver.reset(seed=0)
            u = self._solver.unwrapped
            self._targets[key] = joint_targets(u.robot, u.sim, g)
        return self._targets[key]

    def goal_bias(self, goal: np.ndarray) -> np.ndarray:
        return np.stack([self.targets(g) for g in np.asarray(goal).reshape(-1, 3)])

    def mean(self, pv: np.ndarray, bias: np.ndarray) -> np.ndarray:
        out = (bias - pv[:, self.positions]) / self.step
        return out if self.speed >= 1.0 else np.clip(out, -self.speed, self.speed)

    def predict(self, obs: dict) -> np.ndarray:
        """The clipped action (7,) for one observation dictionary, float32 as the batched loop computes it and hands
        it to panda-gym."""
        row = np.asarray(obs["observation"], np.float64)[None]
        return np.clip(self.mean(row, self.goal_bias(np.asarray(obs["desired_goal"]))), -1.0, 1.0)[0].astype(F32)

    __call__ = predict  # the environment's action for one observation (``env.step``'s)


def scripted_joints(obs: dict) -> np.ndarray:
    """PandaReachJoints' scripted controller at full speed for ``env.step`` (:class:`ScriptedJoints`)."""
    return _SCRIPTED(obs)


_SCRIPTED = ScriptedJoints()

