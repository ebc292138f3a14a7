"""Tasks: what the batched loop needs to know of a goal-conditioned robotics task, on any simulator.

A :class:`Task` says

- how to make its environment (:attr:`Task.make`, ``make(max_episode_steps=None) -> gymnasium.Env``, a
  dictionary observation of ``observation`` / ``achieved_goal`` / ``desired_goal``);
- the layout of its state (:attr:`Task.layout`, a :class:`hr.stepper.Layout`): the observation row the policy
  sees (``width`` values of ``dtype``), the positions the world model predicts and their velocities; the
  world model's and the policy's actions are :attr:`Task.actions` values (3, the end effector's displacement;
  PandaReachJoints' 7 joint values), of which :meth:`Task.env_action` makes the environment's action, and a
  dataset's columns are named by :attr:`Task.state_names` and :attr:`Task.action_names`;
- how to read the simulator's state and write it: a real step and a teleport (the layout's ``real_step`` and
  ``teleport``), and where the simulator allows it the whole state (:meth:`Task.read_state`,
  :meth:`Task.write_state`);
- its success criterion (:meth:`Task.success`: the achieved goal within ``threshold`` of the goal);
- a scripted controller (:attr:`Task.controller`, observation -> the environment's action).

:data:`TASK_NAMES` are the tasks' gymnasium ids: ``PandaReach-v3`` and ``PandaPush-v3`` (the panda-gym / PyBullet
adapter: :func:`hr.envs.make_env`, :data:`hr.stepper.REACH`, teleport by IK; PandaPush as section 9 runs it,
:func:`hr.push.make_push_env`, :class:`hr.contact.TaskLayout`: the end effector and the cube, the cube placed on
the table at a teleport, :mod:`hr.panda`), ``PandaReachJoints-v3`` (panda-gym's joint control, :mod:`hr.joints`:
the end effector and the 7 joint angles as positions, 7 actions, teleport writing the joints exactly),
``FetchReach-v4`` and ``FetchPush-v4`` (the
gymnasium-robotics / MuJoCo adapter, :mod:`hr.fetch`: teleport written into MuJoCo's state; FetchPush's state is
the gripper and the object, its success the object within 5 cm of the goal). :func:`task` resolves a name or a
Task; :func:`hr.sync.fast_rollout` and :class:`hr.stepper.BatchStepper` take any task (the record
holds the layout's positions; its summaries the ones that must reach the goal, :attr:`Task.goal_of`);
:func:`hr.hybrid_rollout`, :func:`hr.datasets.collect` and the cost model a reach task (:data:`ROLLOUT_TASKS`: the
goal is the end effector's, the first 3 positions); the training environment (:class:`hr.HybridVecEnv`) a reach task
of the end effector alone (PandaReach-v3, FetchReach-v4). A task can teleport (:attr:`Task.can_teleport`) where its
layout has a ``teleport``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .engine import CompiledPolicy
from .envs import ACTION_STEP, SUCCESS_THRESHOLD, make_env, scripted_reach
from .stepper import REACH, Layout


class ScriptedReach(CompiledPolicy):
    """A reach task's scripted controller as the batched loop's policy: straight to the goal, proportional (an
    action of 1 asks for ``step`` metres), clipped by the loop; in float64 (the goal too), no network.
    ``positions``: where the end effector's position is in the observation row; ``speed`` < 1: every action
    value clipped to +-speed as well (a slow controller, which far goals defeat within the horizon)."""

    def __init__(self, step: float, positions: slice = slice(0, 3), speed: float = 1.0):
        self.step, self.positions, self.speed = float(step), positions, float(speed)
        self.rest, self.act1, self.squash, self.grouped, self.algo, self.sb3 = None, None, False, None, "scripted", None

    def slowed(self, speed: float) -> "ScriptedReach":
        """The same controller with every action value at most ``speed``."""
        return ScriptedReach(self.step, self.positions, speed)

    def goal_bias(self, goal: np.ndarray) -> np.ndarray:
        return np.array(goal, np.float64)

    def mean(self, pv: np.ndarray, bias: np.ndarray) -> np.ndarray:
        out = (bias - pv[:, self.positions]) / self.step
        return out if self.speed >= 1.0 else np.clip(out, -self.speed, self.speed)

    def predict(self, obs: dict) -> np.ndarray:
        """The clipped action (3,) for one observation dictionary, as the batched loop computes it."""
        row = np.asarray(obs["observation"], np.float64)[None]
        return np.clip(self.mean(row, self.goal_bias(np.asarray(obs["desired_goal"])[None])), -1.0, 1.0)[0]


class ScriptedPush(CompiledPolicy):
    """A push task's scripted controller as the batched loop's policy: ``step(observation_row, goal) -> (3,)``
    applied row by row (:func:`hr.fetch.fetch_push_step`), in float64, no network."""

    def __init__(self, step: Callable[[np.ndarray, np.ndarray], np.ndarray]):
        self.step = step
        self.rest, self.act1, self.squash, self.grouped, self.algo, self.sb3 = None, None, False, None, "scripted", None

    def goal_bias(self, goal: np.ndarray) -> np.ndarray:
        return np.array(goal, np.float64)

    def mean(self, pv: np.ndarray, bias: np.ndarray) -> np.ndarray:
        return np.stack([self.step(row, g) for row, g in zip(pv, bias)])

    def predict(self, obs: dict) -> np.ndarray:
        """The clipped action (3,) for one observation dictionary, as the batched loop computes it."""
        return np.clip(self.step(obs["observation"], obs["desired_goal"]), -1.0, 1.0)


@dataclass(frozen=True)
class Task:
    """One goal-conditioned task on one simulator (module docstring)."""

    name: str  # the gymnasium id
    simulator: str  # "pybullet" or "mujoco"
    make: Callable[..., object]  # make(max_episode_steps=None) -> a gymnasium environment
    layout: Layout
    controller: Callable[[dict], np.ndarray]  # scripted: observation -> the environment's action
    policy: CompiledPolicy  # the same controller for the batched loop (``actions`` values)
    action_width: int = 3  # the environment's action
    actions: int = 3  # the policy's and the world model's action: the end effector's displacement, or (joints) 7 values
    threshold: float = SUCCESS_THRESHOLD  # m
    state: tuple[Callable, Callable] | None = None  # (read, write) of the simulator's whole state, where it has one
    goal_of: tuple[int, int] = (0, 3)  # the positions [start, stop) of the layout's that must reach the goal (push: 3, 6)
    blocked_gripper: bool = False  # the environment's 4th action moves a gripper its simulator holds shut (Fetch's)
    state_names: tuple[str, ...] = ("x", "y", "z")  # a dataset's columns of the positions (hr.datasets.columns)
    action_names: tuple[str, ...] = ("a_x", "a_y", "a_z")  # and of the action

    def env_action(self, action: np.ndarray) -> np.ndarray:
        """The environment's action for the policy's: the action itself where the environment takes as many values
        (PandaReach, PandaReachJoints: what the reference loops hand panda-gym), else float32 with the rest 0
        (Fetch's gripper)."""
        if self.action_width == self.actions:
            return action
        out = np.zeros(self.action_width, np.float32)
        out[:self.actions] = action
        return out

    def check_action(self, action: np.ndarray, what: str = "action") -> np.ndarray:
        """``action`` as float64 of the task's :attr:`actions` values, refused with one line otherwise."""
        a = np.asarray(action, dtype=np.float64)
        if a.size != self.actions:
            raise ValueError(f"{what}: {self.name} takes {self.actions} action values, got {a.size}")
        return a.reshape(self.actions)

    @property
    def position_count(self) -> int:
        """How many positions the world model predicts (3: the end effector; FetchPush 6: and the object)."""
        p = self.layout.positions
        return len(range(self.layout.width)[p]) if isinstance(p, slice) else len(p)

    @property
    def can_teleport(self) -> bool:
        """Whether teleport sync can place this task's state (its layout has a ``teleport``)."""
        return callable(getattr(self.layout, "teleport", None))

    def success(self, achieved: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Success for (..., 3) achieved goals against goals: distance below :attr:`threshold`, as the task's own
        ``is_success``."""
        return np.linalg.norm(np.asarray(achieved) - np.asarray(goal), axis=-1) < self.threshold

    def check_reach(self) -> "Task":
        """This task, refused with one line unless it is a reach task (the goal is the end effector's, the first 3
        positions: what :func:`hr.hybrid_rollout`, a dataset row and the cost model take)."""
        if self.goal_of != (0, 3):
            raise ValueError(f"task: needs a reach task (the goal the end effector's, positions 0-2); {self.name}'s goal "
                             f"is positions {self.goal_of[0]}-{self.goal_of[1] - 1}; allowed: {', '.join(ROLLOUT_TASKS)}")
        return self

    def read_state(self, env) -> dict:
        """The simulator's whole state of ``env`` (copies); refused where the adapter has none."""
        return self._state("read_state")[0](env)

    def write_state(self, env, state: dict) -> None:
        """Restore a :meth:`read_state` exactly."""
        self._state("write_state")[1](env, state)

    def _state(self, what: str) -> tuple[Callable, Callable]:
        if self.state is None:
            raise ValueError(f"task: {self.name} ({self.simulator}) has no {what} (the whole simulator state is "
                             "written on MuJoCo: FetchReach-v4, FetchPush-v4)")
        return self.state


def _panda_reach() -> Task:
    return Task("PandaReach-v3", "pybullet", make_env, REACH, scripted_reach, ScriptedReach(ACTION_STEP))


def _panda_push_step(row: np.ndarray, goal: np.ndarray) -> np.ndarray:
    from .push import scripted_push

    return scripted_push({"observation": row, "desired_goal": goal})


def _panda_push() -> Task:
    from . import contact
    from .push import make_push_env, scripted_push

    t = contact.task("push")
    return Task("PandaPush-v3", "pybullet", make_push_env, contact.TaskLayout(t, 18), scripted_push,
                ScriptedPush(_panda_push_step), goal_of=(3, 6))


def _panda_reach_joints() -> Task:
    from . import joints

    return Task(joints.ENV_ID, "pybullet", joints.make_joints_env, joints.JointLayout(), joints.scripted_joints,
                joints.ScriptedJoints(), action_width=joints.ARM_JOINTS, actions=joints.ARM_JOINTS,
                state_names=joints.STATE_NAMES, action_names=joints.ACTION_NAMES)


def _fetch_reach() -> Task:
    from . import fetch

    return Task(fetch.FETCH_REACH, "mujoco", fetch.make_fetch_env, fetch.FetchLayout(10), fetch.scripted_fetch_reach,
                ScriptedReach(0.05), action_width=4, state=(fetch.read_state, fetch.write_state), blocked_gripper=True)


def _fetch_push() -> Task:
    from . import fetch

    return Task(fetch.FETCH_PUSH, "mujoco", fetch.make_fetch_push_env, fetch.FetchLayout(fetch.PUSH_WIDTH),
                fetch.scripted_fetch_push, ScriptedPush(fetch.fetch_push_step), action_width=4,
                state=(fetch.read_state, fetch.write_state), goal_of=(3, 6), blocked_gripper=True)


_MAKERS: dict[str, Callable[[], Task]] = {"PandaReach-v3": _panda_reach, "PandaPush-v3": _panda_push,
                                          "PandaReachJoints-v3": _panda_reach_joints,
                                          "FetchReach-v4": _fetch_reach, "FetchPush-v4": _fetch_push}
TASK_NAMES = tuple(_MAKERS)
ROLLOUT_TASKS = ("PandaReach-v3", "PandaReachJoints-v3", "FetchReach-v4")  # the reach tasks: the goal the end effector's
_BUILT: dict[str, Task] = {}  # each task built on first use (the MuJoCo adapter loads mujoco)


def task(name: str | Task) -> Task:
    """The task of that name (:data:`TASK_NAMES`), or a :class:`Task` as it is; an unknown name is refused with
    one line."""
    if isinstance(name, Task):
        return name
    if not isinstance(name, str) or name not in _MAKERS:
        raise ValueError(f"task: unknown {name!r}; allowed: {', '.join(TASK_NAMES)}")
    if name not in _BUILT:
        _BUILT[name] = _MAKERS[name]()
    return _BUILT[name]


def reach_task(name):
    """The reach task ``name`` names (None: None, PandaReach through :func:`hr.make_env`), refused with one line
    where it is not one (:meth:`Task.check_reach`)."""
    return None if name is None else task(name).check_reach()
