"""Policy-aligned transition datasets (paper, "Policy-Aligned Dataset Generation", eq. 7).

Each row is one executed transition ``(x, y, z, a_x, a_y, a_z, dx, dy, dz)``: the end-effector position,
the action the environment executed (clipped to [-1, 1]; for GRPO only the selected candidate) and the
resulting change of position. Rows with NaN or infinite values are rejected at collection with a count in
the manifest, and :func:`check_transitions` refuses them before any training.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import pandas as pd

from . import guards
from .envs import make_env

STATE = ["x", "y", "z"]
ACTION = ["a_x", "a_y", "a_z"]
DELTA = ["dx", "dy", "dz"]
COLUMNS = STATE + ACTION + DELTA  # the paper's transition tuple, eq. 7
VELOCITY = ["vx", "vy", "vz"]  # the observation's end-effector velocity at the state (for the Markov variant)
FEATURES = STATE + ACTION  # the paper's world-model inputs, eq. 8
INPUTS = {"position": FEATURES, "position_velocity": STATE + VELOCITY + ACTION}  # a dataset's columns, by inputs
HISTORY = 4  # a window input's length, steps (the GRU world model's inputs, hr.world_model; section 9)


def as_index(ix: slice | tuple) -> slice | list:
    """A layout's positions or velocities as an index of one observation row (a tuple as a list of columns)."""
    return list(ix) if isinstance(ix, tuple) else ix


@dataclass(frozen=True)
class Columns:
    """A task's dataset columns: its positions (``state``), the action, the positions' change (``delta``) and their
    velocities at the state (PandaReach's and every end-effector task's are :data:`STATE`, :data:`ACTION`,
    :data:`DELTA` and :data:`VELOCITY`; PandaReachJoints' add the 7 joints, ``q1`` .. ``q7``, and its action is
    the joints' ``a_q1`` .. ``a_q7``)."""

    state: list[str]
    action: list[str]
    delta: list[str]
    velocity: list[str]

    @property
    def inputs(self) -> dict[str, list[str]]:
        """A world model's input columns, by ``inputs`` (as :data:`INPUTS`)."""
        return {"position": self.state + self.action, "position_velocity": self.state + self.velocity + self.action}

    @property
    def all(self) -> list[str]:
        return self.state + self.action + self.delta + self.velocity


def columns(task=None) -> Columns:
    """The dataset columns of ``task`` (None: PandaReach's, eq. 7's)."""
    if task is None:
        return Columns(STATE, ACTION, DELTA, VELOCITY)
    names = list(task.state_names)
    return Columns(names, list(task.action_names), [f"d{n}" for n in names], [f"v{n}" for n in names])


def collect(policy: Callable[[dict], np.ndarray], episodes: int, max_steps: int, seed: int,
            stop_on_success: bool, task=None) -> pd.DataFrame:
    """Roll out ``policy`` and return its transitions. A non-finite action or state stops the collection
    with a one-line :class:`hr.guards.NonFiniteError` naming the step (nothing non-finite is ever kept
    or silently dropped).

    With ``stop_on_success`` an episode ends when the goal is reached (panda-gym's termination);
    otherwise it runs ``max_steps`` steps, the arm holding or leaving the goal as the policy decides.
    ``task``: None, PandaReach-v3 (:func:`hr.make_env`); else a reach task, an :class:`hr.tasks.Task` (``hr.tasks.
    task(name)`` for a name of :data:`hr.tasks.ROLLOUT_TASKS`), whose environment, layout (the positions and their
    velocities in its observation), action (:meth:`hr.tasks.Task.env_action`) and columns (:func:`columns`) the
    collection then uses.
    """
    import torch

    episodes = guards.positive_int("episodes", episodes)
    max_steps = guards.positive_int("max_steps", max_steps)
    seed = guards.positive_int("seed", seed, minimum=0)
    t = None if task is None else _checked_task(task)
    torch.manual_seed(seed)  # GRPO's grouped selection draws from torch's generator
    env = make_env(max_steps) if t is None else t.make(max_steps)
    ix_p, ix_v = (slice(0, 3), slice(3, 6)) if t is None else (as_index(t.layout.positions), as_index(t.layout.velocities))
    cols = columns(t)
    rows, meta = [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        for t_ in range(max_steps):
            a = policy(obs)
            action = np.clip(np.asarray(a, dtype=np.float64).reshape(3) if t is None else t.check_action(a, "policy"),
                             -1.0, 1.0)
            x = np.asarray(obs["observation"][ix_p], dtype=np.float64)
            v = np.asarray(obs["observation"][ix_v], dtype=np.float64)
            obs, _, terminated, truncated, _ = env.step(action if t is None else t.env_action(action))
            rows.append(np.concatenate([x, action, np.asarray(obs["observation"][ix_p], dtype=np.float64) - x, v]))
            meta.append((i, t_))
            if truncated or (terminated and stop_on_success):
                break
    df = pd.DataFrame(np.asarray(rows), columns=cols.all)
    ep = np.asarray(meta)
    df.insert(0, "episode", ep[:, 0])
    df.insert(1, "step", ep[:, 1])
    return check_transitions(df, cols.all)


def _checked_task(task):
    if not callable(getattr(task, "check_reach", None)):
        raise ValueError(f"task: needs an hr.tasks.Task (hr.tasks.task(name)) or None, got {task!r}")
    return task.check_reach()


def check_transitions(df: pd.DataFrame, columns: list[str] | None = None) -> pd.DataFrame:
    """The dataset if it has ``columns`` (default: eq. 7's) with only finite values; else a one-line ValueError."""
    columns = columns or COLUMNS
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ValueError(f"dataset: missing columns {', '.join(missing)}; need {', '.join(columns)}")
    bad = int((~np.isfinite(df[columns].to_numpy(dtype=float)).all(axis=1)).sum())
    if bad:
        raise ValueError(f"dataset: {bad} of {len(df)} rows have NaN or infinite values; rejected "
                         "(rebuild the dataset or drop them explicitly)")
    if len(df) == 0:
        raise ValueError("dataset: no transitions")
    return df
