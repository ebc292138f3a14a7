"""Training a controller in the hybrid environment (beyond the paper; report section 8).

:func:`train_hybrid` trains PPO or SAC on :class:`hr.hybrid_env.HybridVecEnv` at sync interval N, with a
world model that keeps up (:class:`ModelRefresh`: every step is real until ``warmup`` real transitions
are in the replay, then the model is fitted on the real transitions and refitted every ``refresh_every``
real steps; N = 1 never fits one), and evaluates the policy on the **pure simulator** every ``eval_freq``
learner steps (:class:`hr.controllers.training.Checkpoints`, the checkpoint episodes). Evaluation time
is left out of the wall clock; model fitting is in it, since it is a cost of the method.

:func:`train_interleaved` trains several runs in turns in one process (one at a time, each handing on after a
block of learner steps), so that runs compared with one another share one clock: the same neighbours on the
other cores, the same caches, the same hour of the day. Each run's clock stops while the others train, and
each keeps its own random streams, so a run trained in turns is the run trained alone, step for step.
"""

from __future__ import annotations

import random
import threading
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from .datasets import INPUTS

ALGOS = ("ppo", "sac")
SUCCESS_TARGET = 0.95


def __getattr__(name: str) -> Any:
    """``ModelRefresh`` (an SB3 callback, :mod:`hr.model_refresh`) and ``learner_hyper`` load SB3 on first use: the
    configuration and the analysis here are read without torch (the report's job list, notebooks 6 and 8)."""
    if name == "ModelRefresh":
        from .model_refresh import ModelRefresh

        return ModelRefresh
    if name == "learner_hyper":
        from .controllers.training import learner_hyper

        return learner_hyper
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass(frozen=True)
class HybridTraining:
    """One training in the hybrid environment: the learner (``algo``: ppo or sac, its SB3 hyperparameters
    ``hyper``), the environment (``batch`` members at sync interval ``sync_interval``, episodes of
    ``max_episode_steps``), the world model that keeps up (``inputs``: position or position_velocity; fitted
    after ``warmup`` real transitions, refitted every ``refresh_every``, with ``fit``: keyword arguments of
    :func:`hr.world_model.fit`), and the checkpoints on the pure simulator (every ``eval_freq`` learner steps,
    ``eval_episodes`` episodes from seed ``eval_seed``; training stops after ``stop_after`` in a row at success
    >= ``stop_at``, 0: never); ``simulator_extra_ms`` > 0 makes every simulator step of the training environment
    that much CPU dearer (:class:`hr.stepper.SlowedLayout`; the checkpoints' evaluations are not slowed)."""

    algo: str
    hyper: Mapping[str, Any]
    sync_interval: int
    inputs: str
    seed: int
    timesteps: int
    batch: int
    eval_freq: int
    eval_episodes: int
    eval_seed: int
    warmup: int
    refresh_every: int
    fit: Mapping[str, Any] = field(default_factory=dict)
    max_episode_steps: int = 50
    stop_after: int = 0
    stop_at: float = 1.0
    simulator_extra_ms: float = 0.0  # every simulator step made this much CPU dearer (hr.stepper.SlowedLayout)

    def __post_init__(self):
        if self.algo not in ALGOS:
            raise ValueError(f"algo: hybrid training supports {', '.join(ALGOS)}, got {self.algo!r}")
        if self.inputs not in INPUTS:
            raise ValueError(f"inputs: unknown {self.inputs!r}; allowed: {', '.join(INPUTS)}")


def train_hybrid(run: HybridTraining, progress: Callable[[int, int], None] | None = None,
                 turn: "_Turn | None" = None) -> dict[str, pd.DataFrame]:
    """One training run (:class:`HybridTraining`); returns ``checkpoints`` (one row per pure-simulator
    evaluation, :class:`hr.controllers.training.Checkpoints`) and ``refresh`` (one row per world-model fit). At
    N = 1 this is :func:`hr.controllers.train` with ``n_envs = batch`` (batch > 1), the same training step for
    step. ``progress``: called with (learner steps done, ``timesteps``) as the training goes. ``turn``: its seat
    in :func:`train_interleaved` (it hands on every block of learner steps, its clock stopped meanwhile). The
    run's arithmetic is on one thread: torch's, numpy's BLAS and OpenMP's (this thread's) are set to 1 and left so."""
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    from . import numerics
    from .controllers.training import Checkpoints, Progress, TrainingClock, hybrid_venv, learner_hyper, make_model
    from .model_refresh import ModelRefresh

    algo, seed, batch, timesteps = run.algo, run.seed, run.batch, run.timesteps
    numerics.one_thread()  # in this thread: a run in train_interleaved has a thread of its own
    venv = hybrid_venv(batch, run.sync_interval, seed, run.max_episode_steps,  # at N = 1 too, for its counts
                       run.simulator_extra_ms)
    model = make_model(algo, learner_hyper(algo, dict(run.hyper), batch), seed, env=venv)
    clock = TrainingClock()
    refresh = ModelRefresh(venv, run.inputs, run.warmup, run.refresh_every, dict(run.fit), seed, clock)
    checkpoints = Checkpoints(run.eval_freq, run.eval_episodes, run.eval_seed, "deterministic", run.max_episode_steps,
                              run.stop_after, run.stop_at, clock)
    callbacks: list[BaseCallback] = [refresh, checkpoints]
    if progress is not None:
        callbacks.append(Progress(progress, timesteps))
    if turn is not None:
        callbacks.append(_HandOn(turn, clock))
    model.learn(total_timesteps=timesteps, callback=CallbackList(callbacks))
    return {"checkpoints": pd.DataFrame(checkpoints.history),
            "refresh": pd.DataFrame(refresh.log, columns=REFRESH_COLUMNS)}


class _Turns:
    """Seats at one table: exactly one seat runs at a time, and a seat that hands on waits for its next turn
    (round robin over the seats still training)."""

    def __init__(self, seats: int):
        self.cond = threading.Condition()
        self.seats = list(range(seats))
        self.turn = 0

    def wait(self, seat: int) -> None:
        with self.cond:
            self.cond.wait_for(lambda: self.turn == seat)

    def pass_on(self, seat: int) -> None:
        with self.cond:
            self.turn = self.seats[(self.seats.index(seat) + 1) % len(self.seats)]
            self.cond.notify_all()
            self.cond.wait_for(lambda: self.turn == seat)

    def leave(self, seat: int) -> None:
        with self.cond:
            k = self.seats.index(seat)
            self.seats.remove(seat)
            if self.seats:
                self.turn = self.seats[k % len(self.seats)]
            self.cond.notify_all()


@dataclass
class _Turn:
    """One run's seat: handing on keeps its random streams (Python's, numpy's and torch's global generators,
    which SB3 and the world-model fits draw from) apart from the other runs'."""

    turns: _Turns
    seat: int
    every: int  # learner steps a turn

    def hand_on(self) -> None:
        import torch as th

        states = random.getstate(), np.random.get_state(), th.get_rng_state()
        self.turns.pass_on(self.seat)
        random.setstate(states[0])
        np.random.set_state(states[1])
        th.set_rng_state(states[2])


def _HandOn(turn: _Turn, clock):
    """The SB3 callback that hands on every ``turn.every`` learner steps, with ``clock`` stopped until the turn
    comes back (a class made on first use: SB3 loads only where a run trains)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class HandOn(BaseCallback):
        def __init__(self):
            super().__init__()
            self.next_at = turn.every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_at:
                self.next_at += turn.every
                with clock.pause():
                    turn.hand_on()
            return True

    return HandOn()


def train_interleaved(runs: Sequence[HybridTraining], every: int = 1024,
                      progress: Callable[[HybridTraining], Callable[[int, int], None] | None] | None = None
                      ) -> list[dict[str, pd.DataFrame]]:
    """Train ``runs`` in turns in this process, one at a time, each handing on to the next after ``every``
    learner steps (round robin until every run has ended; an early stop leaves the table): what
    :func:`train_hybrid` returns for each, in order. Runs compared with one another then share one clock (the
    other cores' load, the caches, the machine's speed that hour), where runs in separate jobs do not: on two
    vCPUs the same PPO training measured up to 1.6x the CPU seconds with another job beside it. A run's clock is
    stopped while the others train, and each keeps its own random streams, so every run is the one
    :func:`train_hybrid` trains alone, step for step (only its clock columns differ). ``progress``: given a run,
    its progress callback (or None)."""
    if not runs:
        raise ValueError("runs: at least one training to interleave, got none")
    if not (isinstance(every, int) and every > 0):
        raise ValueError(f"every: learner steps a turn, a positive integer; got {every!r}")
    turns = _Turns(len(runs))
    out: list[Any] = [None] * len(runs)
    errors: list[BaseException] = []

    def seat(i: int) -> None:
        try:
            turns.wait(i)
            out[i] = train_hybrid(runs[i], progress(runs[i]) if progress else None, _Turn(turns, i, every))
        except BaseException as e:  # raised below, in the caller's thread
            errors.append(e)
        finally:
            turns.leave(i)

    threads = [threading.Thread(target=seat, args=(i,), name=f"hybrid-training-{i}") for i in range(len(runs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    return out


REFRESH_COLUMNS = ["learner_steps", "real_transitions", "trained_on", "held_out", "r2_x", "r2_y", "r2_z", "r2_mean",
                   "fit_s", "wall_s"]


def first_reaching(curve: pd.DataFrame, column: str, target: float = SUCCESS_TARGET,
                   success: str = "success_rate") -> float:
    """``column`` (learner or simulator steps, wall or CPU seconds) where the ``success`` column first reached
    ``target``, interpolated linearly between the last checkpoint below it and the first at or above it (the
    first checkpoint itself if it is already there); NaN when none did. The resolution is one checkpoint
    interval: without the interpolation the crossing would be late by up to a whole interval, which is more
    learner steps at N = 1 than at large N for the same cadence in simulator steps.
    ``curve``: checkpoint rows (:class:`~hr.controllers.training.Checkpoints`)."""
    s = curve[success].to_numpy(float)
    x = curve[column].to_numpy(float)
    hit = np.flatnonzero(s >= target)
    if not len(hit):
        return float("nan")
    i = int(hit[0])
    if i == 0:
        return float(x[0])
    return float(x[i - 1] + (target - s[i - 1]) / (s[i] - s[i - 1]) * (x[i] - x[i - 1]))
