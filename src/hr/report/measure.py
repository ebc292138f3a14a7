"""The experiments: each function runs one measurement on a controller and a world model and returns raw
rows as a frame. The report's sections only assemble jobs that call these, and tables from their results.

- section 3 (paper-faithful path): :func:`step_costs`, :func:`hybrid_timing`, :func:`hybrid_success`,
  :func:`frame_skip_episodes`, and :func:`as_ms`, the one renaming of component costs into the cost
  model's names (:func:`hr.cost_model.modeled_ms`);
- section 4 (fast engine): :func:`engine_timing`, :func:`engine_accuracy` on :data:`ENGINE_PATHS`;
- section 5 (fidelity): :func:`fidelity_study`, :func:`batched_drift`, :func:`ik_comparison`.
"""

from __future__ import annotations

import itertools
import time

import numpy as np
import pandas as pd

from .. import cost_model, engine, rollout, sync
from ..controllers.evaluation import policy_fn
from ..envs import make_env

ENGINE_PATHS = ("paper", "compiled", "batched")

# step_costs's component names -> the cost model's (hr.cost_model.modeled_ms): the one renaming
COMPONENT_MS = {"policy_call": "policy_ms", "simulator_step": "simulator_ms", "world_model_step": "world_model_ms",
                "synthetic_observation": "synthetic_observation_ms"}


def as_ms(medians) -> dict[str, float]:
    """Per-component costs (``component -> ms``, as :func:`step_costs` names them) in the cost
    model's names: ``policy_ms``, ``simulator_ms``, ``world_model_ms``, ``synthetic_observation_ms``."""
    return {COMPONENT_MS[k]: float(medians[k]) for k in COMPONENT_MS}




def hybrid_speedups(timing: pd.DataFrame) -> pd.DataFrame:
    """Mean and std of rollout runtime per (T, N) from :func:`hybrid_timing`'s rows; speedup = the mean
    runtime at N = 1 over the mean at N, at the same T."""
    df = timing[timing.method == "hybrid"]
    rows = []
    for horizon, sub in df.groupby("horizon"):
        base = sub[sub.interval == 1].runtime_ms.mean()
        for n, s in sub.groupby("interval"):
            rows.append({"horizon": int(horizon), "sync_interval": int(n), "runtime_ms_mean": s.runtime_ms.mean(),
                         "runtime_ms_std": s.runtime_ms.std(ddof=1), "runs": int(len(s)),
                         "speedup": base / s.runtime_ms.mean()})
    return pd.DataFrame(rows)


def step_costs(policy, model, samples: int, seed: int) -> pd.DataFrame:
    """Per-call cost of each component of a step, interleaved in rounds so load drifts hit all alike."""
    env = make_env(10 * samples + 10)
    obs, _ = env.reset(seed=seed)
    state = np.asarray(obs["observation"][:3], dtype=np.float64)
    action = np.clip(policy(obs), -1, 1)
    rows = []
    for r in range(5):
        t0 = time.perf_counter()
        for _ in range(samples):
            model.predict_delta(state, action)
        t1 = time.perf_counter()
        for _ in range(samples):
            env.step(action)
        t2 = time.perf_counter()
        for _ in range(samples):
            policy(obs)
        t3 = time.perf_counter()
        for _ in range(samples):
            rollout.synthetic_observation(obs, state)
        t4 = time.perf_counter()
        rows += [{"round": r, "component": c, "ms": dt / samples * 1e3} for c, dt in
                 (("world_model_step", t1 - t0), ("simulator_step", t2 - t1), ("policy_call", t3 - t2),
                  ("synthetic_observation", t4 - t3))]
        env.reset(seed=seed)
    return pd.DataFrame(rows)


def hybrid_timing(policy, model, horizons, sync_intervals, frame_skips, runs: int, seed: int,
                  statistics_interval: int | None = None, statistics_runs: int = 0) -> pd.DataFrame:
    """Wall time of whole rollouts (reset excluded), hybrid at every (T, N) and frame skip at every k
    (at the longest T); run r of every configuration uses seed + r, configurations interleaved per run.
    Then ``statistics_runs`` more rollouts at (the longest T, N = ``statistics_interval``), seeds following
    the runs', for the statistical comparison (method ``statistics``)."""
    env = make_env(max(horizons))
    rows = []
    for r in range(runs):
        for horizon, n in itertools.product(horizons, sync_intervals):
            start, _ = env.reset(seed=seed + r)  # resets are left out of the timing
            t0 = time.perf_counter()
            rollout.hybrid_rollout(env, policy, model, n, horizon, seed + r, record=False, start=start)
            rows.append({"method": "hybrid", "horizon": horizon, "interval": n, "run": r,
                         "runtime_ms": (time.perf_counter() - t0) * 1e3})
        for k in frame_skips:
            start, _ = env.reset(seed=seed + r)
            t0 = time.perf_counter()
            rollout.frame_skip_rollout(env, policy, k, max(horizons), seed + r, start=start)
            rows.append({"method": "frame_skip", "horizon": max(horizons), "interval": k, "run": r,
                         "runtime_ms": (time.perf_counter() - t0) * 1e3})
        # component costs between the runs, so the implied speedup sees the same machine load
        cost = step_costs(policy, model, samples=300, seed=seed + r).groupby("component")["ms"].median()
        rows += [{"method": "component", "horizon": 0, "interval": 0, "run": r, "component": k, "runtime_ms": v}
                 for k, v in cost.items()]
    rows += _statistics_runs(env, policy, model, max(horizons), statistics_interval, statistics_runs, seed + runs)
    return pd.DataFrame(rows)


def _statistics_runs(env, policy, model, horizon: int, interval, runs: int, seed: int) -> list[dict]:
    rows = []
    for r in range(runs if interval else 0):
        start, _ = env.reset(seed=seed + r)
        t0 = time.perf_counter()
        rollout.hybrid_rollout(env, policy, model, interval, horizon, seed + r, record=False, start=start)
        rows.append({"method": "statistics", "horizon": horizon, "interval": interval, "run": r,
                     "runtime_ms": (time.perf_counter() - t0) * 1e3})
    return rows


def hybrid_success(policy: engine.CompiledPolicy, model: engine.CompiledWorldModel, horizons, sync_intervals,
                   episodes: int, curve_episodes: int, reference_horizon: int, batch_size: int,
                   seed: int) -> dict[str, pd.DataFrame]:
    """Success, reward and final distance of hybrid rollouts at every (T, N), on the batched engine (episode
    i reset with seed + i; B rollouts at a time, :func:`hr.sync.fast_rollout`).

    Neither the schedule (step t real when t mod N == 0) nor the controller depends on T, so a rollout of T
    steps is the first T steps of a longer one: per N, ``episodes`` rollouts run to ``reference_horizon``
    and give every T up to it, and the first ``curve_episodes`` run to the longest T and give the longer
    ones. Returns ``success`` (one row per (T, N, episode); metrics on the observed state) and ``timing``
    (per N and run length: episodes, CPU and wall seconds of the rollouts, resets excluded; one thread).
    """
    from threadpoolctl import threadpool_limits

    short = sorted({int(h) for h in horizons if h <= reference_horizon} | {int(reference_horizon)})
    long = sorted(int(h) for h in horizons if h > reference_horizon)
    parts = [(int(reference_horizon), short, int(episodes))] + ([(long[-1], long, int(curve_episodes))] if long else [])
    envs = [make_env(max(p[0] for p in parts)) for _ in range(min(batch_size, max(p[2] for p in parts)))]
    rows, timing = [], []
    with threadpool_limits(limits=1):
        for n in sorted(sync_intervals):
            for length, hs, count in parts:
                cpu = wall = 0.0
                for lo in range(0, count, len(envs)):
                    chunk = [seed + i for i in range(lo, min(lo + len(envs), count))]
                    members = envs[:len(chunk)]
                    starts = engine.reset_batch(members, chunk)
                    c0, t0 = time.process_time(), time.perf_counter()
                    rec = sync.fast_rollout(members, policy, model, n, length, chunk, starts=starts)
                    cpu, wall = cpu + time.process_time() - c0, wall + time.perf_counter() - t0
                    for b, s in enumerate(chunk):
                        member = rec.member(b)
                        rows += [{"horizon": h, "sync_interval": n, "episode": s - seed, "seed": s,
                                  **member.prefix(h).summary()} for h in hs]
                timing.append({"sync_interval": n, "horizon": length, "episodes": count, "batch": len(envs),
                               "cpu_s": cpu, "wall_s": wall})
    success = pd.DataFrame(rows).sort_values(["horizon", "sync_interval", "episode"], kind="stable")
    return {"success": success.reset_index(drop=True), "success_timing": pd.DataFrame(timing)}


def frame_skip_episodes(policy, model, horizon: int, frame_skips, episodes: int, seed: int) -> pd.DataFrame:
    del model  # the baseline uses no world model
    env = make_env(horizon)
    rows = []
    for k in frame_skips:
        for i in range(episodes):
            rows.append({"frame_skip": k, "episode": i, "seed": seed + i,
                         **rollout.frame_skip_rollout(env, policy, k, horizon, seed + i)})
    return pd.DataFrame(rows)



def engine_timing(sb3, algo: str, model, sync_intervals, horizon: int, batch_size: int, runs: int, seed: int,
                   paths=ENGINE_PATHS) -> pd.DataFrame:
    """Wall time of whole rollouts (resets excluded) for every path and N, run r of every configuration
    interleaved; after each run, every path's component costs. One warm-up rollout per path first.
    Everything on one core: BLAS limited to one thread, as torch is."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return _engine_timing(sb3, algo, model, sync_intervals, horizon, batch_size, runs, seed, paths)


def _engine_timing(sb3, algo, model, sync_intervals, horizon, batch_size, runs, seed, paths) -> pd.DataFrame:
    unknown = set(paths) - set(ENGINE_PATHS)
    if unknown:
        raise ValueError(f"paths: unknown {sorted(unknown)}; allowed: {', '.join(ENGINE_PATHS)}")
    policy = policy_fn(sb3, algo)
    compiled, fast_model = engine.CompiledPolicy.from_sb3(sb3, algo), engine.CompiledWorldModel(model)
    paper_env = make_env(horizon)
    envs = [make_env(horizon) for _ in range(batch_size if "batched" in paths else 1)]
    intervals = sorted(sync_intervals)

    def run_paper(n, s):
        start, _ = paper_env.reset(seed=s)
        t0 = time.perf_counter()
        rollout.hybrid_rollout(paper_env, policy, model, n, horizon, s, record=False, start=start)
        return time.perf_counter() - t0

    def run_fast(members, n, s):
        member_seeds = [s * len(members) + i for i in range(len(members))]
        starts = engine.reset_batch(members, member_seeds)
        t0 = time.perf_counter()
        sync.fast_rollout(members, compiled, fast_model, n, horizon, member_seeds, starts=starts, record=False)
        return time.perf_counter() - t0

    timers = {"paper": run_paper, "compiled": lambda n, s: run_fast(envs[:1], n, s),
              "batched": lambda n, s: run_fast(envs, n, s)}
    for path in paths:  # warm-up: first calls pay for lazy initialization
        timers[path](max(intervals), seed)
    rows = []
    for r in range(runs):
        for path in paths:
            for n in intervals:
                rows.append({"kind": "rollout", "path": path, "sync_interval": n, "run": r,
                             "batch": len(envs) if path == "batched" else 1,
                             "runtime_ms": timers[path](n, seed + r) * 1e3})
        for path in paths:
            rows += [{"kind": "component", "path": path, "run": r, "component": k, "ms": v}
                     for k, v in _component_costs(path, policy, model, compiled, fast_model, envs, horizon,
                                                  seed + r).items()]
    return pd.DataFrame(rows)


def _component_costs(path, policy, model, compiled, fast_model, envs, horizon, seed) -> dict[str, float]:
    if path == "paper":
        return as_ms(step_costs(policy, model, samples=300, seed=seed).groupby("component")["ms"].median())
    members = envs[:1] if path == "compiled" else envs
    return cost_model.component_costs(members, compiled, fast_model, horizon,
                                  [seed * len(members) + i for i in range(len(members))])


def engine_accuracy(sb3, algo: str, model, sync_intervals, horizon: int, episodes: int, batch_size: int,
                     seed: int) -> pd.DataFrame:
    """Every path on the same seeds (episode i: seed + i): one row per (path, N, episode), the rollout's
    summary and its largest observed-position difference from the paper path's rollout of the same seed."""
    policy = policy_fn(sb3, algo)
    compiled, fast_model = engine.CompiledPolicy.from_sb3(sb3, algo), engine.CompiledWorldModel(model)
    env = make_env(horizon)
    envs = [make_env(horizon) for _ in range(min(batch_size, episodes))]
    rows = []
    for n in sorted(sync_intervals):
        ep_seeds = [seed + i for i in range(episodes)]
        records = {"paper": [rollout.hybrid_rollout(env, policy, model, n, horizon, s) for s in ep_seeds],
                   "compiled": [sync.fast_rollout(envs[:1], compiled, fast_model, n, horizon, [s]).member(0)
                                for s in ep_seeds], "batched": []}
        for lo in range(0, episodes, len(envs)):
            chunk = ep_seeds[lo:lo + len(envs)]
            batch = sync.fast_rollout(envs[:len(chunk)], compiled, fast_model, n, horizon, chunk)
            records["batched"] += [batch.member(b) for b in range(len(chunk))]
        for path, recs in records.items():
            for i, rec in enumerate(recs):
                diff = np.abs(rec.observed - records["paper"][i].observed).max()
                rows.append({"path": path, "sync_interval": n, "episode": i, "seed": ep_seeds[i], **rec.summary(),
                             "max_position_difference": float(diff)})
    return pd.DataFrame(rows)


def configuration_label(c: dict) -> str:
    if c["schedule"] == "fixed":
        return "simulator (N = 1)" if c["sync_interval"] == 1 else f"N = {c['sync_interval']}, {c['mode']}, {c['model']}"
    return f"adaptive tau = {c['tau']:g}, N_max = {c['sync_interval']}, {c['mode']}"


def fidelity_study(policy: engine.CompiledPolicy, models: dict[str, list], p: dict,
                   reuse: dict[str, pd.DataFrame] | None = None) -> dict[str, pd.DataFrame]:
    """Section 5's measurements for one controller: every configuration of ``p["configurations"]`` on the
    same episodes (batched, :func:`hr.sync.fast_rollout`; CPU and wall seconds per configuration, resets
    excluded), the IK placement comparison, and the open-loop drift of the ``paper`` and ``markov`` models.
    ``models``: compiled world models by name (``paper``, ``markov``, ``ensemble``: a list each).

    ``reuse``: section 3's success grid (:func:`hybrid_success`'s frames). A configuration of the paper's
    schedule (fixed N, reset, the paper's model) that it ran on the same episodes, horizon and batch is
    taken from there, rows and clock, instead of being run again: the same loop on the same seeds."""
    episodes, horizon = p["episodes"], p["horizon"]
    envs = [make_env(horizon) for _ in range(min(p["batch_size"], episodes))]
    ep_seeds = [p["seed"] + i for i in range(episodes)]
    rows, runs, placements = [], [], []
    for k, c in enumerate(p["configurations"]):
        found = _reused(reuse, c, p, len(envs))
        if found is not None:
            eps, clock = found
            rows += [{"configuration": k, **r} for r in eps.to_dict("records")]
            runs.append({"configuration": k, **c, "label": configuration_label(c), **clock, "reused": True})
            continue
        cpu = wall = 0.0
        for lo in range(0, episodes, len(envs)):
            chunk = ep_seeds[lo:lo + len(envs)]
            members = envs[:len(chunk)]
            starts = engine.reset_batch(members, chunk)
            c0, t0 = time.process_time(), time.perf_counter()
            rec = sync.fast_rollout(members, policy, models[c["model"]], c["sync_interval"], horizon, chunk,
                                    tau=c["tau"], mode=c["mode"], starts=starts)
            cpu, wall = cpu + time.process_time() - c0, wall + time.perf_counter() - t0
            for b, s in enumerate(chunk):
                summary = rec.member(b).summary()
                rows.append({"configuration": k, "episode": lo + b, "seed": s, **summary})
            placements += [{"configuration": k, "error_m": e, "ms": ms}
                           for e, ms in zip(rec.placement_error, rec.placement_ms)]
        runs.append({"configuration": k, **c, "label": configuration_label(c), "runtime_ms": wall * 1e3,
                     "cpu_s": cpu, "reused": False})
    ik = ik_comparison(envs[0], ep_seeds[0])
    drift = []
    for variant in ("paper", "markov"):
        d = batched_drift(policy, models[variant][0], p)
        drift += [{"model": variant, "step": t + 1, "drift_mean": float(d[:, t].mean()), "drift_std": float(d[:, t].std())}
                  for t in range(d.shape[1])]
    return {"episodes": pd.DataFrame(rows), "configurations": pd.DataFrame(runs),
            "placements": pd.DataFrame(placements, columns=["configuration", "error_m", "ms"]), "ik": ik,
            "drift": pd.DataFrame(drift)}


def _reused(reuse, c: dict, p: dict, batch: int):
    """(episode rows, clock) of configuration ``c`` from section 3's success grid, or None if it did not run
    exactly this (fixed N, reset, the paper's model; the same seeds, horizon, episode count and batch)."""
    if reuse is None or c["schedule"] != "fixed" or c["mode"] != "reset" or c["model"] != "paper":
        return None
    timing = reuse["success_timing"]
    t = timing[(timing.sync_interval == c["sync_interval"]) & (timing.horizon == p["horizon"])
               & (timing.episodes == p["episodes"]) & (timing.batch == batch)]
    if not len(t):
        return None
    s = reuse["success"]
    s = s[(s.sync_interval == c["sync_interval"]) & (s.horizon == p["horizon"])].sort_values("episode")
    if list(s.seed) != [p["seed"] + i for i in range(p["episodes"])]:
        return None
    eps = s.drop(columns=["horizon", "sync_interval"])
    return eps, {"runtime_ms": float(t.wall_s.iloc[0]) * 1e3, "cpu_s": float(t.cpu_s.iloc[0])}


def batched_drift(policy, model, p) -> np.ndarray:
    """Open-loop drift over ``p["drift_trials"]`` trials in batches of 16 (:func:`hr.sync.open_loop_drift`)."""
    trials = p["drift_trials"]
    envs = [make_env(p["drift_horizon"]) for _ in range(min(16, trials))]
    out = []
    for lo in range(0, trials, len(envs)):
        chunk = [p["drift_seed"] + i for i in range(lo, min(lo + len(envs), trials))]
        out.append(sync.open_loop_drift(envs[:len(chunk)], policy, model, p["drift_horizon"], chunk))
    return np.concatenate(out)


def ik_comparison(env, seed: int) -> pd.DataFrame:
    """panda-gym's IK call (PyBullet defaults) against the tuned one, on targets around the workspace."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    robot, sim = env.unwrapped.robot, env.unwrapped.sim
    start = robot.get_ee_position()
    targets = start + rng.uniform(-0.15, 0.15, (100, 3))
    rows = []
    for name, iterations, threshold in (("pybullet defaults (panda-gym)", 20, 1e-4),
                                        (f"{sync.IK_ITERATIONS} iterations, threshold {sync.IK_THRESHOLD:g}",
                                         sync.IK_ITERATIONS, sync.IK_THRESHOLD)):
        errors, ms = [], []
        for target in targets:
            env.reset(seed=seed)
            t0 = time.perf_counter()
            errors.append(sync.place(robot, sim, target, iterations, threshold))
            ms.append((time.perf_counter() - t0) * 1e3)
        rows.append({"ik": name, "targets": len(targets), "error_mm_mean": 1e3 * np.mean(errors),
                     "error_mm_p95": 1e3 * np.percentile(errors, 95), "error_mm_max": 1e3 * np.max(errors),
                     "ms_mean": float(np.mean(ms))})
    return pd.DataFrame(rows)
