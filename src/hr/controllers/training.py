"""Training PPO, SAC and GRPO with Stable-Baselines3 on PandaReach-v3.

``make_model`` builds the SB3 model from plain hyperparameters, ``train`` runs it for a budget with two
optional callbacks: progress reports for the driver, and checkpoint selection (every ``eval_freq`` steps
the policy is evaluated on fixed episodes and the best one is kept, as the paper does for SAC and GRPO).
"""

from __future__ import annotations

import contextlib
import io
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import pandas as pd
import torch as th
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger

from ..envs import make_env
from .evaluation import run_episodes, summarize
from .grpo import GRPO

ALGORITHMS = {"ppo": PPO, "sac": SAC, "grpo": GRPO}


HER_KEYS = ("n_sampled_goal", "goal_selection_strategy")  # HerReplayBuffer's settings a ``her`` hyperparameter may give


def sb3_kwargs(algo: str, hyper: dict[str, Any]) -> dict[str, Any]:
    """SB3's keyword arguments for plain hyperparameters: ``her`` (a dictionary of :data:`HER_KEYS`, off-policy
    learners only) becomes SB3's ``HerReplayBuffer`` with those settings (hindsight relabelling of goals, as the RL
    Zoo trains the Fetch tasks), ``net_arch`` and ``n_critics`` go into ``policy_kwargs``; the rest is passed as it is."""
    out = dict(hyper)
    her = out.pop("her", None)
    if her is not None:
        if algo != "sac":
            raise ValueError(f"her: hindsight relabelling needs an off-policy learner (sac), got {algo!r}")
        unknown = sorted(set(her) - set(HER_KEYS))
        if unknown:
            raise ValueError(f"her: unknown setting(s) {', '.join(unknown)}; allowed: {', '.join(HER_KEYS)}")
        from stable_baselines3 import HerReplayBuffer

        out.update(replay_buffer_class=HerReplayBuffer, replay_buffer_kwargs=dict(her))
    policy = {k: out.pop(k) for k in ("net_arch", "n_critics") if k in out}
    if policy:
        out["policy_kwargs"] = {**out.get("policy_kwargs", {}), **policy}
    return out


def make_model(algo: str, hyper: dict[str, Any], seed: int, env=None) -> BaseAlgorithm:
    """An untrained SB3 model with ``MultiInputPolicy`` on PandaReach-v3 (or ``env``); ``hyper``: plain
    hyperparameters (:func:`sb3_kwargs`: ``her``, ``net_arch``, ``n_critics`` and SB3's own)."""
    if algo not in ALGORITHMS:
        raise ValueError(f"algo: unknown controller {algo!r}; allowed: {', '.join(ALGORITHMS)}")
    env = env or make_env()
    model = ALGORITHMS[algo]("MultiInputPolicy", env, seed=seed, verbose=0, device="cpu", **sb3_kwargs(algo, hyper))
    # SB3's default logger makes an empty SB3-<date> folder under /tmp on every learn(); record in memory only
    model.set_logger(Logger(folder=None, output_formats=[]))
    if algo == "sac":
        flat_mode_switch(model.policy)
    return model


def flat_mode_switch(policy) -> None:
    """SB3 switches SAC's policy between training and evaluation mode at every step (``train``, then
    ``collect_rollouts`` and ``predict``): each a recursive ``nn.Module.train`` through the actor's and the
    critic's modules, with torch's slow ``__setattr__``, 5.8% of a SAC step measured here (1.8 of 31 s over
    1,200 steps, cProfile). This switch sets the same flag on the same modules (the policy, its actor and
    critic and all below them; the target critic stays in evaluation mode, as in SB3) from a list made once, so
    nothing computed changes (tested: the same weights after training). Left as it is where a module behaves
    by mode (dropout, batch norm)."""
    modules = [policy, *policy.actor.modules(), *policy.critic.modules()]
    if any(isinstance(m, (th.nn.modules.dropout._DropoutNd, th.nn.modules.batchnorm._NormBase)) for m in modules):
        return

    def set_training_mode(mode: bool) -> None:
        for m in modules:
            m.__dict__["training"] = mode

    policy.set_training_mode = set_training_mode


def load_model(algo: str, path, env=None) -> BaseAlgorithm:
    """Load a saved controller; a corrupt or foreign file gives a one-line error. ``env``: the environment it acts
    in, which SB3 needs for a model trained with ``HerReplayBuffer`` (another task's, :func:`train`'s ``task``)."""
    try:
        model = ALGORITHMS[algo].load(str(path), device="cpu", env=env)
    except Exception as e:  # SB3 raises zipfile, pickle or key errors for damaged files
        raise ValueError(f"controller file {path}: cannot be loaded as {algo} ({type(e).__name__}: {e})") from None
    bad = [name for name, t in model.policy.state_dict().items() if t.is_floating_point() and not t.isfinite().all()]
    if bad:
        raise ValueError(f"controller file {path}: {len(bad)} parameter tensor(s) hold NaN or infinite values "
                         f"(first: {bad[0]}); refused")
    return model


class Progress(BaseCallback):
    """Calls ``report(steps done, total)`` about 50 times over a training of ``total`` steps, and at its end."""

    def __init__(self, report: Callable[[int, int], None], total: int):
        super().__init__()
        self.report, self.total = report, total
        self.every = max(total // 50, 1)

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0 or self.num_timesteps == self.total:
            self.report(int(self.num_timesteps), self.total)
        return True


class TrainingClock:
    """A training's wall and CPU seconds with its evaluations left out (they are pauses)."""

    def __init__(self):
        self.start, self.cpu_start = time.perf_counter(), time.process_time()
        self.paused = self.cpu_paused = 0.0

    def elapsed(self) -> float:
        return time.perf_counter() - self.start - self.paused

    def cpu(self) -> float:
        return time.process_time() - self.cpu_start - self.cpu_paused

    @contextlib.contextmanager
    def pause(self):
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.paused += time.perf_counter() - t0
            self.cpu_paused += time.process_time() - c0


class Snapshot(BaseCallback):
    """The model as it is once ``at`` learner steps are done (at the next rollout's start, after the updates
    so far, or at the end): what a training of ``at`` steps with the same settings and seed returns, so a
    sweep configuration equal to a final training is read from it instead of trained again."""

    def __init__(self, at: int, clock: "TrainingClock"):
        super().__init__()
        self.at, self.clock = at, clock
        self.saved: bytes | None = None
        self.wall_s = self.cpu_s = float("nan")

    def _take(self) -> None:
        if self.saved is None and self.num_timesteps >= self.at:
            buf = io.BytesIO()
            self.model.save(buf)
            self.saved, self.wall_s, self.cpu_s = buf.getvalue(), self.clock.elapsed(), self.clock.cpu()

    def _on_rollout_start(self) -> None:
        self._take()

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self._take()


class Checkpoints(BaseCallback):
    """Every ``eval_freq`` learner steps (and at the end) the policy runs fixed episodes on the pure
    simulator (:func:`run_episodes`); the best checkpoint is kept (success, then reward; ties: the later,
    more trained one). Each evaluation is a row: the learner's and the simulator's steps so far, the
    training's wall and CPU seconds with the evaluations left out (:class:`TrainingClock`), the episodes'
    summary and, in a hybrid training environment, what its own finished episodes said meanwhile (observed
    and simulator success). Stops after ``stop_after`` evaluations in a row at success >= ``stop_at``
    (0: never); with an early stop, an evaluation ends as soon as it can no longer reach ``stop_at`` (checked
    every 25 episodes: :func:`run_episodes`' ``needed``), so a checkpoint below it may count fewer episodes.
    ``task``: the episodes' task (:func:`hr.task`; None: PandaReach-v3)."""

    def __init__(self, eval_freq: int, episodes: int, seed: int, mode: str, max_episode_steps: int,
                 stop_after: int = 0, stop_at: float = 1.0, clock: TrainingClock | None = None,
                 hold: Snapshot | None = None, task=None):
        super().__init__()
        self.eval_freq, self.episodes, self.seed, self.mode = eval_freq, episodes, seed, mode
        self.stop_after, self.stop_at = stop_after, stop_at
        self.hold = hold  # no early stop before this snapshot is taken
        self.clock = clock or TrainingClock()
        self.in_a_row = 0
        self.next_at = eval_freq
        self.seen = 0  # the hybrid environment's finished episodes already summarised
        self.env = make_env(max_episode_steps) if task is None else _task(task).make(max_episode_steps)
        self.max_episode_steps = max_episode_steps
        self.history: list[dict[str, Any]] = []
        self.best_score: tuple[float, float] | None = None
        self.best_state: bytes | None = None

    def _counts(self) -> dict[str, Any]:
        members = getattr(self.training_env, "members", None)  # hr.HybridVecEnv: real and imagined steps
        if members is None:
            return {"simulator_steps": int(self.num_timesteps), "imagined_steps": 0}
        return {"simulator_steps": int(members.simulator_steps), "imagined_steps": int(members.imagined_steps),
                "simulator_cpu_s": float(members.simulator_cpu_s)}

    def _hybrid_episodes(self) -> dict[str, Any]:
        finished = getattr(self.training_env, "finished", None)
        if finished is None:
            return {"hybrid_episodes": 0, "hybrid_success": float("nan"), "hybrid_simulator_success": float("nan")}
        new, self.seen = finished[self.seen:], len(finished)
        return {"hybrid_episodes": len(new),
                "hybrid_success": float(np.mean([f["success"] for f in new])) if new else float("nan"),
                "hybrid_simulator_success": float(np.mean([f["simulator_success"] for f in new])) if new else float("nan")}

    def _evaluate(self) -> None:
        clock = {"wall_s": self.clock.elapsed(), "cpu_s": self.clock.cpu()}
        with self.clock.pause():
            rng_state = th.get_rng_state()  # checkpoint evaluation must not change training's random stream
            # with an early stop, a checkpoint only has to say whether it reached stop_at: its evaluation ends
            # once it cannot (run_episodes' needed): the same stop, and the same checkpoint kept once one reached it
            s = summarize(run_episodes(self.model, self.mode, self.episodes, self.seed, self.max_episode_steps,
                                       self.env, needed=self.stop_at if self.stop_after else None))
            th.set_rng_state(rng_state)
            score = (s["success_rate"], s["reward_mean"])
            better = self.best_score is None or score >= self.best_score
            self.history.append({"timesteps": int(self.num_timesteps), **s, "kept": better, **self._counts(), **clock,
                                 **self._hybrid_episodes()})
            self.in_a_row = self.in_a_row + 1 if s["success_rate"] >= self.stop_at else 0
            if better:
                self.best_score = score
                buf = io.BytesIO()
                th.save(self.model.policy.state_dict(), buf)
                self.best_state = buf.getvalue()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_at:
            self.next_at += self.eval_freq
            self._evaluate()
            if self.stop_after and self.in_a_row >= self.stop_after and (self.hold is None or self.hold.saved):
                return False  # this many evaluations in a row at the target: stop early
        return True

    def _on_training_end(self) -> None:
        if not self.history or self.history[-1]["timesteps"] != self.num_timesteps:
            self._evaluate()


def learner_hyper(algo: str, hyper: dict[str, Any], n_envs: int) -> dict[str, Any]:
    """The hyperparameters for ``n_envs`` environments collected side by side: PPO's rollout of ``n_steps``
    is split over them (n_steps / n_envs each: the same update size); SAC keeps one gradient step per
    environment step."""
    out = dict(hyper)
    if n_envs == 1:
        return out
    if algo in ("ppo", "grpo"):
        if out["n_steps"] % n_envs:
            raise ValueError(f"n_envs: {algo.upper()}'s n_steps {out['n_steps']} must split evenly over {n_envs} "
                             "environments")
        out["n_steps"] = out["n_steps"] // n_envs
    elif algo == "sac":
        out["gradient_steps"] = n_envs
    return out


def _task(task):
    """``task`` resolved (:func:`hr.task`), or None for PandaReach-v3."""
    from ..tasks import task as resolve

    t = resolve(task)
    return None if t.name == "PandaReach-v3" else t


def training_env(algo: str, n_envs: int, seed: int, sync_interval: int = 1, max_episode_steps: int = 50, task=None):
    """Where a controller trains: PandaReach-v3 (one environment), or ``n_envs`` of them side by side in
    :class:`hr.hybrid_env.HybridVecEnv` at ``sync_interval`` (N = 1 is plain PandaReach, step for step),
    seeded with ``seed``. Section 1's PPO and section 8's N = 1 are the same training this way. ``task``: another
    task's environment (:func:`hr.task`: one, on the simulator alone)."""
    t = None if task is None else _task(task)
    if t is not None:
        if n_envs != 1 or sync_interval != 1:
            raise ValueError(f"task: {t.name} trains in one environment on the simulator alone; got n_envs {n_envs}, "
                             f"sync_interval {sync_interval}")
        return t.make(max_episode_steps)
    if n_envs == 1 and sync_interval == 1:
        return make_env()  # the registered 50-step limit, as SB3 trains it
    if algo == "grpo":
        raise ValueError("n_envs: GRPO's grouped selection collects from one environment")
    return hybrid_venv(n_envs, sync_interval, seed, max_episode_steps)


def hybrid_venv(n_envs: int, sync_interval: int, seed: int, max_episode_steps: int = 50, simulator_extra_ms: float = 0.0):
    """:class:`hr.hybrid_env.HybridVecEnv` of ``n_envs`` members at ``sync_interval``, seeded with ``seed``;
    ``simulator_extra_ms`` > 0: every simulator step that much CPU dearer (:class:`hr.stepper.SlowedLayout`)."""
    from ..hybrid_env import HybridVecEnv
    from ..stepper import REACH, SlowedLayout

    layout = REACH if not simulator_extra_ms else SlowedLayout(REACH, simulator_extra_ms / 1e3)
    venv = HybridVecEnv(n_envs, sync_interval, None, max_episode_steps, layout=layout)
    venv.seed(seed)
    return venv


@dataclass
class TrainResult:
    model: BaseAlgorithm
    checkpoints: pd.DataFrame  # one row per checkpoint evaluation (empty when eval_freq = 0)
    snapshot: Snapshot | None = None  # the model after ``snapshot_at`` steps, if asked


def train(algo: str, hyper: dict[str, Any], timesteps: int, seed: int, *, eval_freq: int = 0,
          eval_episodes: int = 0, eval_seed: int = 0, eval_mode: str = "deterministic",
          max_episode_steps: int = 50, progress: Callable[[int, int], None] | None = None,
          stop_after_perfect: int = 0, n_envs: int = 1, snapshot_at: int = 0, task=None) -> TrainResult:
    """Train one controller. With ``eval_episodes`` > 0 the policy is evaluated every ``eval_freq`` steps
    (0: only at the end) and at the end, and the best evaluated checkpoint is returned; with
    ``stop_after_perfect`` > 0 training stops once that many checkpoints in a row solved every episode.
    ``n_envs`` > 1: PPO collects from that many environments side by side (:func:`training_env`).
    ``snapshot_at`` > 0: also the model after that many steps (:class:`Snapshot`; no early stop before it).
    ``progress``: called with (steps done, ``timesteps``) about 50 times as the training goes. ``task``: train and
    evaluate on another task (:func:`hr.task`, e.g. FetchReach-v4 on MuJoCo; SAC with ``her`` in ``hyper`` as the RL
    Zoo trains it); None: PandaReach-v3."""
    th.set_num_threads(1)
    env = training_env(algo, n_envs, seed, max_episode_steps=max_episode_steps, task=task)
    model = make_model(algo, learner_hyper(algo, hyper, n_envs), seed, env=env)
    clock = TrainingClock()
    callbacks: list[BaseCallback] = []
    if progress is not None:
        callbacks.append(Progress(progress, timesteps))
    snap = Snapshot(snapshot_at, clock) if snapshot_at > 0 else None
    if snap is not None:
        callbacks.append(snap)
    best = None
    if eval_episodes > 0:
        best = Checkpoints(eval_freq or timesteps + 1, eval_episodes, eval_seed, eval_mode, max_episode_steps,
                           stop_after_perfect, clock=clock, hold=snap, task=task)
        callbacks.append(best)
    model.learn(total_timesteps=timesteps, callback=CallbackList(callbacks) if callbacks else None)
    if best is not None and best.best_state is not None:
        model.policy.load_state_dict(th.load(io.BytesIO(best.best_state)))
    history = pd.DataFrame(best.history if best else [])
    return TrainResult(model, history, snap)
