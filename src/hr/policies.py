"""One policy type for every loop: an SB3 model, a compiled policy or a callable, adapted here and nowhere else.

- :func:`as_callable`, for the reference loops (:mod:`hr.rollout`: observation dict -> action): a callable as
  it is; an SB3 model acting as the report's controllers act (PPO, A2C and SAC deterministically, hr's GRPO
  with its grouped candidate selection, :func:`hr.controllers.policy_fn`); a :class:`~hr.engine.CompiledPolicy`
  through its deterministic ``predict`` (a compiled GRPO with grouped selection draws its candidates from
  per-rollout streams that only the batched loop keeps: refused, pass the SB3 model instead).
- :func:`as_compiled`, for the batched loop (:func:`hr.sync.fast_rollout`): a CompiledPolicy as it is, an SB3
  model compiled (:meth:`~hr.engine.CompiledPolicy.from_sb3`, GRPO with grouped selection); a plain callable
  is refused, since the batched loop runs the network's weights as numpy.

On another task than PandaReach (``task``: a name or :class:`hr.tasks.Task`), an SB3 model trained on that task's
environment acts through SB3's own network (:class:`~hr.engine.SB3BatchPolicy`: the compiled form folds
PandaReach's observation), and an actor with a 4th action for a gripper the task holds shut (Fetch's) has it
dropped: the loops act with the end effector's 3 values, and the task's environment takes them with the gripper at 0
(:meth:`hr.tasks.Task.env_action`), which its simulator ignores anyway.
"""

from __future__ import annotations

from typing import Any, Callable, Union

import numpy as np

from .engine import CompiledPolicy, algo_of

Policy = Union[Callable[[dict], np.ndarray], CompiledPolicy, Any]  # Any: an SB3 model (BaseAlgorithm)


def _is_sb3(policy: Any) -> bool:
    from stable_baselines3.common.base_class import BaseAlgorithm

    return isinstance(policy, BaseAlgorithm)


def _task_of(task):
    """The task a policy acts on, or None for PandaReach (the loops' default)."""
    if task is None:
        return None
    from .tasks import task as resolve

    t = resolve(task)
    return None if t.name == "PandaReach-v3" else t


def _gripper_dropped(model, t) -> bool:
    """Whether an SB3 actor on task ``t`` gives the 4th action of a blocked gripper (refused with one line if it gives
    neither 3 actions nor that)."""
    width = int(np.prod(getattr(model.action_space, "shape", None) or (0,)))
    actions = 3 if t is None else t.actions
    if width == actions:
        return False
    if t is not None and t.blocked_gripper and width == t.action_width:
        return True
    where = "PandaReach-v3" if t is None else t.name
    what = "the end effector's 3" if actions == 3 else f"{actions}"
    raise ValueError(f"policy: the actor gives {width} actions; {where} takes {what}"
                     + (f" (or its environment's {t.action_width} with the gripper blocked)" if t is not None and
                        t.blocked_gripper else ""))


def as_callable(policy: Policy, task=None) -> Callable[[dict], np.ndarray]:
    """``policy`` as observation -> action (see the module docstring); ``task``: where it acts (None: PandaReach)."""
    if isinstance(policy, CompiledPolicy):
        if policy.grouped is not None:
            raise ValueError("policy: a compiled GRPO with grouped selection runs on the batched loop only "
                             "(hr.fast_rollout); give the reference loop the SB3 model")
        def act(obs):  # a batch-shaped answer (CompiledPolicy's, SB3's) or one action (a task's scripted controller's)
            a = np.asarray(policy.predict(obs))
            return a[0] if a.ndim == 2 else a

        return act
    if _is_sb3(policy):
        from .controllers.evaluation import policy_fn

        act = policy_fn(policy, algo_of(policy))
        if _gripper_dropped(policy, _task_of(task)):
            return lambda obs: act(obs)[:3]
        return act
    if callable(policy):
        return policy
    raise ValueError(f"policy: need an SB3 model, an hr.CompiledPolicy or a callable observation -> action, "
                     f"got {type(policy).__name__}")


def as_compiled(policy: Policy, task=None) -> CompiledPolicy:
    """``policy`` as the batched loop's :class:`~hr.engine.CompiledPolicy` (see the module docstring); ``task``:
    where it acts (None: PandaReach)."""
    if isinstance(policy, CompiledPolicy):
        return policy
    if _is_sb3(policy):
        t = _task_of(task)
        if t is None:
            return CompiledPolicy.from_sb3(policy)
        from .engine import SB3BatchPolicy

        batched = SB3BatchPolicy(policy, blocked_gripper=_gripper_dropped(policy, t), actions=t.actions)
        batched.sb3 = policy  # as a compiled one: one row at a time where every step is real (hr.engine.arithmetic)
        return batched
    raise ValueError(f"policy: the batched loop needs an SB3 model or an hr.CompiledPolicy (it runs the network's "
                     f"weights as numpy), got {type(policy).__name__}; a callable runs on hr.hybrid_rollout")
