"""One batched hybrid step: :class:`BatchStepper`, the stepper under every batched loop of PandaReach.

A stepper holds a batch's state: B members (PandaReach environments stepped directly through PyBullet),
what each observes (position and velocity, float32, as a policy sees them), the observed position
accumulated in float64, and the simulator's own last observation. :meth:`BatchStepper.step` advances every
member one step with the actions given:

1. **real or imagined**, per member: the fixed schedule (a member's step k since its start is real when
   k mod N == 0: the paper's) or the adaptive one: real once N - 1 imagined steps have passed, or with
   ``tau`` once the ensemble disagreement accumulated since the last real step would exceed ``tau``, or with
   a ``contact`` trigger once ``contact_interval`` - 1 imagined steps have passed where the trigger predicts
   contact (section 9: the simulator carries contact, the model free motion); with no world model every
   step is real (a training environment's warm-up);
2. **the world model** for the imagined members (one batched call; an ensemble's mean delta and its
   disagreement, the norm of the per-axis standard deviation of the members' deltas); one model on the fixed
   schedule is called on the imagined members only;
3. **the imagined update**: position + delta, and for a Markov model (position and velocity inputs) the
   finite-difference velocity delta / dt, computed once, which the policy then also sees (with the paper's
   model the velocity stays the last real one);
4. **the real step** (reset sync: PyBullet steps from its own state, where the last real step left it; or
   teleport: the arm is first placed at the imagined end-effector position by inverse kinematics, the
   placement error and cost recorded), after which the member observes the simulator;
5. **hooks**: ``on_real(b, before, action, after)`` for every real transition (a training environment's
   replay of real transitions); records are read off the stepper's arrays after each step.

:func:`hr.sync.fast_rollout` (a batch started together) and the training environment
(:class:`hr.hybrid_env.HybridVecEnv`, members that start episodes at different steps) are thin users of it;
the readable reference loop (:func:`hr.rollout.hybrid_rollout`) stays separate and is tested equal.
"""

from __future__ import annotations

import time
from typing import Callable, Sequence

import numpy as np

from .engine import F32, CompiledWorldModel, check_simulator, handles
from .guards import check_finite, positive_int
from .panda import EE_ORIENTATION, IK_ITERATIONS, IK_THRESHOLD, place  # noqa: F401  (hr.stepper's names for them)

SYNC_MODES = ("reset", "teleport")


def check_tau(tau) -> float | None:
    if tau is None:
        return None
    if isinstance(tau, bool) or not isinstance(tau, (int, float)) or not tau >= 0:
        raise ValueError(f"tau: must be a number >= 0 (metres of accumulated disagreement) or None, got {tau!r}")
    return float(tau)


def check_mode(mode: str) -> str:
    if mode not in SYNC_MODES:
        raise ValueError(f"mode: unknown sync mode {mode!r}; allowed: {', '.join(SYNC_MODES)}")
    return mode


def ensemble_delta(models: Sequence[CompiledWorldModel], position, velocity, action) -> tuple[np.ndarray, np.ndarray]:
    """The members' mean delta (B, 3) and their disagreement (B,): the norm of the per-axis standard
    deviation of their deltas (zero for one model)."""
    if len(models) == 1:
        return models[0].delta(position, velocity, action), np.zeros(len(position))
    preds = np.stack([m.delta(position, velocity, action) for m in models])  # (E, B, 3)
    return preds.mean(axis=0), np.linalg.norm(preds.std(axis=0), axis=1)


class Layout:
    """What a task's state is, for the stepper: the observation a member sees (``width`` values of ``dtype``),
    which of them are the positions a world model moves and which their velocities (slices, or index tuples),
    how a real step reads the simulator back (:meth:`real_step`) and how a member is placed at an imagined
    state before one (:meth:`teleport`, which returns what the placement did, ``arm_error_m`` first).

    The simulator is reached through :meth:`handles` (one handle pair per environment, passed to
    :meth:`real_step` and :meth:`teleport`), and a Markov model's imagined velocity is delta / :meth:`velocity_dt`;
    a layout that ``writes_velocity`` is handed the member's observed velocities at a teleport too.

    :data:`REACH` is PandaReach's (the end effector: position and velocity, float32, as SB3 hands them to a
    policy; PyBullet stepped through the robot directly); :class:`hr.contact.TaskLayout` gives PandaReach and
    PandaPush (end effector and cube) as section 9 sees them; :class:`hr.fetch.FetchLayout` the MuJoCo Fetch
    tasks (:mod:`hr.tasks`)."""

    width: int = 6
    positions: slice | tuple = slice(0, 3)
    velocities: slice | tuple = slice(3, 6)
    dtype: type = F32
    writes_velocity: bool = False

    def handles(self, envs: Sequence) -> list[tuple]:
        """What :meth:`real_step` and :meth:`teleport` get per environment: panda-gym's (robot, sim)."""
        return handles(envs)

    def velocity_dt(self, env) -> float:
        """The time a Markov model's imagined velocity divides the delta by: panda-gym's step (m/s)."""
        return env.unwrapped.sim.dt

    def real_step(self, _env, robot, sim, action: np.ndarray) -> np.ndarray:
        robot.set_action(action)
        sim.step()
        return robot.get_obs().astype(F32)

    def teleport(self, _env, robot, sim, positions: np.ndarray) -> dict:
        return {"arm_error_m": place(robot, sim, positions[:3])}


REACH = Layout()


class SlowedLayout(Layout):
    """``layout`` with every real step made ``extra_s`` CPU seconds dearer: a busy wait on the process's CPU clock
    before the simulator's step (not a sleep: it costs CPU seconds, as a costlier simulator would), for measuring
    where hybrid rollout starts to pay (``python -m hr.report.bench break-even``). Everything else is
    ``layout``'s."""

    def __init__(self, layout: Layout, extra_s: float):
        self.inner, self.extra_s = layout, float(extra_s)
        self.width, self.positions, self.velocities = layout.width, layout.positions, layout.velocities
        self.dtype, self.writes_velocity = layout.dtype, layout.writes_velocity

    def handles(self, envs: Sequence) -> list[tuple]:
        return self.inner.handles(envs)

    def velocity_dt(self, env) -> float:
        return self.inner.velocity_dt(env)

    def real_step(self, env, robot, sim, action: np.ndarray) -> np.ndarray:
        until = time.process_time() + self.extra_s
        while time.process_time() < until:
            pass
        return self.inner.real_step(env, robot, sim, action)

    def teleport(self, env, robot, sim, positions: np.ndarray, *velocities) -> dict:
        return self.inner.teleport(env, robot, sim, positions, *velocities)


class BatchStepper:
    """B members under a hybrid schedule (module docstring). ``models``: the world model, an ensemble, or
    none (every step real); ``sync_interval``: N of the fixed schedule, or with ``tau`` the largest of the
    adaptive one; ``mode``: reset or teleport; ``layout``: the task's state (:class:`Layout`); ``on_step``:
    called with the positions and actions before every step (a model that keeps a history); ``on_real``:
    with every real transition; ``contact``: the contact trigger, ``contact(positions, actions) -> (B,) bool``
    (contact predicted this step), with its interval ``contact_interval`` (1: every step in contact is real).
    Members start with :meth:`start`."""

    def __init__(self, envs: Sequence, models: Sequence[CompiledWorldModel] = (), sync_interval: int = 1,
                 tau: float | None = None, mode: str = "reset",
                 on_real: Callable[[int, np.ndarray, np.ndarray, np.ndarray], None] | None = None,
                 layout: Layout = REACH, on_step: Callable[[np.ndarray, np.ndarray], None] | None = None,
                 contact: Callable[[np.ndarray], np.ndarray] | None = None, contact_interval: int = 1):
        self.envs = list(envs)
        self.sims = layout.handles(self.envs)
        self.batch = len(self.envs)
        self.dt = layout.velocity_dt(self.envs[0])
        self.n = positive_int("sync_interval", sync_interval)
        self.tau = check_tau(tau)
        self.contact = contact
        self.contact_interval = positive_int("contact_interval", contact_interval)
        if contact is not None and self.contact_interval > self.n:
            raise ValueError(f"contact_interval: must be an integer from 1 to sync_interval ({self.n}), got {contact_interval}")
        self._adaptive = self.tau is not None or contact is not None
        self.teleport = check_mode(mode) == "teleport"
        self.on_real, self.on_step, self.layout = on_real, on_step, layout
        b = self.batch
        self._p, self._v = layout.positions, layout.velocities
        self._counts_since = self.teleport or self._adaptive  # imagined steps since the last real one
        self.pv = np.zeros((b, layout.width), layout.dtype)  # what each member observes (positions, velocities)
        slices = isinstance(self._p, slice) and isinstance(self._v, slice)
        self._views = (self.pv[:, self._p], self.pv[:, self._v]) if slices else None  # kept: pv is written in place
        self.sim_pv = np.zeros((b, layout.width), layout.dtype)  # the simulator's own observation (its last real step)
        width = len(range(layout.width)[self._p]) if isinstance(self._p, slice) else len(self._p)
        self.state = np.zeros((b, width))  # the observed positions, accumulated in float64
        self.age = np.zeros(b, dtype=int)  # steps since each member's start (members started apart)
        self.t = 0  # steps since every member started together (aligned)
        self.aligned = True
        self.since = np.zeros(b, dtype=int)  # imagined steps since the last real one
        self.accumulated = np.zeros(b)  # disagreement accumulated since then (adaptive schedule)
        self.placement_error: list[float] = []  # metres, one per teleport (the arm's)
        self.placement_ms: list[float] = []
        self.placements: list[dict] = []  # one per teleport: member, step and what the layout's placement did
        self.simulator_steps = self.imagined_steps = 0
        self.simulator_cpu_s = 0.0  # the CPU seconds of the simulator steps (the calling thread's), teleports left out
        self._every, self._none, self._zeros = np.ones(b, dtype=bool), np.zeros(b, dtype=bool), np.zeros(b)
        self.set_models(models)

    def set_models(self, models: Sequence[CompiledWorldModel]) -> None:
        """Replace the world model (a training environment's refresh); ``()``: every step real."""
        models = list(models)
        if len({m.inputs for m in models}) > 1:
            raise ValueError("models: every ensemble member needs the same inputs")
        if self._adaptive and not models:
            raise ValueError("models: the adaptive schedule (tau, contact) needs a world model")
        self.models = models
        self.markov = bool(models) and models[0].markov
        self._ensemble = len(models) > 1

    def start(self, observations: np.ndarray, members: Sequence[int] | None = None) -> None:
        """Members start an episode from these observations ((B', 6): position, velocity): every member
        together (``members`` None) or the ones given, whose schedules then run apart from the others'."""
        obs = np.asarray(observations, self.layout.dtype).reshape(-1, self.layout.width)
        if members is None:
            self.pv[:] = self.sim_pv[:] = obs
            self.state[:] = self.pv[:, self._p]
            self.t, self.aligned = 0, True
            self.since[:] = 0
            self.accumulated[:] = 0.0
            return
        if self.aligned:
            self.age[:] = self.t
            self.aligned = False
        idx = np.asarray(members, dtype=int)
        self.pv[idx] = self.sim_pv[idx] = obs
        self.state[idx] = self.pv[idx][:, self._p]
        self.age[idx] = 0
        self.since[idx] = 0
        self.accumulated[idx] = 0.0

    @property
    def position(self) -> np.ndarray:
        """The observed positions (B, P): a view for a layout of slices, else a copy."""
        return self._views[0] if self._views is not None else self.pv[:, self._p]

    @property
    def velocity(self) -> np.ndarray:
        return self._views[1] if self._views is not None else self.pv[:, self._v]

    def _schedule(self) -> np.ndarray:
        """Which members apart take a simulator step now (the shared all/none arrays where all agree)."""
        real = self.age % self.n == 0
        return self._every if real.all() else self._none if not real.any() else real

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every member one step with ``action`` ((B, 3) float32, clipped); returns which members stepped
        the simulator (B,) and the ensemble disagreement (B,), both read-only."""
        models, every, none, views = self.models, self._every, self._none, self._views
        position, velocity = views if views is not None else (self.pv[:, self._p], self.pv[:, self._v])
        if self.on_step is not None:
            self.on_step(position, action)
        delta, spread, subset = None, self._zeros, None
        if not models:
            real = every
        elif not self._adaptive:
            real = (every if self.t % self.n == 0 else none) if self.aligned else self._schedule()
            if self._ensemble:
                delta, spread = ensemble_delta(models, position, velocity, action)
            elif real is none:
                delta = models[0].delta(position, velocity, action)
            elif real is not every:  # members apart: the model for the imagined ones only
                subset = np.flatnonzero(~real)
                rows = self.pv[subset]
                delta = models[0].delta(rows[:, self._p], rows[:, self._v], action[subset])
        else:
            delta, spread = ensemble_delta(models, position, velocity, action)
            first = (self.t == 0) if self.aligned else (self.age == 0)
            limit = self.n - 1
            if self.contact is not None:
                limit = np.where(self.contact(position, action), self.contact_interval - 1, limit)
            real = (self.since >= limit) | first
            if self.tau is not None:
                real = real | (self.accumulated + spread > self.tau)
        if real is none:  # every member imagines (the timed hot path): in place
            self.state = state = self.state + delta
            if views is not None:
                position[...] = state
            else:
                self.pv[:, self._p] = state
            if self.markov:
                if views is not None:
                    velocity[...] = delta / self.dt
                else:
                    self.pv[:, self._v] = delta / self.dt
            self.imagined_steps += self.batch
        else:
            if real is every or real.any():
                check_finite("action", action if real is every else action[real], self._index())
                for b in (range(self.batch) if real is every else np.flatnonzero(real)):
                    self._real_step(int(b), action)
            if real is not every:
                self._imagine(delta, real, subset)
        if self._counts_since:
            self.since = np.where(real, 0, self.since + 1)
            if self.tau is not None:
                self.accumulated = np.where(real, 0.0, self.accumulated + spread)
        if self.aligned:
            self.t += 1
        else:
            self.age += 1
        return real, spread

    def _index(self, b: int | None = None) -> int:
        """The step a message names: the batch's, or member ``b``'s (the furthest member's when apart)."""
        if self.aligned:
            return self.t
        return int(self.age.max() if b is None else self.age[b])

    def _real_step(self, b: int, action: np.ndarray) -> None:
        """Member b's simulator step: placed at its imagined state first when teleporting after imagined
        steps (timed), then stepped with its action; it observes the simulator afterwards."""
        robot, sim = self.sims[b]
        if self.teleport and self.since[b] > 0:
            t0 = time.perf_counter()
            velocities = (self.pv[b, self._v],) if self.layout.writes_velocity else ()
            placed = self.layout.teleport(self.envs[b], robot, sim, self.state[b], *velocities)
            self.placement_ms.append((time.perf_counter() - t0) * 1e3)
            self.placement_error.append(placed["arm_error_m"])
            self.placements.append({"member": b, "step": self._index(b), **placed})
        before = self.sim_pv[b].copy() if self.on_real is not None else None
        t0 = time.thread_time()
        after = self.layout.real_step(self.envs[b], robot, sim, action[b])
        self.simulator_cpu_s += time.thread_time() - t0
        if not np.isfinite(after).all():
            check_simulator(self.envs[b:b + 1], after[None], self._index(b), first=b)  # poisons it, raises
        self.pv[b] = self.sim_pv[b] = after
        self.state[b] = self.pv[b, self._p]
        self.simulator_steps += 1
        if self.on_real is not None:
            self.on_real(b, before, action[b], after)

    def _imagine(self, delta: np.ndarray, real: np.ndarray, subset: np.ndarray | None) -> None:
        """The imagined members' update (some members real this step): state + delta into the observation, and
        for a Markov model its finite-difference velocity. ``subset``: the delta is of those members only, else
        of every member (the ones not ``real`` are updated)."""
        imagined = subset if subset is not None else np.flatnonzero(~real)
        d = delta if subset is not None else delta[imagined]
        self.state[imagined] = self.state[imagined] + d
        rows = self.pv[imagined]
        rows[:, self._p] = self.state[imagined]
        if self.markov:
            rows[:, self._v] = d / self.dt
        self.pv[imagined] = rows
        self.imagined_steps += len(imagined)
