"""PPO, SAC and GRPO controllers: training, the GRPO extension of PPO, and the evaluation protocol.

Each name below loads its module on first use, so importing one of them (say the evaluation protocol's
``run_episodes``) does not load torch and Stable-Baselines3 for the others."""

from importlib import import_module
from typing import Any

_EXPORTS = {  # public name -> module
    "MODES": "evaluation", "policy_fn": "evaluation", "run_episodes": "evaluation", "summarize": "evaluation",
    "GRPO": "grpo", "GroupedMultiInputPolicy": "grpo", "score_candidates": "grpo", "select_top_k": "grpo",
    "ALGORITHMS": "training", "load_model": "training", "make_model": "training", "train": "training",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'hr.controllers' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
