"""What a hybrid rollout records, step by step (both loops: :mod:`hr.rollout` and :func:`hr.sync.fast_rollout`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import guards
from .envs import SUCCESS_THRESHOLD


@dataclass
class HybridRecord:
    """One hybrid rollout, step by step (t = 0..T-1; positions have T + 1 rows, row 0 the reset).

    ``observed`` is the position the controller sees (the simulator's after a real step, the model's after
    an imagined one); ``simulator`` is PyBullet's end-effector position, which only moves at real steps.
    Every metric below is measured on the observed state, as the paper does.
    """

    real: np.ndarray  # (T,) bool: step t was a simulator step
    observed: np.ndarray  # (T + 1, 3)
    simulator: np.ndarray  # (T + 1, 3)
    actions: np.ndarray  # (T, 3)
    rewards: np.ndarray  # (T,)
    goal: np.ndarray  # (3,)

    @property
    def distance(self) -> np.ndarray:
        """Goal distance of the observed state after each step, (T,)."""
        return np.linalg.norm(self.observed[1:] - self.goal, axis=1)

    def prefix(self, horizon: int) -> "HybridRecord":
        """The first ``horizon`` steps: the rollout of length ``horizon`` from the same start (neither the
        schedule nor the controller depends on the length)."""
        h = guards.positive_int("horizon", horizon)
        if h > len(self.real):
            raise ValueError(f"horizon: at most the rollout's {len(self.real)} steps, got {h}")
        return HybridRecord(self.real[:h], self.observed[:h + 1], self.simulator[:h + 1], self.actions[:h],
                            self.rewards[:h], self.goal)

    def coarse_summary(self, frame_skip: int) -> dict:
        """The coarse-timestep baseline's metrics (a rollout whose policy decided every ``frame_skip``-th step,
        every step real), as :func:`hr.rollout.frame_skip_rollout` gives them: success on the states the policy
        observes (after each block of k steps, the last block possibly shorter), ``any_time_success_every_step``
        on every simulator step, the return summed over every step."""
        d = self.distance
        ends = np.unique(np.r_[np.arange(frame_skip - 1, len(d), frame_skip), len(d) - 1])
        return {"any_time_success": bool((d[ends] < SUCCESS_THRESHOLD).any()),
                "any_time_success_every_step": bool((d < SUCCESS_THRESHOLD).any()),
                "final_state_success": bool(d[-1] < SUCCESS_THRESHOLD), "reward": float(self.rewards.sum()),
                "length": int(len(d)), "final_distance": float(d[-1]), "policy_calls": int(len(ends))}

    def summary(self) -> dict:
        """Any-time success (within 0.05 m at some step), final-state success (after the last step),
        return, length and final distance, all on the observed state; the simulator's final distance."""
        d = self.distance
        return {"any_time_success": bool((d < SUCCESS_THRESHOLD).any()),
                "final_state_success": bool(d[-1] < SUCCESS_THRESHOLD), "reward": float(self.rewards.sum()),
                "length": int(len(d)), "final_distance": float(d[-1]),
                "simulator_final_distance": float(np.linalg.norm(self.simulator[-1] - self.goal)),
                "simulator_steps": int(self.real.sum())}
