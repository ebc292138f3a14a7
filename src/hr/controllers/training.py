"""Training PPO, SAC and GRPO with Stable-Baselines3 on PandaReach-v3.

``make_model`` builds the SB3 model from plain hyperparameters, ``train`` runs it for a budget with two
optional callbacks: progress reports for the driver, and checkpoint selection (every ``eval_freq`` steps
the policy is evaluated on fixed episodes and the best one is kept, as the paper does for SAC and GRPO).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any

import pandas as pd
import torch as th
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger

from .. import progress
from ..envs import make_env
from .evaluation import run_episodes, summarize
from .grpo import GRPO

ALGORITHMS = {"ppo": PPO, "sac": SAC, "grpo": GRPO}


def make_model(algo: str, hyper: dict[str, Any], seed: int, env=None) -> BaseAlgorithm:
    """An untrained SB3 model with ``MultiInputPolicy`` on PandaReach-v3."""
    if algo not in ALGORITHMS:
        raise ValueError(f"algo: unknown controller {algo!r}; allowed: {', '.join(ALGORITHMS)}")
    env = env or make_env()
    model = ALGORITHMS[algo]("MultiInputPolicy", env, seed=seed, verbose=0, device="cpu", **hyper)
    # SB3's default logger makes an empty SB3-<date> folder under /tmp on every learn(); record in memory only
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def load_model(algo: str, path) -> BaseAlgorithm:
    """Load a saved controller; a corrupt or foreign file gives a one-line error."""
    try:
        model = ALGORITHMS[algo].load(str(path), device="cpu")
    except Exception as e:  # SB3 raises zipfile, pickle or key errors for damaged files
        raise ValueError(f"controller file {path}: cannot be loaded as {algo} ({type(e).__name__}: {e})") from None
    bad = [name for name, t in model.policy.state_dict().items() if t.is_floating_point() and not t.isfinite().all()]
    if bad:
        raise ValueError(f"controller file {path}: {len(bad)} parameter tensor(s) hold NaN or infinite values "
                         f"(first: {bad[0]}); refused")
    return model


class _Progress(BaseCallback):
    def __init__(self, stage: str, total: int):
        super().__init__()
        self.stage, self.total = stage, total
        self.every = max(total // 50, 1)

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0 or self.num_timesteps == self.total:
            progress.report(self.stage, self.num_timesteps, self.total)
        return True


class _BestCheckpoint(BaseCallback):
    """Evaluate every ``eval_freq`` steps (and at the end) and keep the best policy's parameters."""

    def __init__(self, eval_freq: int, episodes: int, seed: int, mode: str, max_episode_steps: int,
                 stop_after_perfect: int = 0):
        super().__init__()
        self.eval_freq, self.episodes, self.seed, self.mode = eval_freq, episodes, seed, mode
        self.stop_after_perfect = stop_after_perfect
        self.perfect_in_a_row = 0
        self.env = make_env(max_episode_steps)
        self.max_episode_steps = max_episode_steps
        self.history: list[dict[str, Any]] = []
        self.best_score: tuple[float, float] | None = None
        self.best_state: bytes | None = None

    def _evaluate(self) -> None:
        rng_state = th.get_rng_state()  # checkpoint evaluation must not change training's random stream
        s = summarize(run_episodes(self.model, self.mode, self.episodes, self.seed, self.max_episode_steps, self.env))
        th.set_rng_state(rng_state)
        score = (s["success_rate"], s["reward_mean"])
        better = self.best_score is None or score >= self.best_score  # ties: the later, more trained one
        self.history.append({"timesteps": self.num_timesteps, **s, "kept": better})
        self.perfect_in_a_row = self.perfect_in_a_row + 1 if s["success_rate"] >= 1.0 else 0
        if better:
            self.best_score = score
            buf = io.BytesIO()
            th.save(self.model.policy.state_dict(), buf)
            self.best_state = buf.getvalue()

    def _on_step(self) -> bool:
        if self.num_timesteps % self.eval_freq == 0:
            self._evaluate()
            if self.stop_after_perfect and self.perfect_in_a_row >= self.stop_after_perfect:
                return False  # every checkpoint episode solved this many times in a row: stop early
        return True

    def _on_training_end(self) -> None:
        if not self.history or self.history[-1]["timesteps"] != self.num_timesteps:
            self._evaluate()


@dataclass
class TrainResult:
    model: BaseAlgorithm
    checkpoints: pd.DataFrame  # one row per checkpoint evaluation (empty when eval_freq = 0)


def train(algo: str, hyper: dict[str, Any], timesteps: int, seed: int, *, eval_freq: int = 0,
          eval_episodes: int = 0, eval_seed: int = 0, eval_mode: str = "deterministic",
          max_episode_steps: int = 50, stage: str = "", stop_after_perfect: int = 0) -> TrainResult:
    """Train one controller. With ``eval_episodes`` > 0 the policy is evaluated every ``eval_freq`` steps
    (0: only at the end) and at the end, and the best evaluated checkpoint is returned; with
    ``stop_after_perfect`` > 0 training stops once that many checkpoints in a row solved every episode."""
    th.set_num_threads(1)
    model = make_model(algo, hyper, seed)
    callbacks: list[BaseCallback] = []
    if stage:
        callbacks.append(_Progress(stage, timesteps))
    best = None
    if eval_episodes > 0:
        best = _BestCheckpoint(eval_freq or timesteps + 1, eval_episodes, eval_seed, eval_mode, max_episode_steps,
                               stop_after_perfect)
        callbacks.append(best)
    model.learn(total_timesteps=timesteps, callback=CallbackList(callbacks) if callbacks else None)
    if best is not None and best.best_state is not None:
        model.policy.load_state_dict(th.load(io.BytesIO(best.best_state)))
    history = pd.DataFrame(best.history if best else [])
    return TrainResult(model, history)
