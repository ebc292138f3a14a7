"""World models that see the object, and hybrid rollout on contact (beyond the paper; report section 9).

Two tasks share everything here: ``reach`` (PandaReach-v3, no contact: the state is the end effector) and
``push`` (PandaPush-v3: the state is the end effector and the cube). Each has a scripted controller
(:func:`scripted_reach`, :func:`hr.push.scripted_push`) that reads observations only.

Three world-model families predict the change of every position of the state (:data:`FAMILIES`), each
the one world model, :class:`hr.world_model.WorldModel`, of the state's width (:data:`FAMILY_INPUTS`):

- ``mlp``: the paper's MLP on positions and action (inputs ``"position"``);
- ``markov``: the MLP on positions, velocities and action (section 5's Markov variant, ``"position_velocity"``);
- ``gru``: a GRU over the last :data:`HISTORY` steps of positions and actions, no velocities (the paper's
  future-work proposal, ``"window"``).

Inputs and outputs are normalized by the training set (the cube's deltas are mostly zero; normalizing the
outputs weighs the arm and the cube alike), fit by the one fit loop (:func:`hr.world_model.fit`). Each
model runs two ways: :func:`one_at_a_time`, one batch-1 torch call per rollout per imagined step (the
paper-faithful path), and :class:`hr.engine.CompiledWorldModel`, numpy, the batch at once (the fast path;
the GRU too). :func:`rollout` is the hybrid rollout of both tasks, on the one
batched step (:class:`hr.stepper.BatchStepper`; the task's state: :class:`TaskLayout`): step t is a
simulator step when t mod N == 0; ``reset`` sync (the simulator continues from its own state) or
``teleport`` (the arm placed at the imagined end effector by IK and the cube at the imagined cube, then
the real step).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np
import pandas as pd

from . import guards
from .datasets import HISTORY
from .envs import SUCCESS_THRESHOLD, make_env
from .push import STEP, make_push_env, scripted_push
from .stepper import SYNC_MODES, BatchStepper, Layout, check_mode, place  # noqa: F401  (SYNC_MODES: hr.contact's name)

if TYPE_CHECKING:  # hr.world_model loads torch, which the report's notebooks do not need to read this module
    from .world_model import WorldModel

FAMILY_INPUTS = {"mlp": "position", "markov": "position_velocity", "gru": "window"}  # family -> WorldModel inputs
FAMILIES = tuple(FAMILY_INPUTS)
CONTACT_SPEED = 1e-3  # a cube that moves more than this per step (m) is in contact


def scripted_reach(obs: dict) -> np.ndarray:
    """PandaReach's scripted controller: straight to the goal, proportional, clipped."""
    o = np.asarray(obs["observation"], dtype=np.float64)
    return np.clip((np.asarray(obs["desired_goal"], dtype=np.float64) - o[:3]) / STEP, -1.0, 1.0).astype(np.float32)


@dataclass(frozen=True)
class Task:
    name: str
    make: Callable[[int], object]
    positions: tuple[int, ...]  # indices of the state's positions in the observation
    velocities: tuple[int, ...]
    controller: Callable[[dict], np.ndarray]
    goal_of: tuple[int, ...]  # the positions (indices into the state) that must reach the goal
    # an environment may serve episode after episode: a reset of a used one gives, step for step, what a fresh
    # one gives (PandaReach: tested bit for bit; PandaPush: not so, PyBullet carries contact state over)
    reusable: bool = False

    @property
    def width(self) -> int:
        return len(self.positions)

    def environments(self, count: int, horizon: int) -> list:
        """``count`` environments for episodes of ``horizon`` steps: fresh ones, or (a reusable task) this
        process's kept ones, made once (an environment costs about 80 ms to make, mostly loading the arm);
        give them back with :meth:`release`."""
        if not self.reusable:
            return [self.make(horizon) for _ in range(count)]
        kept = _KEPT.setdefault((self.name, int(horizon)), [])
        while len(kept) < count:
            kept.append(self.make(horizon))
        return kept[:count]

    def release(self, envs: Sequence) -> None:
        if not self.reusable:
            for e in envs:
                e.close()


_KEPT: dict[tuple[str, int], list] = {}  # a reusable task's environments, by (task, horizon)


TASKS = {
    "reach": Task("reach", make_env, (0, 1, 2), (3, 4, 5), scripted_reach, (0, 1, 2), reusable=True),
    "push": Task("push", make_push_env, (0, 1, 2, 6, 7, 8), (3, 4, 5, 12, 13, 14), scripted_push, (3, 4, 5)),
}


def task(name: str) -> Task:
    if name not in TASKS:
        raise ValueError(f"task: unknown {name!r}; allowed: {', '.join(TASKS)}")
    return TASKS[name]


# --- data ---------------------------------------------------------------------------------------------


@dataclass
class Episodes:
    """Recorded episodes: positions and velocities (E, T + 1, P), actions (E, T, 3)."""

    positions: np.ndarray
    velocities: np.ndarray
    actions: np.ndarray

    def subset(self, idx) -> "Episodes":
        return Episodes(self.positions[idx], self.velocities[idx], self.actions[idx])

    @property
    def deltas(self) -> np.ndarray:
        return np.diff(self.positions, axis=1)


def collect(t: Task, episodes: int, steps: int, seed: int, noise: float) -> Episodes:
    """Episodes of the task's controller with Gaussian action noise of std ``noise`` (coverage), each
    ``steps`` long (termination on success ignored), each in a fresh environment where the task needs one
    (:meth:`Task.environments`; PandaPush: PyBullet's contact state would carry over, :func:`hr.push.make_push_env`)."""
    episodes, steps = guards.positive_int("episodes", episodes), guards.positive_int("steps", steps)
    noise = guards.finite_float("noise", noise, low=0.0)
    rng = np.random.default_rng(seed)
    pos = np.empty((episodes, steps + 1, t.width))
    vel = np.empty_like(pos)
    act = np.empty((episodes, steps, 3))
    for e in range(episodes):
        env = t.environments(1, steps)[0]
        obs, _ = env.reset(seed=seed + e)
        for s in range(steps + 1):
            o = np.asarray(obs["observation"], dtype=np.float64)
            pos[e, s], vel[e, s] = o[list(t.positions)], o[list(t.velocities)]
            if s == steps:
                break
            a = np.clip(t.controller(obs) + noise * rng.standard_normal(3), -1.0, 1.0)
            act[e, s] = a
            obs, *_ = env.step(a.astype(np.float32))
        t.release([env])
    return Episodes(pos, vel, act)


def windows(positions: np.ndarray, actions: np.ndarray, k: int = HISTORY) -> np.ndarray:
    """For every step t of every episode, the last ``k`` (positions, action) pairs ending at t, (E, T, k,
    P + 3); before the episode's start the first position is repeated with a zero action."""
    e, t_max, p = actions.shape[0], actions.shape[1], positions.shape[2]
    steps = np.concatenate([positions[:, :t_max], actions], axis=2)  # (E, T, P + 3)
    pad = np.concatenate([np.repeat(positions[:, :1], k - 1, axis=1), np.zeros((e, k - 1, 3))], axis=2)
    padded = np.concatenate([pad, steps], axis=1)
    return np.stack([padded[:, i:i + t_max] for i in range(k)], axis=2).reshape(e, t_max, k, p + 3)


def inputs(family: str, data: Episodes) -> np.ndarray:
    """Model inputs for every transition, flattened: (E * T, features) or, for the GRU, (E * T, k, P + 3)."""
    t_max = data.actions.shape[1]
    pos, vel, act = data.positions[:, :t_max], data.velocities[:, :t_max], data.actions
    if family == "mlp":
        x = np.concatenate([pos, act], axis=2)
    elif family == "markov":
        x = np.concatenate([pos, vel, act], axis=2)
    elif family == "gru":
        w = windows(data.positions, act)
        return w.reshape(-1, *w.shape[2:])
    else:
        raise ValueError(f"family: unknown {family!r}; allowed: {', '.join(FAMILIES)}")
    return x.reshape(-1, x.shape[2])


# --- models -------------------------------------------------------------------------------------------

def fit(family: str, data: Episodes, hidden: int, epochs: int, batch_size: int, learning_rate: float,
        seed: int) -> WorldModel:
    """Train one family on every transition of ``data``: the one world model and fit loop
    (:func:`hr.world_model.fit`), two hidden layers of ``hidden`` (the GRU: one), inputs and outputs
    normalized, nothing held out."""
    from . import world_model

    x = inputs(family, data)  # refuses an unknown family
    width = data.positions.shape[2]
    transitions = world_model.Transitions(x.astype(np.float32), data.deltas.reshape(-1, width).astype(np.float32),
                                          np.repeat(np.arange(len(data.actions)), data.actions.shape[1]))
    model, _ = world_model.fit(transitions, hidden=(hidden,) if family == "gru" else (hidden, hidden), epochs=epochs,
                               batch_size=batch_size, learning_rate=learning_rate, validation_fraction=None, seed=seed,
                               inputs=FAMILY_INPUTS[family], normalize_outputs=True)
    return model


def one_at_a_time(model: WorldModel) -> Callable[[np.ndarray], np.ndarray]:
    """The paper-faithful way to call a model in a rollout: one batch-1 torch call per rollout."""
    return lambda x: np.concatenate([model.predict(x[b:b + 1]) for b in range(len(x))])


# --- validation -----------------------------------------------------------------------------------------


def one_step(t: Task, family: str, step: Callable, data: Episodes) -> dict:
    """One-step R² per axis of the arm and (push) the cube on ``data``, the share of transitions in contact
    (the cube moving faster than :data:`CONTACT_SPEED`) and the cube's squared error (mm², summed over its
    axes) in and out of contact."""
    from .metrics import r2_per_axis

    y = data.deltas.reshape(-1, t.width)
    pred = np.asarray(step(inputs(family, data)), np.float64)
    r2 = r2_per_axis(y, pred)
    out = {"task": t.name, "model": family, "transitions": int(len(y)),
           **{f"arm_r2_{a}": float(v) for a, v in zip("xyz", r2[:3])}}
    if t.width > 3:
        moving = np.linalg.norm(y[:, 3:], axis=1) > CONTACT_SPEED
        err = ((pred[:, 3:] - y[:, 3:]) ** 2).sum(axis=1)
        out.update({**{f"object_r2_{a}": float(v) for a, v in zip("xyz", r2[3:])},
                    "contact_share": float(moving.mean()),
                    "object_mse_mm2_in_contact": 1e6 * float(err[moving].mean()) if moving.any() else np.nan,
                    "object_mse_mm2_free": 1e6 * float(err[~moving].mean()) if (~moving).any() else np.nan})
    return out


def open_loop(family: str, step: Callable, data: Episodes, horizon: int, dt: float) -> np.ndarray:
    """Imagined positions from each episode's first state under its recorded actions, (E, horizon + 1, P);
    the Markov model starts from the real velocity and is then fed its own finite-difference velocity
    (delta / ``dt``, the simulator's control step)."""
    e = len(data.positions)
    pos = np.empty((e, horizon + 1, data.positions.shape[2]))
    pos[:, 0] = data.positions[:, 0]
    vel = data.velocities[:, 0].copy()
    hist_pos = np.repeat(data.positions[:, :1], HISTORY, axis=1)
    hist_act = np.zeros((e, HISTORY, 3))
    for s in range(horizon):
        a = data.actions[:, s]
        hist_pos = np.concatenate([hist_pos[:, 1:], pos[:, s][:, None]], axis=1)
        hist_act = np.concatenate([hist_act[:, 1:], a[:, None]], axis=1)
        delta = np.asarray(step(_model_inputs(family, pos[:, s], vel, a, hist_pos, hist_act)), np.float64)
        pos[:, s + 1] = pos[:, s] + delta
        vel = delta / dt
    return pos


def _model_inputs(family, pos, vel, act, hist_pos, hist_act) -> np.ndarray:
    if family == "mlp":
        return np.concatenate([pos, act], axis=1)
    if family == "markov":
        return np.concatenate([pos, vel, act], axis=1)
    return np.concatenate([hist_pos, hist_act], axis=2)


# --- hybrid rollout on either task ---------------------------------------------------------------------


PLACEMENT_TOLERANCE = 0.01  # m: a teleport whose arm lands farther from the imagined end effector is counted


@dataclass
class ContactRecord:
    observed: np.ndarray  # (B, T + 1, P) what the controller saw
    simulator: np.ndarray  # (B, T + 1, P) the simulator's state, read from PyBullet after every step
    real: np.ndarray  # (B, T) bool
    goal: np.ndarray  # (B, 3)
    seconds: float  # wall time of the steps (resets and the simulator reads for the record left out)
    cpu_seconds: float = 0.0  # CPU time of the same
    placements: list = None  # one dict per teleport: member, step, arm error, cube jump, cube lifted (m)

    def summaries(self, t: Task) -> pd.DataFrame:
        g = list(t.goal_of)
        d_obs = np.linalg.norm(self.observed[:, 1:, g] - self.goal[:, None], axis=2)
        d_sim = np.linalg.norm(self.simulator[:, 1:, g] - self.goal[:, None], axis=2)
        return pd.DataFrame({"any_time_success": (d_obs < SUCCESS_THRESHOLD).any(axis=1),
                             "final_state_success": d_obs[:, -1] < SUCCESS_THRESHOLD,
                             "simulator_any_time_success": (d_sim < SUCCESS_THRESHOLD).any(axis=1),
                             "simulator_final_state_success": d_sim[:, -1] < SUCCESS_THRESHOLD,
                             "simulator_steps": self.real.sum(axis=1)})


def simulator_state(u, t: Task) -> np.ndarray:
    """The task's positions as PyBullet has them now: end effector, and the cube on push."""
    ee = np.asarray(u.robot.get_ee_position(), dtype=np.float64)
    if t.width == 3:
        return ee
    return np.concatenate([ee, np.asarray(u.sim.get_base_position("object"), dtype=np.float64)])


class TaskLayout(Layout):
    """A task's state for :class:`hr.stepper.BatchStepper`: the whole observation, float64 as the scripted
    controllers read it; the task's positions (end effector, and the cube on push) and their velocities;
    real steps through PyBullet directly or, ``faithful``, through ``env.step``; a teleport places the arm
    and the cube (:func:`_teleport`)."""

    dtype = np.float64

    def __init__(self, t: Task, width: int, faithful: bool = False):
        self.task, self.width, self.faithful = t, width, faithful
        self.positions, self.velocities = t.positions, t.velocities

    def real_step(self, env, robot, sim, action: np.ndarray) -> np.ndarray:
        if self.faithful:
            return np.asarray(env.step(action.astype(np.float32))[0]["observation"], np.float64)
        robot.set_action(action.astype(np.float32))
        sim.step()
        return np.asarray(env.unwrapped._get_obs()["observation"], np.float64)

    def teleport(self, env, _robot, _sim, positions: np.ndarray) -> dict:
        return _teleport(env.unwrapped, self.task, positions)


class _Windowed:
    """A contact model (``step``: :func:`one_at_a_time` or a :class:`hr.engine.CompiledWorldModel`) as the stepper calls
    a world model: ``delta(positions, velocities, actions)``; it keeps the GRU's window of the last
    :data:`HISTORY` positions and actions, advanced before every step (:meth:`observe`)."""

    def __init__(self, step: Callable, family: str, positions: np.ndarray):
        self.step, self.family, self.inputs, self.markov = step, family, family, family == "markov"
        self.hist_pos = np.repeat(positions[:, None], HISTORY, axis=1)
        self.hist_act = np.zeros((len(positions), HISTORY, 3))
        self.t = -1

    def observe(self, positions: np.ndarray, actions: np.ndarray) -> None:
        self.hist_pos = np.concatenate([self.hist_pos[:, 1:], positions[:, None]], axis=1)
        self.hist_act = np.concatenate([self.hist_act[:, 1:], actions[:, None]], axis=1)
        self.t += 1

    def delta(self, positions: np.ndarray, velocities: np.ndarray, actions: np.ndarray) -> np.ndarray:
        delta = np.asarray(self.step(_model_inputs(self.family, positions, velocities, actions, self.hist_pos,
                                                   self.hist_act)), np.float64)  # the task's state is float64
        guards.check_finite("world-model state", delta, self.t)
        return delta


def rollout(t: Task, step: Callable | None, family: str, sync_interval: int, horizon: int, seeds: Sequence[int],
            mode: str = "reset", faithful: bool = False) -> ContactRecord:
    """B = len(seeds) hybrid rollouts of the task's controller advanced together (module docstring), each
    in a fresh environment, or a kept one where the task allows (:meth:`Task.environments`; made and reset
    outside the timing), on the one batched step (:class:`hr.stepper.BatchStepper` with the task's
    :class:`TaskLayout`); ``step``: the model, called on the imagined members' inputs; None only with N = 1.
    ``faithful``: real steps through ``env.step`` (the paper-faithful path, as section 3's), else PyBullet
    stepped through the robot directly. The simulator's state is read back from PyBullet after every step,
    outside the timing."""
    n, t_max = guards.positive_int("sync_interval", sync_interval), guards.positive_int("horizon", horizon)
    check_mode(mode)
    if step is None and n != 1:
        raise ValueError("step: a world model is needed for N > 1")
    envs = t.environments(len(seeds), t_max)
    b_n, p = len(envs), t.width
    obs = [e.reset(seed=int(s))[0] for e, s in zip(envs, seeds)]
    units = [e.unwrapped for e in envs]
    ix_p = list(t.positions)
    full = np.stack([np.asarray(o["observation"], np.float64) for o in obs])  # the observations the controller sees
    goal = np.stack([np.asarray(o["desired_goal"], np.float64) for o in obs])
    observed, simulator = np.empty((b_n, t_max + 1, p)), np.empty((b_n, t_max + 1, p))
    observed[:, 0] = simulator[:, 0] = full[:, ix_p]
    real_mask = np.zeros((b_n, t_max), dtype=bool)
    model = _Windowed(step, family, full[:, ix_p]) if step is not None else None
    stepper = BatchStepper(envs, [model] if model is not None else [], n, mode=mode,
                           layout=TaskLayout(t, full.shape[1], faithful),
                           on_step=model.observe if model is not None else None)
    stepper.start(full)
    full = stepper.pv  # what the controller sees, updated in place by every step
    wall = cpu = 0.0
    for s in range(t_max):
        t0, c0 = time.perf_counter(), time.process_time()
        act = np.stack([t.controller({"observation": full[b], "desired_goal": goal[b]}) for b in range(b_n)])
        guards.check_finite("action", act, s)
        real_mask[:, s] = stepper.step(act)[0]
        wall, cpu = wall + time.perf_counter() - t0, cpu + time.process_time() - c0
        observed[:, s + 1] = full[:, ix_p]
        simulator[:, s + 1] = [simulator_state(u, t) for u in units]
    t.release(envs)
    return ContactRecord(observed, simulator, real_mask, goal, wall, cpu, stepper.placements)


def _teleport(u, t: Task, positions: np.ndarray) -> dict:
    """Place the arm (IK) and, on push, the cube (at rest, its orientation kept) at the imagined state; what
    the placement did: the arm's distance from the imagined end effector after IK, how far the cube jumped,
    and how far an imagined cube inside the table was lifted onto it (m)."""
    arm_error = place(u.robot, u.sim, positions[:3])
    out = {"arm_error_m": arm_error, "cube_jump_m": 0.0, "cube_lifted_m": 0.0}
    if t.width > 3:
        sim = u.sim
        body = sim._bodies_idx["object"]
        before, orientation = sim.physics_client.getBasePositionAndOrientation(body)
        cube = np.array(positions[3:6], dtype=float)
        out["cube_lifted_m"] = float(max(0.0, 0.02 - cube[2]))
        cube[2] = max(cube[2], 0.02)  # never inside the table: lifted onto it, and counted above
        out["cube_jump_m"] = float(np.linalg.norm(cube - np.asarray(before)))
        sim.physics_client.resetBasePositionAndOrientation(body, cube, orientation)
        sim.physics_client.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    return out
