"""One policy type for every loop: an SB3 model, a compiled policy or a callable, adapted here and nowhere else.

- :func:`as_callable`, for the reference loops (:mod:`hr.rollout`: observation dict -> action): a callable as
  it is; an SB3 model acting as the report's controllers act (PPO, A2C and SAC deterministically, hr's GRPO
  with its grouped candidate selection, :func:`hr.controllers.policy_fn`); a :class:`~hr.engine.CompiledPolicy`
  through its deterministic ``predict`` (a compiled GRPO with grouped selection draws its candidates from
  per-rollout streams that only the batched loop keeps: refused, pass the SB3 model instead).
- :func:`as_compiled`, for the batched loop (:func:`hr.sync.fast_rollout`): a CompiledPolicy as it is, an SB3
  model compiled (:meth:`~hr.engine.CompiledPolicy.from_sb3`, GRPO with grouped selection); a plain callable
  is refused, since the batched loop runs the network's weights as numpy.
"""

from __future__ import annotations

from typing import Any, Callable, Union

import numpy as np

from .engine import CompiledPolicy, algo_of

Policy = Union[Callable[[dict], np.ndarray], CompiledPolicy, Any]  # Any: an SB3 model (BaseAlgorithm)


def _is_sb3(policy: Any) -> bool:
    from stable_baselines3.common.base_class import BaseAlgorithm

    return isinstance(policy, BaseAlgorithm)


def as_callable(policy: Policy) -> Callable[[dict], np.ndarray]:
    """``policy`` as observation -> action (see the module docstring)."""
    if isinstance(policy, CompiledPolicy):
        if policy.grouped is not None:
            raise ValueError("policy: a compiled GRPO with grouped selection runs on the batched loop only "
                             "(hr.fast_rollout); give the reference loop the SB3 model")
        return lambda obs: policy.predict(obs)[0]
    if _is_sb3(policy):
        from .controllers.evaluation import policy_fn

        return policy_fn(policy, algo_of(policy))
    if callable(policy):
        return policy
    raise ValueError(f"policy: need an SB3 model, an hr.CompiledPolicy or a callable observation -> action, "
                     f"got {type(policy).__name__}")


def as_compiled(policy: Policy) -> CompiledPolicy:
    """``policy`` as the batched loop's :class:`~hr.engine.CompiledPolicy` (see the module docstring)."""
    if isinstance(policy, CompiledPolicy):
        return policy
    if _is_sb3(policy):
        return CompiledPolicy.from_sb3(policy)
    raise ValueError(f"policy: the batched loop needs an SB3 model or an hr.CompiledPolicy (it runs the network's "
                     f"weights as numpy), got {type(policy).__name__}; a callable runs on hr.hybrid_rollout")
