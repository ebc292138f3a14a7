"""The hybrid rollout benchmark: per-step costs, runtime and success against N, the coarse-timestep
baseline, statistics at N = 100 (paper, "Hybrid Rollout Performance").

The paper-faithful path: SB3 ``predict`` on every step (PPO, SAC deterministic; GRPO grouped), the world
model's batch-1 ``predict_delta`` on imagined steps, PyBullet on real steps, dictionary observations.

Artifacts (under ``data/<profile>/hybrid/``): ``<controller>-step_cost``, ``<controller>-timing``,
``<controller>-success``, ``<controller>-frame_skip``, each a CSV of raw measurements, upstream the
controller and its world model. Timing artifacts are measured with one torch thread, one core each (the
controllers' jobs side by side on the executor; every configuration a speedup compares is interleaved within
each run, so a neighbour slows both sides of the ratio alike).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats
from threadpoolctl import threadpool_limits

from ... import engine, rollout, sync
from ...controllers.evaluation import policy_fn
from ...cost_model import implied_speedup
from ...engine import CompiledPolicy, CompiledWorldModel
from ...envs import make_env
from .. import seeds
from ..context import Context
from ..jobs import (
    BATCHED_STEP_S,
    DIRECT_STEP_S,
    GYM_STEP_S,
    MODEL_STEP_S,
    PairJob,
    PairResults,
    Stage,
    by_pair,
)
from ..store import Artifact

VERSION = 5  # 2: frame skip also counts success at every simulator step; 3: timing runs carry component costs;
# 4: success on the batched engine (300 episodes at the reference horizon), statistics runs for the Welch test
# (the success job's trajectories.npz came with Success.record_intervals, which are in its key; since they also
# hold section 4's accuracy episodes, record_episodes is in the key too); 5: on the batched engine, N = 1 (and
# frame skip) runs a deterministic controller's own SB3 network one row at a time (hr.engine.arithmetic)


# --- the section's experiments: each runs one measurement and returns raw rows -----------------------------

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
                   seed: int, record_intervals=(), record_episodes: int = 0) -> dict:
    """Success, reward and final distance of hybrid rollouts at every (T, N), on the batched engine (episode
    i reset with seed + i; B rollouts at a time, :func:`hr.sync.fast_rollout`).

    Neither the schedule (step t real when t mod N == 0) nor the controller depends on T, so a rollout of T
    steps is the first T steps of a longer one: per N, ``episodes`` rollouts run to ``reference_horizon``
    and give every T up to it, and the first ``curve_episodes`` run to the longest T and give the longer
    ones. Returns ``success`` (one row per (T, N, episode); metrics on the observed state), ``timing``
    (per N and run length: episodes, CPU and wall seconds of the rollouts, resets excluded; one thread) and
    ``records``: {N: the :class:`hr.records.HybridRecord` of episodes 0..record_episodes-1 at the reference
    horizon} for every N of ``record_intervals`` (section 6's trajectory figures draw them; an N outside the
    grid runs only those episodes' batches, and gives no rows).
    """
    short = sorted({int(h) for h in horizons if h <= reference_horizon} | {int(reference_horizon)})
    long = sorted(int(h) for h in horizons if h > reference_horizon)
    parts = [(int(reference_horizon), short, int(episodes))] + ([(long[-1], long, int(curve_episodes))] if long else [])
    envs = [make_env(max(p[0] for p in parts)) for _ in range(min(batch_size, max(p[2] for p in parts)))]
    kept = min(int(record_episodes), int(episodes))
    graded = {int(n) for n in sync_intervals}
    records: dict[int, list] = {int(n): [] for n in record_intervals}
    rows, timing = [], []
    with threadpool_limits(limits=1):
        for n in sorted(graded | set(records)):
            for length, hs, count in parts:
                if n not in graded and length != reference_horizon:
                    continue
                cpu = wall = 0.0
                for lo in range(0, count if n in graded else kept, len(envs)):
                    chunk = [seed + i for i in range(lo, min(lo + len(envs), count))]
                    members = envs[:len(chunk)]
                    starts = engine.reset_batch(members, chunk)
                    c0, t0 = time.process_time(), time.perf_counter()
                    rec = sync.fast_rollout(members, policy, model, n, length, chunk, starts=starts)
                    cpu, wall = cpu + time.process_time() - c0, wall + time.perf_counter() - t0
                    if n in records and length == reference_horizon:
                        records[n] += [rec.member(b) for b in range(min(len(chunk), kept - lo))]
                    if n not in graded:
                        continue
                    for b, s in enumerate(chunk):
                        member = rec.member(b)
                        rows += [{"horizon": h, "sync_interval": n, "episode": s - seed, "seed": s,
                                  **member.prefix(h).summary()} for h in hs]
                if n in graded:
                    timing.append({"sync_interval": n, "horizon": length, "episodes": count, "batch": len(envs),
                                   "cpu_s": cpu, "wall_s": wall})
    success = pd.DataFrame(rows).sort_values(["horizon", "sync_interval", "episode"], kind="stable")
    return {"success": success.reset_index(drop=True), "success_timing": pd.DataFrame(timing), "records": records}


RECORD_FIELDS = ("real", "observed", "simulator", "actions", "rewards", "goal")


def save_records(records: dict[int, list], path) -> None:
    """``records`` ({N: [HybridRecord]}) as one ``.npz``: ``N{n}_{i}_{field}`` arrays."""
    np.savez_compressed(path, **{f"N{n}_{i}_{f}": getattr(r, f) for n, recs in records.items()
                                 for i, r in enumerate(recs) for f in RECORD_FIELDS})


def load_records(path, episodes: int | None = None) -> dict[int, list]:
    """What :func:`save_records` wrote, as {N: [HybridRecord]} in episode order; only the first ``episodes`` of
    each N where given (the others are not read)."""
    from ...records import HybridRecord

    with np.load(path) as z:
        keys = {tuple(int(x) for x in k[1:].split("_")[:2]) for k in z.files}
        keys = {(n, i) for n, i in keys if episodes is None or i < episodes}
        out: dict[int, list] = {}
        for n, i in sorted(keys):
            out.setdefault(n, []).append(HybridRecord(*(z[f"N{n}_{i}_{f}"] for f in RECORD_FIELDS)))
    return out


def frame_skip_episodes(policy: engine.CompiledPolicy, model: engine.CompiledWorldModel, horizon: int, frame_skips,
                        episodes: int, seed: int, batch_size: int, table_skip: int = 0,
                        table_episodes: int = 0) -> pd.DataFrame:
    """The coarse-timestep baseline (frame skip k: the policy every k-th step, the simulator every step) on the
    batched engine (:func:`hr.sync.fast_rollout` with ``frame_skip``; ``model`` is never called), ``episodes``
    per k from seed ``seed`` (episode i: seed + i), B = ``batch_size`` at a time; at k = ``table_skip``
    (Table 2's, a success rate the paper reports as a number) at least ``table_episodes``. One row per (k,
    episode), :meth:`hr.records.HybridRecord.coarse_summary` (the metrics of
    :func:`hr.rollout.frame_skip_rollout`, which the runtime figures time)."""
    counts = {int(k): max(int(episodes), int(table_episodes) if int(k) == int(table_skip) else 0) for k in frame_skips}
    envs = [make_env(horizon) for _ in range(min(int(batch_size), max(counts.values())))]
    rows = []
    with threadpool_limits(limits=1):
        for k, count in sorted(counts.items()):
            for lo in range(0, count, len(envs)):
                chunk = [seed + i for i in range(lo, min(lo + len(envs), count))]
                rec = sync.fast_rollout(envs[:len(chunk)], policy, model, 1, horizon, chunk, frame_skip=k)
                rows += [{"frame_skip": k, "episode": s - seed, "seed": s, **rec.member(b).coarse_summary(k)}
                         for b, s in enumerate(chunk)]
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class StepCost:
    """:func:`step_costs`'s parameters."""

    samples: int
    seed: int


@dataclass(frozen=True)
class Timing:
    """:func:`hybrid_timing`'s parameters: the paper-faithful runtimes (Figure 12, Table 2) and the Welch
    test's own runs at ``statistics_interval``."""

    horizons: tuple[int, ...]
    sync_intervals: tuple[int, ...]
    frame_skips: tuple[int, ...]
    runs: int
    seed: int
    statistics_interval: int
    statistics_runs: int


@dataclass(frozen=True)
class Success:
    """:func:`hybrid_success`'s parameters (section 5 reuses its reference-horizon rows: same seeds, same
    batch)."""

    horizons: tuple[int, ...]
    sync_intervals: tuple[int, ...]
    episodes: int
    curve_episodes: int
    reference_horizon: int
    batch_size: int
    seed: int
    record_intervals: tuple[int, ...] = ()  # section 6's trajectory figures: these N's first rollouts kept
    record_episodes: int = 0


@dataclass(frozen=True)
class FrameSkip:
    """:func:`frame_skip_episodes`'s parameters."""

    horizon: int
    frame_skips: tuple[int, ...]
    episodes: int
    seed: int
    batch_size: int = 1
    table_skip: int = 0  # Table 2's k (hybrid.comparison_interval): at least table_episodes there
    table_episodes: int = 0


KINDS = {"step_cost": StepCost, "timing": Timing, "success": Success, "frame_skip": FrameSkip}


@dataclass(frozen=True)
class HybridJob(PairJob, stage="hybrid", version=VERSION, kinds=KINDS):
    @property
    def cost(self) -> float:
        """Estimated core-seconds: simulator-priced steps for N = 1 and k = 1, cheaper ones otherwise; the
        success grid on the batched engine, where the simulator steps are what costs."""
        p, sim, cheap = self.params, GYM_STEP_S, MODEL_STEP_S
        if self.kind == "step_cost":
            return 5 * p.samples * (sim + 2 * cheap)
        if self.kind == "frame_skip":  # the batched engine: every step a simulator step, the policy every k-th
            table = max(p.table_episodes - p.episodes, 0) if p.table_skip in p.frame_skips else 0
            return (p.episodes * len(p.frame_skips) + table) * p.horizon * (DIRECT_STEP_S + BATCHED_STEP_S)
        horizons, intervals = p.horizons, p.sync_intervals
        if self.kind == "success":
            longest = max(horizons)
            steps = p.episodes * p.reference_horizon + (
                p.curve_episodes * longest if longest > p.reference_horizon else 0)
            return steps * sum(DIRECT_STEP_S / n + BATCHED_STEP_S for n in intervals)
        per = sum(sum(sim if n == 1 else cheap for n in intervals) * t for t in horizons)
        stats = p.statistics_runs * max(horizons) * (sim / p.statistics_interval + cheap)
        # calibration on the quick cold runs: the bare formula measured 1.16 (274065d) and 1.49 (af4d1a5)
        return 1.3 * (p.runs * (per + len(p.frame_skips) * max(horizons) * sim + 5 * 300 * (sim + 2 * cheap)) + stats)

    def build(self, folder):
        import torch

        torch.set_num_threads(1)
        if self.kind in ("success", "frame_skip"):  # the batched engine: the paper-faithful loop's numbers (section 4)
            policy = CompiledPolicy.from_sb3(self.load_sb3(), self.algo)
            model = CompiledWorldModel(self.load_world_model())
            if self.kind == "frame_skip":
                frame_skip_episodes(policy, model, **self.arguments).to_csv(folder / "frame_skip.csv", index=False)
                return {}
            frames = hybrid_success(policy, model, **self.arguments)
            save_records(frames.pop("records"), folder / "trajectories.npz")
            for name, df in frames.items():
                df.to_csv(folder / f"{name}.csv", index=False)
            return {}
        fn = {"step_cost": step_costs, "timing": hybrid_timing}[self.kind]
        fn(policy_fn(self.load_sb3(), self.algo), self.load_world_model(), **self.arguments).to_csv(
            folder / f"{self.kind}.csv", index=False)
        return {}


# --- the section ----------------------------------------------------------------------------------------


@dataclass
class HybridResults(PairResults):
    """Section 3's artifacts by (controller, kind)."""


def hybrid_jobs(ctx: Context, finals: dict[str, Artifact], models: dict[str, Artifact]
                ) -> tuple[list[HybridJob], list[HybridJob]]:
    """(untimed jobs, timed jobs): success and frame-skip runs, then the timing measurements."""
    cfg, h = ctx.cfg, ctx.cfg.hybrid
    names, job = HybridJob.factory(ctx, finals, models)

    timing_seed = seeds.episode_base(cfg, "timing")
    step_cost = StepCost(h.step_cost_samples, timing_seed)
    timing = Timing(tuple(sorted(h.timing_horizons)), tuple(sorted(h.sync_intervals)), tuple(sorted(h.frame_skips)),
                    h.timing_runs, timing_seed, h.statistics_interval, h.statistics_runs)
    # the rollouts kept whole: section 6's trajectory figures and section 4's accuracy check, whose batched path is
    # these very episodes (the same seeds, horizon and batches: computed once, here)
    success = Success(tuple(sorted(h.success_horizons)), tuple(sorted(h.success_sync_intervals)), h.success_episodes,
                      h.curve_episodes, h.reference_horizon, cfg.engine.batch_size, seeds.episode_base(cfg, "hybrid"),
                      tuple(sorted({*trajectory_intervals(cfg), timeline_interval(cfg), *cfg.engine.accuracy_intervals})),
                      max(h.trajectory_episodes, cfg.engine.accuracy_episodes))
    # Table 2's k at the success grid's count (the paper reports its success rate as a number); the other k at
    # hybrid.frame_skip_episodes
    frame_skip = FrameSkip(h.reference_horizon, tuple(sorted(h.frame_skips)), h.frame_skip_episodes,
                           seeds.episode_base(cfg, "frame_skip"), cfg.engine.batch_size, h.comparison_interval,
                           h.success_episodes)
    timed = [job(c, "step_cost", step_cost) for c in names] + [job(c, "timing", timing) for c in names]
    untimed = [job(c, "success", success) for c in names] + [job(c, "frame_skip", frame_skip) for c in names]
    return untimed, timed


def step_cost_table(res: HybridResults) -> pd.DataFrame:
    """``step_cost``: median per-call cost of each component, and simulator / world model."""
    rows = []
    for c in res.controllers:
        df = res.frame(c, "step_cost").groupby("component")["ms"]
        med, std = as_ms(df.median()), as_ms(df.std(ddof=0))
        rows.append({"controller": c, "world_model_ms": med["world_model_ms"], "world_model_ms_std": std["world_model_ms"],
                     "simulator_ms": med["simulator_ms"], "simulator_ms_std": std["simulator_ms"],
                     "policy_ms": med["policy_ms"], "synthetic_observation_ms": med["synthetic_observation_ms"],
                     "simulator_over_world_model": med["simulator_ms"] / med["world_model_ms"]})
    return pd.DataFrame(rows)


def runtime_table(res: HybridResults) -> pd.DataFrame:
    """``hybrid_runtime``: mean and std of rollout runtime per (controller, T, N); speedup against N = 1
    (:func:`hr.report.hybrid_speedups`)."""
    return pd.concat([hybrid_speedups(res.frame(c, "timing")).assign(controller=c) for c in res.controllers],
                     ignore_index=True)[["controller", "horizon", "sync_interval", "runtime_ms_mean", "runtime_ms_std",
                                         "runs", "speedup"]]


def success_table(res: HybridResults) -> pd.DataFrame:
    """``hybrid_success``: per (controller, T, N) over the episodes; metrics on the observed state."""
    rows = []
    for c in res.controllers:
        df = res.frame(c, "success")
        for (horizon, n), s in df.groupby(["horizon", "sync_interval"]):
            rows.append({"controller": c, "horizon": int(horizon), "sync_interval": int(n), "episodes": int(len(s)),
                         "any_time_success": s.any_time_success.mean(), "final_state_success": s.final_state_success.mean(),
                         "reward_mean": s.reward.mean(), "final_distance_mean": s.final_distance.mean(),
                         "final_distance_median": s.final_distance.median(),
                         "simulator_final_distance_mean": s.simulator_final_distance.mean()})
    return pd.DataFrame(rows)


def frame_skip_table(res: HybridResults) -> pd.DataFrame:
    rows = []
    for c in res.controllers:
        df = res.frame(c, "frame_skip")
        timing = res.frame(c, "timing")
        fs = timing[timing.method == "frame_skip"]
        base = fs[fs.interval == 1].runtime_ms.mean()
        for k, s in df.groupby("frame_skip"):
            t = fs[fs.interval == k].runtime_ms
            rows.append({"controller": c, "frame_skip": int(k), "episodes": int(len(s)),
                         "any_time_success": s.any_time_success.mean(),
                         "any_time_success_every_step": s.any_time_success_every_step.mean(),
                         "final_state_success": s.final_state_success.mean(),
                         "final_distance_mean": s.final_distance.mean(), "runtime_ms_mean": t.mean(),
                         "speedup": base / t.mean(), "timing_horizon": int(fs.horizon.iloc[0])})
    return pd.DataFrame(rows)


def table2(frame_skip: pd.DataFrame, success: pd.DataFrame, runtime: pd.DataFrame, interval: int,
           horizon: int) -> pd.DataFrame:
    """Table 2: coarse timestep at k = interval beside hybrid rollout at N = interval (speedups at the
    longest timing horizon; success is any-time success at the reference horizon)."""
    longest = runtime.horizon.max()
    success = success[success.horizon == horizon]
    rows = []
    for c in success.controller.unique():
        f = frame_skip[(frame_skip.controller == c) & (frame_skip.frame_skip == interval)]
        s = success[(success.controller == c) & (success.sync_interval == interval)]
        r = runtime[(runtime.controller == c) & (runtime.horizon == longest) & (runtime.sync_interval == interval)]
        if len(f):
            rows.append({"controller": c, "method": "coarse_timestep", "interval": interval,
                         "success_rate": float(f.any_time_success.iloc[0]), "speedup": float(f.speedup.iloc[0])})
        if len(s):
            rows.append({"controller": c, "method": "hybrid_rollout", "interval": interval,
                         "success_rate": float(s.any_time_success.iloc[0]),
                         "speedup": float(r.speedup.iloc[0]) if len(r) else float("nan")})
    return pd.DataFrame(rows)


def table5(success: pd.DataFrame, horizon: int, intervals=(10, 100)) -> pd.DataFrame:
    t = success[success.sync_interval.isin(intervals) & (success.horizon == horizon)]
    return t[["controller", "horizon", "sync_interval", "any_time_success", "final_state_success", "final_distance_mean",
              "final_distance_median"]].rename(columns={"sync_interval": "N"}).reset_index(drop=True)


def at_horizon(success: pd.DataFrame, horizon: int) -> pd.DataFrame:
    """The rows of a per-(T, N) table at one horizon T (the paper's reward and Table 5 are at one T)."""
    return success[success.horizon == horizon]


def table5_measured(t5: pd.DataFrame) -> pd.DataFrame:
    """Table 5 with the reference file's column names (``N`` is ``sync_interval`` there)."""
    return t5.rename(columns={"N": "sync_interval"})


def statistics_table(res: HybridResults, interval: int, horizon: int) -> pd.DataFrame:
    """Welch's t-test on runtime (longest timing T) and Mann-Whitney U on final distance (at ``horizon``),
    per controller pair, at N = ``interval``."""
    rows = []
    for a, b in itertools.combinations(res.controllers, 2):
        ta, tb = (_runtimes(res, c, interval) for c in (a, b))
        da, db = (_final_distances(res, c, interval, horizon) for c in (a, b))
        welch = stats.ttest_ind(ta, tb, equal_var=False) if min(len(ta), len(tb)) >= 2 else None
        mwu = stats.mannwhitneyu(da, db, alternative="two-sided") if min(len(da), len(db)) >= 1 else None
        rows.append({"pair": f"{a} vs {b}", "runtime_ms_a": float(np.mean(ta)), "runtime_ms_b": float(np.mean(tb)),
                     "welch_t": float(welch.statistic) if welch else float("nan"),
                     "welch_p": float(welch.pvalue) if welch else float("nan"),
                     "final_distance_median_a": float(np.median(da)), "final_distance_median_b": float(np.median(db)),
                     "mannwhitney_u": float(mwu.statistic) if mwu else float("nan"),
                     "mannwhitney_p": float(mwu.pvalue) if mwu else float("nan")})
    return pd.DataFrame(rows, columns=["pair", "runtime_ms_a", "runtime_ms_b", "welch_t", "welch_p",
                                       "final_distance_median_a", "final_distance_median_b", "mannwhitney_u",
                                       "mannwhitney_p"])


def _runtimes(res, c, interval):
    """Runtimes at N = ``interval`` and the longest timing T: the statistics runs, else the timing runs."""
    t = res.frame(c, "timing")
    t = t[t.interval == interval]
    t = t[t.method == "statistics"] if (t.method == "statistics").any() else t[t.method == "hybrid"]
    return t[t.horizon == t.horizon.max()].runtime_ms.to_numpy()


def _final_distances(res, c, interval, horizon):
    s = res.frame(c, "success")
    return s[(s.sync_interval == interval) & (s.horizon == horizon)].final_distance.to_numpy()


def timing_costs(res: HybridResults) -> pd.DataFrame:
    """Per-call component costs measured between the timing runs (median over runs), one row per controller,
    in the columns :func:`hr.cost_model.implied_speedup` reads."""
    rows = []
    for c in res.controllers:
        df = res.frame(c, "timing")
        med = df[df.method == "component"].groupby("component")["runtime_ms"].median()
        costs = as_ms(med)
        rows.append({"controller": c, **{k: costs[k] for k in ("policy_ms", "simulator_ms", "world_model_ms",
                                                               "synthetic_observation_ms")}})
    return pd.DataFrame(rows)


def measured_vs_implied(runtime: pd.DataFrame, costs: pd.DataFrame) -> pd.DataFrame:
    """Measured speedups beside those the component costs imply (``costs`` from :func:`timing_costs`)."""
    rows = []
    for _, r in runtime.iterrows():
        c = costs[costs.controller == r.controller].iloc[0]
        implied = implied_speedup(c.to_dict(), int(r.horizon), int(r.sync_interval))
        rows.append({"controller": r.controller, "horizon": r.horizon, "sync_interval": r.sync_interval,
                     "speedup": r.speedup, "implied_speedup": implied, "measured_over_implied": r.speedup / implied})
    return pd.DataFrame(rows)


def episodes(res: HybridResults, kind: str = "success") -> pd.DataFrame:
    """The raw per-episode rows of every controller, with a ``controller`` column."""
    return pd.concat([res.frame(c, kind).assign(controller=c) for c in res.controllers], ignore_index=True)


def trajectory_intervals(cfg) -> list[int]:
    """The N of the trajectory figures that fit the reference horizon."""
    return [n for n in cfg.hybrid.trajectory_intervals if n <= cfg.hybrid.reference_horizon]


def timeline_interval(cfg) -> int:
    """Figure 2's N, at most the reference horizon."""
    return min(cfg.hybrid.timeline_interval, cfg.hybrid.reference_horizon)


def trajectories(results: HybridResults, controller: str, episodes: int | None = None) -> dict[int, list]:
    """{N: [HybridRecord]}: the first ``episodes`` (all that were kept: None) of ``controller``'s success benchmark
    at the reference horizon, as its job kept them (``Success.record_intervals``, ``record_episodes``): section 6's
    trajectory figures draw the first ``hybrid.trajectory_episodes``."""
    return load_records(results.artifacts[(controller, "success")].file("trajectories.npz"), episodes)


# --- the section's stages (hr.report.pipeline walks them) -----------------------------------------------------------

STAGES: tuple[Stage, ...] = (
    Stage("hybrid_success", "03_hybrid_rollout", "hybrid success", ("controllers", "world_models"),
          lambda ctx, up: hybrid_jobs(ctx, up["controllers"].usable, up["world_models"][0])[0], by_pair),
    # the section's result (HybridResults): success and frame-skip runs, then the timings
    Stage("hybrid_timing", "03_hybrid_rollout", "hybrid timing", ("controllers", "world_models", "hybrid_success"),
          lambda ctx, up: hybrid_jobs(ctx, up["controllers"].usable, up["world_models"][0])[1],
          lambda ctx, jobs, arts, up: HybridResults({**up["hybrid_success"], **by_pair(ctx, jobs, arts, up)})),
)
