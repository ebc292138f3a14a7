"""World models that see the object, and hybrid rollout on contact (beyond the paper; report section 9).

Two tasks share everything here: ``reach`` (PandaReach-v3, no contact: the state is the end effector) and
``push`` (PandaPush-v3: the state is the end effector and the cube). Each has a scripted controller
(:func:`scripted_reach`, :func:`hr.push.scripted_push`) that reads observations only.

Three world-model families predict the change of every position of the state (:data:`FAMILIES`), each
the one world model, :class:`hr.world_model.WorldModel`, of the state's width (:data:`FAMILY_INPUTS`):

- ``mlp``: the paper's MLP on positions and action (inputs ``"position"``);
- ``markov``: the MLP on positions, velocities and action (section 5's Markov variant, ``"position_velocity"``);
- ``gru``: a GRU over the last :data:`HISTORY` steps of positions and actions, no velocities (the paper's
  future-work proposal, ``"window"``);
- ``transformer``: a one-layer transformer over the same window (the paper's third proposal, ``"attention"``).

On PandaPush every family also reads the gripper's position relative to the cube (``context``: end effector
minus cube), from which contact follows, and runs inside the scene's rules (:class:`Scene`, written into the
model, not learned: the cube stays on the table, moves only when touched or still moving, the imagined end
effector stays within the arm's reach).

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

from . import guards, panda
from .datasets import HISTORY
from .envs import SUCCESS_THRESHOLD, make_env, scripted_reach  # noqa: F401  (scripted_reach: hr.contact's name)
from .push import make_push_env, scripted_push
from .stepper import SYNC_MODES, BatchStepper, Layout, check_mode, place  # noqa: F401  (SYNC_MODES, place: hr.contact's names)

if TYPE_CHECKING:  # hr.world_model loads torch, which the report's notebooks do not need to read this module
    from .world_model import WorldModel

FAMILY_INPUTS = {"mlp": "position", "markov": "position_velocity", "gru": "window",
                 "transformer": "attention"}  # family -> WorldModel inputs
FAMILIES = tuple(FAMILY_INPUTS)
CONTACT_SPEED = 1e-3  # a cube that moves more than this per step (m) is in contact


@dataclass(frozen=True)
class Task:
    name: str
    make: Callable[[int], object]
    positions: tuple[int, ...]  # indices of the state's positions in the observation
    velocities: tuple[int, ...]
    controller: Callable[[dict], np.ndarray]
    goal_of: tuple[int, ...]  # the positions (indices into the state) that must reach the goal
    # an environment may serve episode after episode: a reset of a used one gives, step for step, what a fresh
    # one gives (tested bit for bit, read from PyBullet; PandaPush through hr.push.FreshContacts)
    reusable: bool = False
    context: int = 0  # extra model inputs per step: PandaPush's end effector relative to the cube (3)

    @property
    def width(self) -> int:
        return len(self.positions)

    def relative(self, positions: np.ndarray) -> np.ndarray:
        """The model's context for positions (..., P): the end effector minus the cube (push), else nothing."""
        if not self.context:
            return positions[..., :0]
        return positions[..., :3] - positions[..., 3:6]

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
    "push": Task("push", make_push_env, (0, 1, 2, 6, 7, 8), (3, 4, 5, 12, 13, 14), scripted_push, (3, 4, 5),
                 reusable=True, context=3),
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
    ``steps`` long (termination on success ignored), in the task's kept environment (:meth:`Task.environments`;
    every reset as a fresh environment's first, :class:`hr.push.FreshContacts`)."""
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
    P + 3); before the episode's start the first position is repeated with a zero action (``positions`` may
    carry the context after the positions: (E, T + 1, P + C))."""
    e, t_max, p = actions.shape[0], actions.shape[1], positions.shape[2]
    steps = np.concatenate([positions[:, :t_max], actions], axis=2)  # (E, T, P + 3)
    pad = np.concatenate([np.repeat(positions[:, :1], k - 1, axis=1), np.zeros((e, k - 1, 3))], axis=2)
    padded = np.concatenate([pad, steps], axis=1)
    return np.stack([padded[:, i:i + t_max] for i in range(k)], axis=2).reshape(e, t_max, k, p + 3)


def check_family(family: str) -> str:
    if family not in FAMILY_INPUTS:
        raise ValueError(f"family: unknown {family!r}; allowed: {', '.join(FAMILIES)}")
    return family


def inputs(family: str, data: Episodes, t: Task | None = None) -> np.ndarray:
    """Model inputs for every transition, flattened: (E * T, features) or, for the window families, (E * T, k,
    P + C + 3): positions, (velocities,) the task's context (:meth:`Task.relative`; the task is read from the
    state's width where not given), action."""
    check_family(family)
    t = t or (TASKS["push"] if data.positions.shape[2] == 6 else TASKS["reach"])
    t_max = data.actions.shape[1]
    ctx = t.relative(data.positions)
    pos, vel, act = data.positions[:, :t_max], data.velocities[:, :t_max], data.actions
    if FAMILY_INPUTS[family] in ("window", "attention"):
        w = windows(np.concatenate([data.positions, ctx], axis=2), act)
        return w.reshape(-1, *w.shape[2:])
    parts = [pos, vel] if family == "markov" else [pos]
    x = np.concatenate([*parts, ctx[:, :t_max], act], axis=2)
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
    context = TASKS["push"].context if width == 6 else 0
    transitions = world_model.Transitions(x.astype(np.float32), data.deltas.reshape(-1, width).astype(np.float32),
                                          np.repeat(np.arange(len(data.actions)), data.actions.shape[1]))
    window = FAMILY_INPUTS[family] in world_model.WINDOWS
    model, _ = world_model.fit(transitions, hidden=(hidden,) if window else (hidden, hidden), epochs=epochs,
                               batch_size=batch_size, learning_rate=learning_rate, validation_fraction=None, seed=seed,
                               inputs=FAMILY_INPUTS[family], normalize_outputs=True, context=context)
    return model


def one_at_a_time(model: WorldModel) -> Callable[[np.ndarray], np.ndarray]:
    """The paper-faithful way to call a model in a rollout: one batch-1 torch call per rollout."""
    return lambda x: np.concatenate([model.predict(x[b:b + 1]) for b in range(len(x))])


# --- the scene's rules ----------------------------------------------------------------------------------

CONTACT_MARGIN = 0.03  # m: the contact trigger fires this much before the arm can touch the cube (one step <= 2.5 cm)
SCENE_MARGIN = 0.01  # m: added to the touching distances measured on the training data
WORKSPACE_MARGIN = 0.02  # m: the imagined end effector stays within the training data's box plus this
SURFACE_TOLERANCE = 0.002  # m: an imagined cube this far above or below its resting height has left the table's surface


PANDA_BASE = (-0.6, 0.0, 0.0)  # panda-gym's Panda base position in its tasks (m)
TABLE_XY = (-0.85, 0.25, -0.35, 0.35)  # panda-gym's table top, x from, x to, y from, y to (create_table(1.1, 0.7, x_offset -0.3))


@dataclass(frozen=True)
class Scene:
    """PandaPush's rules, written into the model (not learned), with distances measured on its training data:

    - the cube rests on the table: its height stays ``rest_height`` (the blocked gripper cannot lift it) and its
      centre stays over the table top (:data:`TABLE_XY`, panda-gym's scene; a cube the model would push beyond
      an edge is held at it: PandaPush's cubes and goals lie within 0.15 m of the origin, 0.10 m or
      more from any edge, and the scripted pushers never push a cube off);
    - it moves only when touched or still moving: where the end effector is farther than ``reach_xy`` from
      the cube's centre in the table's plane, or higher than ``reach_z``, before and after the step, and the
      cube's last step moved it less than :data:`CONTACT_SPEED`, its predicted delta is zero. ``reach_xy``
      and ``reach_z`` are the largest such distance and height at which a resting cube started to move in the
      training data, plus :data:`SCENE_MARGIN`;
    - the imagined end effector stays within the arm's reach: no farther from the arm's base
      (:data:`PANDA_BASE`) than ``reach`` and no lower than ``floor``, the training data's farthest and lowest
      plus :data:`WORKSPACE_MARGIN`."""

    rest_height: float
    reach_xy: float
    reach_z: float
    reach: float
    floor: float

    @classmethod
    def learn(cls, data: Episodes) -> "Scene":
        d, pos = data.deltas, data.positions[:, :-1]
        moved = np.linalg.norm(d[..., 3:5], axis=-1) > CONTACT_SPEED
        was_resting = np.concatenate([np.ones_like(moved[:, :1]), ~moved[:, :-1]], axis=1)
        onset = moved & was_resting & _on_table(pos[..., 3:5])
        ee, cube = pos[..., :3], pos[..., 3:6]
        if not onset.any():
            raise ValueError("scene: the training data never move the cube; cannot measure where the arm touches it")
        after = data.positions[:, 1:, :3]
        dist = np.minimum(np.linalg.norm((ee - cube)[..., :2], axis=-1), np.linalg.norm((after - cube)[..., :2], axis=-1))
        height = np.minimum(ee[..., 2], after[..., 2])
        arm = data.positions[..., :3].reshape(-1, 3)
        return cls(float(np.median(data.positions[:, 0, 5])), float(dist[onset].max() + SCENE_MARGIN),
                   float(height[onset].max() + SCENE_MARGIN),
                   float(np.linalg.norm(arm - PANDA_BASE, axis=1).max() + WORKSPACE_MARGIN),
                   float(arm[:, 2].min() - WORKSPACE_MARGIN))

    def near(self, positions: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(B,) whether the end effector is within touching distance of the cube (plus ``margin``)."""
        rel = positions[:, :2] - positions[:, 3:5]
        return (np.linalg.norm(rel, axis=1) <= self.reach_xy + margin) & (positions[:, 2] <= self.reach_z + margin)

    def apply(self, positions: np.ndarray, delta: np.ndarray, moving: np.ndarray) -> np.ndarray:
        """The model's delta (B, 6) under the rules (class docstring), for the state ``positions`` (B, 6) and
        whether each cube is still moving (B,)."""
        d = np.array(delta, dtype=np.float64)
        ee = positions[:, :3] + d[:, :3]
        off = ee - PANDA_BASE
        far = np.linalg.norm(off, axis=1)
        ee = np.where((far > self.reach)[:, None], np.asarray(PANDA_BASE) + off * (self.reach / np.maximum(far, 1e-12))[:, None], ee)
        ee[:, 2] = np.maximum(ee[:, 2], self.floor)
        d[:, :3] = ee - positions[:, :3]
        x0, x1, y0, y1 = TABLE_XY
        cube = positions[:, 3:6] + d[:, 3:6]
        cube[:, 0], cube[:, 1] = np.clip(cube[:, 0], x0, x1), np.clip(cube[:, 1], y0, y1)
        cube[:, 2] = self.rest_height
        d[:, 3:6] = cube - positions[:, 3:6]
        after = np.concatenate([ee, positions[:, 3:]], axis=1)
        free = _on_table(positions[:, 3:5]) & ~moving & ~self.near(positions) & ~self.near(after)
        d[free, 3:5] = 0.0
        return d

    def off_surface(self, cube_height: np.ndarray) -> np.ndarray:
        """Where a cube's height is more than :data:`SURFACE_TOLERANCE` from its resting height."""
        return np.abs(np.asarray(cube_height) - self.rest_height) > SURFACE_TOLERANCE


def _on_table(xy: np.ndarray) -> np.ndarray:
    x0, x1, y0, y1 = TABLE_XY
    return (xy[..., 0] >= x0) & (xy[..., 0] <= x1) & (xy[..., 1] >= y0) & (xy[..., 1] <= y1)


# --- validation -----------------------------------------------------------------------------------------


def one_step(t: Task, family: str, step: Callable, data: Episodes, scene: Scene | None = None) -> dict:
    """One-step R² per axis of the arm and (push) the cube on ``data``, the share of transitions in contact
    (the cube moving faster than :data:`CONTACT_SPEED`) and the cube's squared error (mm², summed over its
    axes) in and out of contact; with a ``scene``, the model's deltas under its rules (the cube's last
    step read from the data)."""
    from .metrics import r2_per_axis

    y = data.deltas.reshape(-1, t.width)
    pred = np.asarray(step(inputs(family, data, t)), np.float64)
    if scene is not None:
        pos = data.positions[:, :-1].reshape(-1, t.width)
        last = np.concatenate([np.zeros_like(data.deltas[:, :1]), data.deltas[:, :-1]], axis=1).reshape(-1, t.width)
        pred = scene.apply(pos, pred, np.linalg.norm(last[:, 3:5], axis=1) > CONTACT_SPEED)
    r2 = r2_per_axis(y, pred)
    out = {"task": t.name, "model": family, "rules": "scene" if scene is not None else "none",
           "transitions": int(len(y)), **{f"arm_r2_{a}": float(v) for a, v in zip("xyz", r2[:3])}}
    if t.width > 3:
        moving = np.linalg.norm(y[:, 3:], axis=1) > CONTACT_SPEED
        err = ((pred[:, 3:] - y[:, 3:]) ** 2).sum(axis=1)
        out.update({**{f"object_r2_{a}": float(v) for a, v in zip("xyz", r2[3:])},
                    "contact_share": float(moving.mean()),
                    "object_mse_mm2_in_contact": 1e6 * float(err[moving].mean()) if moving.any() else np.nan,
                    "object_mse_mm2_free": 1e6 * float(err[~moving].mean()) if (~moving).any() else np.nan})
    return out


def open_loop(family: str, step: Callable, data: Episodes, horizon: int, dt: float, scene: Scene | None = None,
              t: Task | None = None) -> np.ndarray:
    """Imagined positions from each episode's first state under its recorded actions, (E, horizon + 1, P), on
    the rollouts' own model call (:class:`_Windowed`, with the ``scene``'s rules where given); the Markov model
    starts from the real velocity and is then fed its own finite-difference velocity (delta / ``dt``, the
    simulator's control step)."""
    t = t or (TASKS["push"] if data.positions.shape[2] == 6 else TASKS["reach"])
    e = len(data.positions)
    pos = np.empty((e, horizon + 1, data.positions.shape[2]))
    pos[:, 0] = data.positions[:, 0]
    vel = data.velocities[:, 0].copy()
    model = _Windowed(step, family, pos[:, 0], t, scene)
    for s in range(horizon):
        a = data.actions[:, s]
        model.observe(pos[:, s], a)
        delta = model.delta(pos[:, s], vel, a)
        pos[:, s + 1] = pos[:, s] + delta
        vel = delta / dt
    return pos


def _model_inputs(family, pos, vel, act, hist, hist_act, context) -> np.ndarray:
    if family == "mlp":
        return np.concatenate([pos, context, act], axis=1)
    if family == "markov":
        return np.concatenate([pos, vel, context, act], axis=1)
    return np.concatenate([hist, hist_act], axis=2)


# --- hybrid rollout on either task ---------------------------------------------------------------------


PLACEMENT_TOLERANCE = 0.01  # m: a teleport whose arm would land farther from the imagined end effector falls back
PENETRATION = 0.002  # m: an imagined cube deeper than this inside the arm is pushed out of it along the contact normal
SEPARATIONS = 3  # at most this many pushes; a cube still inside the arm after them: the teleport falls back


@dataclass
class ContactRecord:
    observed: np.ndarray  # (B, T + 1, P) what the controller saw
    simulator: np.ndarray  # (B, T + 1, P) the simulator's state, read from PyBullet after every step
    real: np.ndarray  # (B, T) bool
    goal: np.ndarray  # (B, 3)
    seconds: float  # wall time of the steps (resets and the simulator reads for the record left out)
    cpu_seconds: float = 0.0  # CPU time of the same
    placements: list = None  # one dict per teleport: member, step, arm error, cube jump, cube lifted (m), fallback

    def summaries(self, t: Task) -> pd.DataFrame:
        g = list(t.goal_of)
        d_obs = np.linalg.norm(self.observed[:, 1:, g] - self.goal[:, None], axis=2)
        d_sim = np.linalg.norm(self.simulator[:, 1:, g] - self.goal[:, None], axis=2)
        return pd.DataFrame({"any_time_success": (d_obs < SUCCESS_THRESHOLD).any(axis=1),
                             "final_state_success": d_obs[:, -1] < SUCCESS_THRESHOLD,
                             "simulator_any_time_success": (d_sim < SUCCESS_THRESHOLD).any(axis=1),
                             "simulator_final_state_success": d_sim[:, -1] < SUCCESS_THRESHOLD,
                             "simulator_steps": self.real.sum(axis=1)})

    def off_surface(self, rest_height: float = 0.02) -> np.ndarray:
        """(B,) imagined steps at which the observed cube was off the table's surface (push; else zeros)."""
        if self.observed.shape[2] < 6:
            return np.zeros(len(self.observed), dtype=int)
        off = np.abs(self.observed[:, 1:, 5] - rest_height) > SURFACE_TOLERANCE
        return (off & ~self.real).sum(axis=1)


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
    and the cube, or falls back to the simulator's own state (:func:`_teleport`)."""

    dtype = np.float64

    def __init__(self, t: Task, width: int, faithful: bool = False, tolerance: float = PLACEMENT_TOLERANCE,
                 rest_height: float = 0.02):
        self.task, self.width, self.faithful = t, width, faithful
        self.tolerance, self.rest_height = tolerance, rest_height
        self.positions, self.velocities = t.positions, t.velocities

    def real_step(self, env, robot, sim, action: np.ndarray) -> np.ndarray:
        if self.faithful:
            return np.asarray(env.step(action.astype(np.float32))[0]["observation"], np.float64)
        robot.set_action(action.astype(np.float32))
        sim.step()
        return np.asarray(env.unwrapped._get_obs()["observation"], np.float64)

    def teleport(self, env, _robot, _sim, positions: np.ndarray) -> dict:
        return _teleport(env.unwrapped, self.task, positions, self.tolerance, self.rest_height)


class _Windowed:
    """A contact model (``step``: :func:`one_at_a_time` or a :class:`hr.engine.CompiledWorldModel`) as the stepper calls
    a world model: ``delta(positions, velocities, actions)``; it keeps the window of the last :data:`HISTORY`
    positions (with the task's context) and actions, advanced before every step (:meth:`observe`), and with a
    ``scene`` applies its rules (:meth:`Scene.apply`) and gives the contact trigger (:meth:`in_contact`)."""

    def __init__(self, step: Callable, family: str, positions: np.ndarray, t: Task, scene: Scene | None = None,
                 margin: float = CONTACT_MARGIN):
        self.step, self.family, self.inputs, self.markov = step, family, family, family == "markov"
        self.task, self.scene, self.margin = t, scene, margin
        first = np.concatenate([positions, t.relative(positions)], axis=1)
        self.hist = np.repeat(first[:, None], HISTORY, axis=1)
        self.hist_act = np.zeros((len(positions), HISTORY, 3))
        self.moving = np.zeros(len(positions), dtype=bool)
        self.t = -1

    def observe(self, positions: np.ndarray, actions: np.ndarray) -> None:
        now = np.concatenate([positions, self.task.relative(positions)], axis=1)
        if self.t >= 0 and positions.shape[1] > 3:  # the cube's last step: still moving?
            self.moving = np.linalg.norm(now[:, 3:5] - self.hist[:, -1, 3:5], axis=1) > CONTACT_SPEED
        self.hist = np.concatenate([self.hist[:, 1:], now[:, None]], axis=1)
        self.hist_act = np.concatenate([self.hist_act[:, 1:], actions[:, None]], axis=1)
        self.t += 1

    def in_contact(self, positions: np.ndarray, _actions: np.ndarray) -> np.ndarray:
        """The contact trigger, for the step whose delta was just predicted: the cube still moving, or the model
        (under the scene's rules) moving it, or the arm closing in on it: nearer after the step than before by
        more than :data:`CONTACT_SPEED`, and within touching distance plus the margin."""
        after = positions.copy()
        after[:, :3] += self.last[:, :3]
        closing = (np.linalg.norm(positions[:, :2] - positions[:, 3:5], axis=1)
                   - np.linalg.norm(after[:, :2] - after[:, 3:5], axis=1)) > CONTACT_SPEED
        return self.moving | (np.linalg.norm(self.last[:, 3:5], axis=1) > CONTACT_SPEED) | (
            closing & self.scene.near(after, self.margin))

    def delta(self, positions: np.ndarray, velocities: np.ndarray, actions: np.ndarray) -> np.ndarray:
        x = _model_inputs(self.family, positions, velocities, actions, self.hist, self.hist_act,
                          self.task.relative(positions))
        delta = np.asarray(self.step(x), np.float64)  # the task's state is float64
        if self.scene is not None:
            delta = self.scene.apply(positions, delta, self.moving)
        guards.check_finite("world-model state", delta, self.t)
        self.last = delta
        return delta


def check_contact_options(contact_interval, contact_margin, tolerance) -> None:
    if contact_interval is not None:
        guards.positive_int("contact_interval", contact_interval)
    guards.finite_float("contact_margin", contact_margin, low=0.0)
    guards.finite_float("tolerance", tolerance, low=0.0, low_open=True)


def rollout(t: Task, step: Callable | None, family: str, sync_interval: int, horizon: int, seeds: Sequence[int],
            mode: str = "reset", faithful: bool = False, scene: Scene | None = None, contact_interval: int | None = None,
            contact_margin: float = CONTACT_MARGIN, tolerance: float = PLACEMENT_TOLERANCE, controller=None
            ) -> ContactRecord:
    """B = len(seeds) hybrid rollouts of the task's controller advanced together (module docstring), in the
    task's kept environments (:meth:`Task.environments`; made and reset outside the timing), on the one
    batched step (:class:`hr.stepper.BatchStepper` with the task's :class:`TaskLayout`); ``step``: the model,
    called on the imagined members' inputs; None only with N = 1. ``faithful``: real steps through
    ``env.step`` (the paper-faithful path, as section 3's), else PyBullet stepped through the robot directly.
    ``scene``: the model runs under the scene's rules (:class:`Scene`); ``contact_interval`` M: the contact
    schedule (N = ``sync_interval`` in free motion, M where the trigger predicts contact: the arm within
    touching distance plus ``contact_margin``, or the cube moving; needs a scene); ``tolerance``: a teleport
    whose arm would land farther from the imagined end effector falls back to the simulator's own state
    (counted); ``controller``: a :class:`hr.push.PushController` (push), else the task's scripted one. The
    simulator's state is read back from PyBullet after every step, outside the timing."""
    n, t_max = guards.positive_int("sync_interval", sync_interval), guards.positive_int("horizon", horizon)
    check_mode(mode)
    if step is not None or family != "none":  # "none": the pure simulator's runs, no model
        check_family(family)
    check_contact_options(contact_interval, contact_margin, tolerance)
    if step is None and n != 1:
        raise ValueError("step: a world model is needed for N > 1")
    if contact_interval is not None and scene is None:
        raise ValueError("contact_interval: the contact schedule needs the scene (scene=Scene.learn(data))")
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
    model = _Windowed(step, family, full[:, ix_p], t, scene, contact_margin) if step is not None else None
    rest = scene.rest_height if scene is not None else 0.02
    stepper = BatchStepper(envs, [model] if model is not None else [], n, mode=mode,
                           layout=TaskLayout(t, full.shape[1], faithful, tolerance, rest),
                           on_step=model.observe if model is not None else None,
                           contact=model.in_contact if contact_interval is not None else None,
                           contact_interval=contact_interval or 1)
    stepper.start(full)
    full = stepper.pv  # what the controller sees, updated in place by every step
    if controller is None:
        def act_of(b, _s):
            return t.controller({"observation": full[b], "desired_goal": goal[b]})
    else:
        draws = controller.draws(seeds, t_max)

        def act_of(b, s):
            return controller.act({"observation": full[b], "desired_goal": goal[b]}, s,
                                  None if draws is None else draws[b, s])
    wall = cpu = 0.0
    for s in range(t_max):
        t0, c0 = time.perf_counter(), time.process_time()
        act = np.stack([act_of(b, s) for b in range(b_n)])
        guards.check_finite("action", act, s)
        real_mask[:, s] = stepper.step(act)[0]
        wall, cpu = wall + time.perf_counter() - t0, cpu + time.process_time() - c0
        observed[:, s + 1] = full[:, ix_p]
        simulator[:, s + 1] = [simulator_state(u, t) for u in units]
    t.release(envs)
    return ContactRecord(observed, simulator, real_mask, goal, wall, cpu, stepper.placements)


def _teleport(u, t: Task, positions: np.ndarray, tolerance: float = PLACEMENT_TOLERANCE, rest_height: float = 0.02) -> dict:
    """Teleport sync on a section 9 task: :func:`hr.panda.teleport` with the cube where the task has one."""
    return panda.teleport(u, positions, t.width > 3, tolerance, rest_height, PENETRATION, SEPARATIONS)
