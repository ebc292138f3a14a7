"""Hybrid rollout as a training environment (beyond the paper; report section 8).

To the learner, :class:`HybridReach` is PandaReach-v3: the same spaces, sparse reward, termination on
success and time limit. Underneath it runs the paper's schedule: step t of an episode is a simulator step
when t mod N == 0, otherwise the world model predicts, with the project's synthetic-observation semantics
(position and achieved goal replaced by the imagined position, goal unchanged; the velocity is the last
real one, or the imagined finite-difference velocity for a Markov model, as :func:`hr.sync.fast_rollout`).
At a simulator step PyBullet executes the action from its own state (reset sync) and its observation
becomes the learner's. Reward, termination and ``info["is_success"]`` come from the state the learner
observes, as the paper's metrics; ``info["simulator_is_success"]`` is the simulator's own state's, and
``info["is_real"]`` says whether the step was a simulator step.

:class:`HybridVecEnv` is the same for B members advanced together (an SB3 ``VecEnv``): one batched world-
model call for the imagined members, PyBullet stepped directly for the real ones (``hr.engine``'s fast
path). Both share :class:`_Members`, on the one batched step of :class:`hr.stepper.BatchStepper`.

Without a world model (``model=None``) every step is a simulator step: the warm-up. The model is replaced
while training (:class:`ModelRefresh`); :class:`RealReplay` keeps the real transitions only (the imagined
ones never train the model), every tenth held out for the R² that is logged.
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
import pandas as pd
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from .datasets import ACTION, DELTA, STATE, VELOCITY
from .engine import CompiledWorldModel
from .envs import SUCCESS_THRESHOLD, make_env
from .guards import check_finite, positive_int
from .stepper import REACH, BatchStepper, Layout  # noqa: F401  (REACH: the default layout's name)

F32 = np.float32


class RealReplay:
    """The real transitions of a training run (simulator state before, action, state after); every
    ``holdout``-th is held out for validation. ``capacity``: the newest this many are kept for training."""

    def __init__(self, capacity: int = 50_000, holdout: int = 10):
        self.capacity, self.holdout = positive_int("capacity", capacity), positive_int("holdout", holdout, minimum=2)
        self.rows: list[np.ndarray] = []
        self.held: list[np.ndarray] = []
        self.count = 0

    def add(self, before: np.ndarray, action: np.ndarray, after: np.ndarray) -> None:
        row = np.concatenate([before[:3], before[3:6], action, after[:3] - before[:3]]).astype(np.float64)
        self.count += 1
        if self.count % self.holdout == 0:
            self.held.append(row)
        else:
            self.rows.append(row)
            if len(self.rows) > self.capacity:
                del self.rows[: len(self.rows) - self.capacity]

    @staticmethod
    def _frame(rows: list[np.ndarray]) -> pd.DataFrame:
        df = pd.DataFrame(np.asarray(rows).reshape(-1, 12), columns=STATE + VELOCITY + ACTION + DELTA)
        df.insert(0, "episode", np.arange(len(df)) // 50)  # chunks of 50, for world_model.fit's split
        return df

    def train_frame(self) -> pd.DataFrame:
        return self._frame(self.rows)

    def held_frame(self) -> pd.DataFrame:
        return self._frame(self.held)


class _Members:
    """B PandaReach members under the hybrid schedule, each starting its episodes when it ends the last (the
    step logic of both environments: :class:`hr.stepper.BatchStepper`, with the replay as its real-step hook)."""

    def __init__(self, batch: int, sync_interval: int, max_episode_steps: int = 50,
                 model: CompiledWorldModel | None = None, replay: RealReplay | None = None, layout: Layout | None = None,
                 task=None):
        from .tasks import reach_task

        self.batch = positive_int("batch", batch)
        self.n = positive_int("sync_interval", sync_interval)
        self.horizon = positive_int("max_episode_steps", max_episode_steps)
        self.task = reach_task(task)
        if self.task is not None and (self.task.actions != 3 or self.task.position_count != 3):
            raise ValueError(f"task: the training environment takes a reach task of the end effector alone (3 positions, "
                             f"3 action values: PandaReach-v3, FetchReach-v4); {self.task.name} has "
                             f"{self.task.position_count} positions and {self.task.actions} action values")
        make = make_env if self.task is None else self.task.make
        self.envs = [make(self.horizon) for _ in range(self.batch)]
        layout = layout if layout is not None else REACH if self.task is None else self.task.layout
        self.replay = replay if replay is not None else RealReplay()
        p, v = layout.positions, layout.velocities
        if (p, v) == (slice(0, 3), slice(3, 6)):  # PandaReach's row: position and velocity first, as the replay keeps them
            def on_real(_b, before, action, after):
                self.replay.add(before, action, after)
        else:
            def on_real(_b, before, action, after):
                self.replay.add(np.concatenate([before[p], before[v]]), action, np.concatenate([after[p], after[v]]))
        self.stepper = BatchStepper(self.envs, [model] if model is not None else [], self.n, layout=layout,
                                    on_real=on_real)
        self.positions = p
        self.pv, self.sim_pv = self.stepper.pv, self.stepper.sim_pv  # what the learner and the simulator observe
        self.goal = np.zeros((self.batch, 3), F32)

    @property
    def model(self) -> CompiledWorldModel | None:
        return self.stepper.models[0] if self.stepper.models else None

    @model.setter
    def model(self, model: CompiledWorldModel | None) -> None:
        self.stepper.set_models([model] if model is not None else [])

    @property
    def t(self) -> np.ndarray:
        """Each member's step in its episode (the stepper's count since the member's start)."""
        return self.stepper.age if not self.stepper.aligned else np.full(self.batch, self.stepper.t)

    @property
    def dt(self) -> float:
        return self.stepper.dt

    @property
    def state(self) -> np.ndarray:
        return self.stepper.state  # the observed positions, accumulated in float64

    @property
    def simulator_steps(self) -> int:
        return self.stepper.simulator_steps

    @property
    def imagined_steps(self) -> int:
        return self.stepper.imagined_steps

    @property
    def simulator_cpu_s(self) -> float:
        """The CPU seconds the members' simulator steps took so far (the stepping thread's clock)."""
        return self.stepper.simulator_cpu_s

    def reset(self, b: int, seed: int | None = None) -> None:
        obs, _ = self.envs[b].reset(seed=seed)
        self.stepper.start(obs["observation"][None], [b])
        self.goal[b] = obs["desired_goal"]

    @property
    def action_space(self):
        """The learner's action space: the environment's, or a 3-value end-effector one where the task's environment
        takes more (Fetch's gripper, held at 0)."""
        space = self.envs[0].action_space
        if space.shape == (3,):
            return space
        return gym.spaces.Box(-1.0, 1.0, (3,), np.float32)

    def observation(self, b: int) -> dict[str, np.ndarray]:
        return {"observation": self.pv[b].copy(), "achieved_goal": self.pv[b, self.positions].copy(),
                "desired_goal": self.goal[b].copy()}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, ...]:
        """Advance every member one step; returns reward, terminated, truncated, real, success (observed)
        and simulator success, each (B,)."""
        actions = np.clip(np.asarray(actions, F32).reshape(self.batch, 3), -1.0, 1.0)
        check_finite("action", actions)
        real, _ = self.stepper.step(actions)
        if not real.all():
            check_finite("world-model state", self.stepper.state[~real])
        real = real.copy()
        success = np.linalg.norm(self.pv[:, self.positions] - self.goal, axis=1) < SUCCESS_THRESHOLD
        sim_success = np.linalg.norm(self.sim_pv[:, self.positions] - self.goal, axis=1) < SUCCESS_THRESHOLD
        reward = -(~success).astype(F32)  # PandaReach's sparse reward, on the observed state
        return reward, success.copy(), self.t >= self.horizon, real, success, sim_success


class HybridReach(gym.Env):
    """PandaReach-v3 (or ``task``'s environment, a reach task) to the learner, the hybrid schedule underneath
    (module docstring)."""

    metadata = {"render_modes": []}
    render_mode = None

    def __init__(self, sync_interval: int = 1, model=None, max_episode_steps: int = 50,
                 replay: RealReplay | None = None, task=None):
        self.members = _Members(1, sync_interval, max_episode_steps, _compiled(model), replay, task=task)
        self.observation_space = self.members.envs[0].observation_space
        self.action_space = self.members.action_space

    def set_model(self, model) -> None:
        self.members.model = _compiled(model)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed, options=options)
        self.members.reset(0, seed)
        return self.members.observation(0), {}

    def step(self, action):
        reward, terminated, truncated, real, success, sim_success = self.members.step(action)
        info = {"is_real": bool(real[0]), "is_success": bool(success[0]), "simulator_is_success": bool(sim_success[0])}
        return self.members.observation(0), float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def close(self) -> None:
        for e in self.members.envs:
            e.close()


class HybridVecEnv(VecEnv):
    """B :class:`HybridReach` members advanced together on the compiled path (an SB3 ``VecEnv``); ``task``: None,
    PandaReach-v3, else a reach task (:data:`hr.tasks.ROLLOUT_TASKS`: FetchReach-v4 on MuJoCo, whose learner acts
    with 3 values); ``layout``: the stepper's (the task's; :class:`hr.stepper.SlowedLayout` to price a dearer
    simulator)."""

    def __init__(self, batch: int, sync_interval: int = 1, model=None, max_episode_steps: int = 50,
                 replay: RealReplay | None = None, layout: Layout | None = None, task=None):
        self.members = _Members(batch, sync_interval, max_episode_steps, _compiled(model), replay, layout, task)
        env = self.members.envs[0]
        super().__init__(batch, env.observation_space, self.members.action_space)
        self._actions: np.ndarray | None = None
        self.finished: list[dict[str, bool]] = []  # (observed, simulator) success of every finished episode

    def set_model(self, model) -> None:
        self.members.model = _compiled(model)

    def _stack(self) -> dict[str, np.ndarray]:
        m = self.members
        return {"observation": m.pv.copy(), "achieved_goal": m.pv[:, m.positions].copy(), "desired_goal": m.goal.copy()}

    def reset(self):
        for b in range(self.num_envs):
            self.members.reset(b, self._seeds[b] if self._seeds else None)
        self._reset_seeds()
        return self._stack()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        reward, terminated, truncated, real, success, sim_success = self.members.step(self._actions)
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{"is_real": bool(real[b]), "is_success": bool(success[b]),
                                        "simulator_is_success": bool(sim_success[b])} for b in range(self.num_envs)]
        for b in np.flatnonzero(done):
            infos[b]["terminal_observation"] = self.members.observation(b)
            infos[b]["TimeLimit.truncated"] = bool(truncated[b] and not terminated[b])
            self.finished.append({"success": bool(success[b]), "simulator_success": bool(sim_success[b])})
            self.members.reset(int(b))
        return self._stack(), reward, done, infos

    def close(self) -> None:
        for e in self.members.envs:
            e.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.members.envs[i], attr_name) for i in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for i in self._indices(indices):
            setattr(self.members.envs[i], attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        return [getattr(self.members.envs[i], method_name)(*args, **kwargs) for i in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [isinstance(self.members.envs[i], wrapper_class) for i in self._indices(indices)]

    def _indices(self, indices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        return [indices] if isinstance(indices, int) else list(indices)


def _compiled(model) -> CompiledWorldModel | None:
    if model is None or isinstance(model, CompiledWorldModel):
        return model
    return CompiledWorldModel(model)
