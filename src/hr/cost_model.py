"""The step-cost model: what each component of a hybrid step costs, and the speedup those costs imply.

:func:`component_costs` measures the fast engine's components for a batch (policy call, world-model call,
simulator step); :func:`modeled_ms` is the cost model, the one place it is written (every step pays a policy
call, real steps a simulator step, imagined ones a world-model step and, where it is separate, a synthetic
observation); :func:`implied_speedup` and :func:`speedup_cap` follow from it. Sections 3 and 4 set the measured
speedups beside the implied ones: their ratio is the Python around the components.
"""

from __future__ import annotations

import time
from typing import Mapping, Sequence

import numpy as np

from .engine import CompiledWorldModel, act, batch_start, clip, reset_batch
from .guards import finite_float, positive_int
from .policies import Policy, as_compiled
from .sync import fast_rollout, rollout_layout


def component_costs(envs: Sequence, policy: Policy, model: CompiledWorldModel, horizon: int,
                    seeds: Sequence[int], samples: int = 200, replayed: int = 4, task=None) -> dict[str, float]:
    """Per-step cost (ms) of each component of the fast engine for a batch of B = len(envs).

    ``policy_ms`` and ``world_model_ms``: one batched call, on the start observations. ``simulator_ms``:
    B simulator steps, measured by replaying the actions of a recorded N = 1 rollout on ``replayed``
    members from their resets (a step's cost depends on how the arm moves), scaled to B, through the task's
    layout as the batched loop steps it (``task``: as :func:`hr.sync.fast_rollout` takes it; None, PandaReach).
    Medians of 3 interleaved rounds."""
    batch = len(envs)
    layout = rollout_layout(task, envs)
    policy = as_compiled(policy, task)
    starts = reset_batch(envs, seeds)
    pv, goal, bias, noise, picks = batch_start(policy, starts, seeds, samples, layout.dtype)
    action = clip(policy.mean(pv, bias), -1.0, 1.0)
    position, velocity = pv[:, layout.positions], pv[:, layout.velocities]
    m = min(batch, replayed)
    recorded = fast_rollout(envs[:m], policy, model, 1, horizon, seeds[:m], task=task).actions  # (m, T, 3)
    sims = layout.handles(envs[:m])
    step = layout.real_step
    rounds: dict[str, list[float]] = {"policy_ms": [], "world_model_ms": [], "simulator_ms": []}
    for _ in range(3):
        t0 = time.perf_counter()
        for i in range(samples):
            act(policy, pv, bias, goal, noise, picks, i)
        t1 = time.perf_counter()
        for _ in range(samples):
            model.delta(position, velocity, action)
        t2 = time.perf_counter()
        reset_batch(envs[:m], seeds[:m])
        t3 = time.perf_counter()
        for t in range(horizon):
            for b, h in enumerate(sims):
                step(envs[b], *h, recorded[b, t])
        t4 = time.perf_counter()
        rounds["policy_ms"].append((t1 - t0) / samples * 1e3)
        rounds["world_model_ms"].append((t2 - t1) / samples * 1e3)
        rounds["simulator_ms"].append((t4 - t3) / (horizon * m) * batch * 1e3)
    return {k: float(np.median(v)) for k, v in rounds.items()}


COST_COMPONENTS = ("policy_ms", "simulator_ms", "world_model_ms")  # + synthetic_observation_ms where separate


def _checked_costs(costs: Mapping[str, float]) -> dict[str, float]:
    for name in COST_COMPONENTS:
        if name not in costs:
            raise ValueError(f"costs: needs {name} (have {', '.join(costs) or 'nothing'})")
        finite_float(f"costs[{name!r}]", costs[name], low=0.0)
    if costs["simulator_ms"] <= 0:
        raise ValueError(f"costs['simulator_ms']: must be > 0, got {costs['simulator_ms']!r}")
    try:  # absent, NaN or a reason ("not a separate step on this path"): inside the other components
        synthetic = float(costs.get("synthetic_observation_ms", 0.0))
    except (TypeError, ValueError):
        synthetic = 0.0
    synthetic = synthetic if np.isfinite(synthetic) else 0.0
    return {**{n: float(costs[n]) for n in COST_COMPONENTS}, "synthetic_observation_ms": synthetic}


def modeled_ms(costs: Mapping[str, float], horizon: int, sync_interval: int) -> tuple[float, float]:
    """The cost model, the one place it is written: (pure-simulator ms, hybrid ms) of a T-step rollout. Every
    step pays a policy call; real steps (ceil(T / N) of them) a simulator step; imagined ones a world-model
    step and, where it is a separate step, a synthetic observation (``synthetic_observation_ms``)."""
    horizon = positive_int("horizon", horizon)
    sync_interval = positive_int("sync_interval", sync_interval)
    c = _checked_costs(costs)
    real = -(-horizon // sync_interval)
    base = horizon * (c["policy_ms"] + c["simulator_ms"])
    hybrid = horizon * c["policy_ms"] + real * c["simulator_ms"] + (horizon - real) * (
        c["world_model_ms"] + c["synthetic_observation_ms"])
    return base, hybrid


def implied_speedup(costs: Mapping[str, float], horizon: int, sync_interval: int) -> float:
    """The speedup the component costs imply at (T, N) (:func:`modeled_ms`). The Python around the
    components is the rest that measured / implied shows."""
    base, hybrid = modeled_ms(costs, horizon, sync_interval)
    return base / hybrid


def speedup_cap(costs: Mapping[str, float]) -> float:
    """The implied speedup as N grows without bound: no simulator step at all."""
    c = _checked_costs(costs)
    return (c["policy_ms"] + c["simulator_ms"]) / (c["policy_ms"] + c["world_model_ms"] + c["synthetic_observation_ms"])


def step_costs(task_names: Sequence[str], steps: int = 50, rounds: int = 3, seed: int = 0) -> list[dict[str, float]]:
    """One simulator step of each task (ms), measured side by side in this process: ``env.step`` of the task's
    scripted controller's actions (the paper-faithful path's step, wrappers and all) and the task's layout's
    ``real_step`` replaying them (the batched loop's); per task an episode of ``steps`` from ``seed``, the tasks
    interleaved within each of ``rounds`` rounds, medians over rounds."""
    from .tasks import task as resolve

    steps, rounds = positive_int("steps", steps), positive_int("rounds", rounds)
    ts = [resolve(n) for n in task_names]
    envs = [t.make(steps) for t in ts]
    times: dict[str, dict[str, list[float]]] = {t.name: {"env_step_ms": [], "direct_step_ms": []} for t in ts}
    for _ in range(rounds):
        for t, env in zip(ts, envs):
            obs = env.reset(seed=seed)[0]
            actions, spent = [], 0.0
            for _ in range(steps):
                actions.append(t.controller(obs))
                c0 = time.perf_counter()
                obs = env.step(actions[-1])[0]
                spent += time.perf_counter() - c0
            times[t.name]["env_step_ms"].append(spent / steps * 1e3)
            env.reset(seed=seed)
            h = t.layout.handles([env])[0]
            c0 = time.perf_counter()
            for a in actions:
                t.layout.real_step(env, *h, np.asarray(a, np.float32)[:t.actions])
            times[t.name]["direct_step_ms"].append((time.perf_counter() - c0) / steps * 1e3)
    return [{"task": t.name, "simulator": t.simulator, **{k: float(np.median(v)) for k, v in times[t.name].items()}}
            for t in ts]
