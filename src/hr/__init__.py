"""hr: hybrid rollout for robotic simulation.

A reproducible report of "Evaluating Hybrid Rollout for Efficient Robotic Simulation" and the library
behind it. The names below are the public API (``import hr``); each loads its module on first use, so
``import hr`` stays light, and it changes nothing in the process (no environment variable, no thread count).
The report's numbers are computed under ``hr.numerics.use()`` (MKL's portable branch, ATen pinned to AVX2):
a script that wants them calls it first thing, before torch loads (:mod:`hr.numerics`)::

    env = hr.make_env(100)
    record = hr.hybrid_rollout(env, policy, world_model, sync_interval=10, horizon=100, seed=0)
    fast = hr.fast_rollout([hr.make_env() for _ in range(8)], hr.CompiledPolicy.from_sb3(sb3_model),
                           hr.CompiledWorldModel(world_model), sync_interval=10, horizon=100, seeds=range(8))
    fetch = hr.task("FetchReach-v4")  # the same loops on MuJoCo
    fast = hr.fast_rollout([fetch.make() for _ in range(8)], fetch.policy, model, 10, 100, range(8), task=fetch)

The library's modules: ``tasks`` (a goal-conditioned task on any simulator, :func:`hr.task`: PandaReach-v3,
PandaPush-v3 and PandaReachJoints-v3 (``joints``: joint control, 7 actions) through ``panda``, the panda-gym / PyBullet
adapter, FetchReach-v4 and FetchPush-v4 through ``fetch``, the gymnasium-robotics / MuJoCo one), ``envs``
(PandaReach, non-finite guard), ``rollout`` (the reference loops: hybrid rollout, frame skip, drift, imagination),
``engine`` (compiled policies and world models, the batch helpers),
``stepper`` (the one batched step, :class:`hr.stepper.BatchStepper`, and the ``Layout`` of a task's state),
``sync`` (the one batched rollout, ``fast_rollout``, on the stepper: fixed and adaptive schedules, teleport
sync, ensembles), ``cost_model`` (step costs and the speedup they imply), ``hybrid_env`` and
``hybrid_training`` and ``model_refresh`` (hybrid rollout as a training environment, :class:`ModelRefresh`), ``world_model`` (the
one world-model family, paper, Markov and GRU-window inputs over a state of any width, its one fit loop on
:class:`hr.world_model.Transitions`, the :class:`DeltaModel` protocol), ``datasets`` (transitions),
``controllers`` (PPO, SAC, GRPO, the evaluation protocol), ``push`` and ``contact`` (PandaPush and its world
models), ``metrics``, ``guards`` (non-finite values, argument checks), ``numerics`` (the same numbers on every
CPU, opted into with :func:`hr.numerics.use`).

The report that regenerates the paper's tables (profiles, store, jobs, executor, pipeline, sections,
scorecard, plots, the driver, benchmarks) is the package :mod:`hr.report`, which imports the library and is
never imported by it; ``import hr`` does not load it.
"""

from importlib import import_module
from typing import Any

__version__ = "0.1.0"

_EXPORTS = {  # public name -> (module, attribute)
    "make_env": ("envs", "make_env"), "SUCCESS_THRESHOLD": ("envs", "SUCCESS_THRESHOLD"),
    "hybrid_rollout": ("rollout", "hybrid_rollout"), "frame_skip_rollout": ("rollout", "frame_skip_rollout"),
    "drift": ("rollout", "drift"), "imagination": ("rollout", "imagination"), "HybridRecord": ("records", "HybridRecord"),
    "WorldModel": ("world_model", "WorldModel"), "DeltaModel": ("world_model", "DeltaModel"),
    "fit_world_model": ("world_model", "fit"), "load_world_model": ("world_model", "load"),
    "save_world_model": ("world_model", "save"), "collect_transitions": ("datasets", "collect"),
    "Transitions": ("world_model", "Transitions"),
    "CompiledPolicy": ("engine", "CompiledPolicy"), "CompiledWorldModel": ("engine", "CompiledWorldModel"),
    "fast_rollout": ("sync", "fast_rollout"), "BatchRecord": ("engine", "BatchRecord"),
    "SyncRecord": ("sync", "SyncRecord"),
    "NonFiniteError": ("guards", "NonFiniteError"),
    "HybridReach": ("hybrid_env", "HybridReach"), "HybridVecEnv": ("hybrid_env", "HybridVecEnv"),
    "train_hybrid": ("hybrid_training", "train_hybrid"), "HybridTraining": ("hybrid_training", "HybridTraining"),
    "train_interleaved": ("hybrid_training", "train_interleaved"),
    "ModelRefresh": ("model_refresh", "ModelRefresh"),
    "task": ("tasks", "task"), "Task": ("tasks", "Task"), "TASK_NAMES": ("tasks", "TASK_NAMES"),
}
__all__ = sorted(_EXPORTS)


_MODULES = ("numerics",)  # modules reachable as attributes of ``hr`` (``hr.numerics.use()``), loaded on first use


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        module, attribute = _EXPORTS[name]
        value = getattr(import_module(f".{module}", __name__), attribute)
        globals()[name] = value
        return value
    if name in _MODULES:
        return import_module(f".{name}", __name__)
    raise AttributeError(f"module 'hr' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
