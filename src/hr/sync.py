"""Drift-aware synchronization: when to take a simulator step, and what the simulator starts it from.

:func:`fast_rollout` is the one batched loop of the fast engine (its parts: :mod:`hr.engine`; its step:
:class:`hr.stepper.BatchStepper`): B rollouts advanced together, one policy call and one model call per step
for the batch. Its options:

- **schedule**: a member takes a simulator step when it has done ``max_interval - 1`` imagined steps
  since its last one (fixed N = ``max_interval``, the paper's schedule) or, with ``tau``, as soon as the
  ensemble disagreement accumulated since its last simulator step would exceed ``tau`` (adaptive). The
  disagreement of a step is the norm of the per-axis standard deviation of the E members' predicted
  deltas (m). ``tau = 0`` syncs every step (N = 1); ``tau = inf`` is fixed N = ``max_interval``.
- **sync mode**: ``reset`` (the paper: at a real step the observation jumps back to the simulator's own
  state, which waited where the last real step left it) or ``teleport`` (before the real step the
  simulated arm is placed at the imagined end-effector position by inverse kinematics, joint velocities
  zero, so the real step corrects the model from where the rollout actually is).
- **models**: an ensemble of E world models, whose mean delta is the prediction; the Markov variant
  (position + velocity inputs) gets the imagined velocity as the finite difference delta / dt, which the
  controller then also sees (with the paper's model the velocity stays the last real one).

Placement by IK uses PyBullet's ``calculateInverseKinematics`` with ``IK_ITERATIONS`` and
``IK_THRESHOLD`` (panda-gym's own call uses PyBullet's defaults, 20 iterations and 1e-4, which land
centimetres off); its error and cost are recorded.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .engine import F32, BatchRecord, CompiledWorldModel, act, batch_start, clip, handles, reset_batch
from .engine import arithmetic as engine_arithmetic
from .guards import check_finite, check_record, positive_int
from .policies import Policy, as_compiled
from .stepper import (  # noqa: F401  (SYNC_MODES, IK_*, place and ensemble_delta: hr.sync's names for them)
    EE_ORIENTATION,
    IK_ITERATIONS,
    IK_THRESHOLD,
    REACH,
    SYNC_MODES,
    BatchStepper,
    Layout,
    check_mode,
    check_tau,
    ensemble_delta,
    place,
)


@dataclass
class SyncRecord(BatchRecord):
    """A :class:`BatchRecord` whose real steps differ per member, with the disagreement and IK records."""

    real_mask: np.ndarray = None  # (B, T) bool
    disagreement: np.ndarray = None  # (B, T): the ensemble's disagreement at each step
    placement_error: list = None  # metres, one per teleport
    placement_ms: list = None

    def member(self, b: int):
        rec = super().member(b)
        rec.real = self.real_mask[b].copy()
        return rec


def _check_sync(models, max_interval, horizon, tau, mode) -> tuple[int, int, float | None]:
    check_mode(mode)
    if not models:
        raise ValueError("models: need at least one world model")
    if len({m.inputs for m in models}) != 1:
        raise ValueError("models: every ensemble member needs the same inputs")
    return positive_int("sync_interval", max_interval), positive_int("horizon", horizon), check_tau(tau)


class _Recorder:
    """What a recorded batched rollout keeps, step by step."""

    def __init__(self, batch: int, t_max: int, state: np.ndarray, goal_of: tuple[int, int] = (0, 3), actions: int = 3):
        self.goal_of = goal_of
        self.observed = np.empty((batch, t_max + 1, state.shape[1]))
        self.simulator = np.empty((batch, t_max + 1, state.shape[1]))
        self.actions = np.empty((batch, t_max, actions))
        self.real_mask = np.zeros((batch, t_max), dtype=bool)
        self.disagreement = np.zeros((batch, t_max))
        self.observed[:, 0] = self.simulator[:, 0] = state

    def write(self, t: int, real, spread, state, sim_pos, action) -> None:
        self.real_mask[:, t] = real
        self.disagreement[:, t] = spread
        self.observed[:, t + 1] = state
        self.simulator[:, t + 1] = sim_pos
        self.actions[:, t] = action

    def result(self, goal, errors: list, costs: list) -> SyncRecord:
        check_record(self.actions, self.observed)
        return SyncRecord(self.real_mask.any(axis=0), self.observed, self.simulator, self.actions,
                          goal.astype(np.float64), self.goal_of, real_mask=self.real_mask, disagreement=self.disagreement,
                          placement_error=errors, placement_ms=costs)


GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")  # a goal-conditioned environment's observation


def _env_name(env) -> str:
    spec = getattr(env, "spec", None)
    return spec.id if spec is not None and getattr(spec, "id", None) else type(env.unwrapped).__name__


def rollout_layout(task, envs: Sequence = (), mode: str = "reset") -> Layout:
    """The stepper's layout for fast_rollout's ``task`` (None: PandaReach's, :data:`hr.stepper.REACH`), with the
    environments and the sync mode checked against it, one line each, before any work: every environment
    goal-conditioned; with no task, panda-gym environments; with one, a reach task (fast_rollout records 3
    positions), environments of its observation's width, and for teleport sync a task that can teleport."""
    from .tasks import TASK_NAMES
    from .tasks import task as resolve

    t = None if task is None else resolve(task)
    for i, e in enumerate(envs):
        space = getattr(e, "observation_space", None)
        spaces = getattr(space, "spaces", None)
        if spaces is None or not all(k in spaces for k in GOAL_KEYS):
            got = "no observation space" if space is None else f"a {type(space).__name__}" + (
                f" of {', '.join(map(str, spaces))}" if spaces is not None else "")
            raise ValueError(f"envs: hybrid rollout needs goal-conditioned environments (an observation dictionary of "
                             f"{', '.join(GOAL_KEYS)}); environment {i} ({_env_name(e)}) observes {got}")
        if t is None and not (hasattr(e.unwrapped, "robot") and hasattr(e.unwrapped, "sim")):
            raise ValueError(f"task: None takes panda-gym PandaReach environments (hr.make_env); environment {i} is "
                             f"{_env_name(e)}: give task= one of {', '.join(TASK_NAMES)}")
        width = getattr(spaces["observation"], "shape", None)
        if t is None and width != (REACH.width,):
            raise ValueError(f"task: None takes PandaReach environments (hr.make_env: {REACH.width} observation values); "
                             f"environment {i} ({_env_name(e)}) observes {width}: give task= one of {', '.join(TASK_NAMES)}")
        if t is not None and width != (t.layout.width,):
            raise ValueError(f"envs: task {t.name} observes {t.layout.width} values; environment {i} "
                             f"({_env_name(e)}) observes {width}")
    if t is None:
        return REACH
    if mode == "teleport" and not t.can_teleport:
        raise ValueError(f"task: {t.name} cannot teleport (its layout has no teleport), so mode 'teleport' is refused; "
                         "use mode='reset'")
    return t.layout


def fast_rollout(envs: Sequence, policy: Policy, model: CompiledWorldModel | Sequence[CompiledWorldModel],
                 sync_interval: int, horizon: int, seeds: Sequence[int], tau: float | None = None, mode: str = "reset",
                 starts: Sequence[dict] | None = None, record: bool = True, frame_skip: int = 1,
                 arithmetic: str = "auto", task=None) -> SyncRecord | None:
    """B = len(envs) hybrid rollouts advanced together, one policy and one model call per step for the batch.
    ``sync_interval``: N of the fixed schedule (step t real when t mod N == 0), or with ``tau`` the largest of
    the adaptive one; ``model``: one compiled world model, or an ensemble (a sequence); ``mode``: reset or
    teleport (module docstring). One model on the fixed schedule is called at imagined steps only (the timed
    fast path). ``starts`` are resets already made with ``seeds``; ``record=False`` keeps nothing.
    ``frame_skip`` k > 1: the coarse-timestep baseline (:func:`hr.rollout.frame_skip_rollout`, batched): the
    policy decides at steps t with t mod k == 0 and its action is held for k simulator steps; every step is
    real, so only with ``sync_interval`` 1 and no ``tau`` (GRPO's decision j uses its j-th draws, as there).
    ``arithmetic``: how the policy computes (:func:`hr.engine.arithmetic`): by default, where every step is real
    (N = 1, or ``tau`` 0) a deterministic SB3 controller runs its own network one row at a time, so those rollouts
    are the paper path's bit for bit; elsewhere the compiled policy. ``task``: None, PandaReach's environments from
    :func:`hr.make_env`; else a task's name or :class:`hr.tasks.Task` (:data:`hr.tasks.ROLLOUT_TASKS`), whose environments
    (``task.make``) and state layout the loop then uses. Refused with one line before any work: environments that
    are not goal-conditioned, other environments than panda-gym's without ``task``, a task that is not a reach
    task or whose observation is not the environments', teleport sync with a task that cannot teleport."""
    layout = rollout_layout(task, envs, mode)
    models = list(model) if isinstance(model, (list, tuple)) else [model]
    policy = as_compiled(policy, task)
    n, t_max, tau = _check_sync(models, sync_interval, horizon, tau, mode)
    k = positive_int("frame_skip", frame_skip)
    if k > 1 and (n != 1 or tau is not None):
        raise ValueError(f"frame_skip: {k} steps the simulator every step (the coarse-timestep baseline), so it needs "
                         f"sync_interval 1 and no tau, got sync_interval {n}" + ("" if tau is None else f", tau {tau}"))
    policy = engine_arithmetic(policy, arithmetic, n == 1 or tau == 0)
    starts = list(starts) if starts is not None else reset_batch(envs, seeds)
    if len(starts) != len(envs):
        raise ValueError(f"starts: need one observation per environment ({len(envs)}), got {len(starts)}")
    stepper = BatchStepper(envs, models, n, tau, mode, layout=layout)
    pv, goal, bias, noise, picks = batch_start(policy, starts, seeds, t_max, layout.dtype)
    stepper.start(pv)
    pv, position = stepper.pv, stepper.position  # what the policy sees, updated in place by every step
    from .tasks import task as resolve_task

    t_ = None if task is None else resolve_task(task)
    goal_of, actions = ((0, 3), 3) if t_ is None else (t_.goal_of, t_.actions)
    rec = _Recorder(len(envs), t_max, stepper.state, goal_of, actions) if record else None
    ix_p = layout.positions
    mean_fn, step = policy.mean, stepper.step  # the hot path: no attribute lookups per step
    select = policy.grouped.select if policy.grouped is not None else None
    action = None
    for t in range(t_max):
        if k == 1 or t % k == 0:
            mean = mean_fn(pv, bias)
            if select is not None:
                mean = select(mean, position, goal, noise[t // k], picks[t // k])
            action = clip(mean, -1.0, 1.0).astype(F32)  # float32, as SB3 hands actions to panda-gym
        real, spread = step(action)
        if rec is not None:
            rec.write(t, real, spread, stepper.state, stepper.sim_pv[:, ix_p], action)
    if rec is None:
        check_finite("the final observed state", stepper.state, t_max - 1)
        return None
    return rec.result(goal, stepper.placement_error, stepper.placement_ms)


def open_loop_drift(envs: Sequence, policy: Policy, model: CompiledWorldModel, horizon: int,
                    seeds: Sequence[int]) -> np.ndarray:
    """Drift ||s_simulator(t) - s_imagined(t)||, (B, horizon): the policy acts on the imagined state and
    every action goes to both the simulator and the model from the same reset (as
    :func:`hr.rollout.drift`, batched, and for either world-model variant: the Markov one is fed the
    finite-difference velocity of its own imagined path)."""
    t_max = positive_int("horizon", horizon)
    policy = as_compiled(policy)
    starts = reset_batch(envs, seeds)
    sims = handles(envs)
    dt = envs[0].unwrapped.sim.dt
    pv, goal, bias, noise, picks = batch_start(policy, starts, seeds, t_max)
    state = pv[:, :3].astype(np.float64)
    out = np.empty((len(envs), t_max))
    for t in range(t_max):
        action = act(policy, pv, bias, goal, noise, picks, t)
        check_finite("action", action, t)
        delta = model.delta(pv[:, :3], pv[:, 3:], action)
        state = state + delta
        pv[:, :3] = state
        if model.markov:
            pv[:, 3:] = delta / dt
        for b, (robot, sim) in enumerate(sims):
            robot.set_action(action[b])
            sim.step()
            out[b, t] = np.linalg.norm(robot.get_ee_position() - state[b])
        check_finite("drift (world-model state or simulator)", out[:, t], t)
    return out
