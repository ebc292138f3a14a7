"""GRPO: grouped candidate-action selection on top of SB3's PPO (paper eqs. 3-6).

At each decision K candidate actions are sampled from the stochastic actor, each is scored by eq. 5,

    score_i = -|| x + STEP_SCALE * a_i - g ||_2 - lambda * || a_i ||_2,

and one action is drawn uniformly among the top k. Only the executed action enters PPO's rollout buffer,
with its log-probability and value under the current policy, so PPO's objective, GAE and critic are
unchanged: the class below changes action *selection* only, by subclassing SB3's policy and algorithm.
Candidates are clipped to the action bounds before scoring, since the clipped action is what the
environment executes.

``predict(obs, deterministic=True)`` returns the actor mean ("deterministic" mode of the paper);
``predict(obs, deterministic=False)`` performs grouped selection ("grouped" mode), exactly as in training.
"""

from __future__ import annotations

from typing import Any

import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.policies import MultiInputActorCriticPolicy


def score_candidates(
    position: th.Tensor, goal: th.Tensor, candidates: th.Tensor, step_scale: float, action_penalty: float
) -> th.Tensor:
    """Eq. 5 for candidates ``(K, B, 3)`` at positions and goals ``(B, 3)``; returns ``(K, B)``."""
    predicted = position.unsqueeze(0) + step_scale * candidates  # eq. 6
    return -th.linalg.vector_norm(predicted - goal.unsqueeze(0), dim=-1) - action_penalty * th.linalg.vector_norm(
        candidates, dim=-1
    )


def select_top_k(scores: th.Tensor, top_k: int, generator: th.Generator | None = None) -> th.Tensor:
    """For scores ``(K, B)``, the index (B,) of one candidate drawn uniformly among the ``top_k`` best."""
    best = th.topk(scores, top_k, dim=0).indices  # (top_k, B)
    pick = th.randint(top_k, (scores.shape[1],), generator=generator, device=scores.device)
    return best.gather(0, pick.unsqueeze(0)).squeeze(0)


class GroupedMultiInputPolicy(MultiInputActorCriticPolicy):
    """SB3's MultiInputPolicy whose stochastic action is the grouped selection."""

    def __init__(self, *args: Any, group_size: int = 16, top_k: int = 3, step_scale: float = 0.05,
                 action_penalty: float = 0.0, **kwargs: Any):
        self.group_size = int(group_size)
        self.top_k = int(top_k)
        self.step_scale = float(step_scale)
        self.action_penalty = float(action_penalty)
        super().__init__(*args, **kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(group_size=self.group_size, top_k=self.top_k, step_scale=self.step_scale,
                    action_penalty=self.action_penalty)
        return data

    def grouped_actions(self, distribution: Any, obs: dict[str, th.Tensor]) -> th.Tensor:
        candidates = distribution.distribution.sample((self.group_size,))  # (K, B, 3), unclipped
        low = th.as_tensor(self.action_space.low, device=candidates.device)
        high = th.as_tensor(self.action_space.high, device=candidates.device)
        executed = th.clamp(candidates, low, high)
        scores = score_candidates(obs["observation"][:, :3], obs["desired_goal"], executed, self.step_scale,
                                  self.action_penalty)
        index = select_top_k(scores, self.top_k)
        return candidates[index, th.arange(candidates.shape[1], device=candidates.device)]

    def forward(self, obs: dict[str, th.Tensor], deterministic: bool = False):
        distribution = self.get_distribution(obs)
        values = self.predict_values(obs)
        if deterministic:
            actions = distribution.get_actions(deterministic=True)
        else:
            actions = self.grouped_actions(distribution, obs)
        log_prob = distribution.log_prob(actions)  # of the executed action, under the current policy
        return actions.reshape((-1, *self.action_space.shape)), values, log_prob

    def _predict(self, observation: dict[str, th.Tensor], deterministic: bool = False) -> th.Tensor:
        distribution = self.get_distribution(observation)
        if deterministic:
            return distribution.get_actions(deterministic=True)
        return self.grouped_actions(distribution, observation)


class GRPO(PPO):
    """PPO whose action selection is grouped (paper section "GRPO Hyperparameter Selection")."""

    policy_aliases = {**PPO.policy_aliases, "MultiInputPolicy": GroupedMultiInputPolicy}

    def __init__(self, policy: Any, env: Any, group_size: int = 16, top_k: int = 3, step_scale: float = 0.05,
                 action_penalty: float = 0.0, policy_kwargs: dict | None = None, **kwargs: Any):
        if not 1 <= top_k <= group_size:
            raise ValueError(f"top_k: must be in [1, group_size={group_size}], got {top_k}")
        policy_kwargs = dict(policy_kwargs or {})
        policy_kwargs.update(group_size=group_size, top_k=top_k, step_scale=step_scale, action_penalty=action_penalty)
        super().__init__(policy, env, policy_kwargs=policy_kwargs, **kwargs)
