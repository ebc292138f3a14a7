"""Beyond the paper: the fast hybrid rollout engine against the paper-faithful one (report section 4).

Three paths, each with its own pure-simulator baseline measured the same way (N = 1), in one process:

- ``paper``: :func:`hr.rollout.hybrid_rollout` with SB3 ``predict`` every step (section 3's path);
- ``compiled``: :func:`hr.sync.fast_rollout` on one rollout (numpy actor and world model);
- ``batched``: :func:`hr.sync.fast_rollout` on B rollouts at once; speedup against B pure-simulator
  rollouts run the same way; env-steps/s counts all B.

The timings run the compiled arithmetic at every N, N = 1 included (``arithmetic="compiled"``: the compiled
engine's speed against its own pure-simulator baseline). The accuracy check runs the fast paths as the report's
numbers are computed (``arithmetic="auto"``): at N = 1, where every step is real, a deterministic controller runs
SB3's own network one row at a time, so there the fast paths must equal the paper path bit for bit (its rows
show a position difference of 0), and at N > 1 the compiled policy and world model.

Each path's measured speedup is set beside the speedup its component costs imply (``hr.engine`` and
``hr.report.sections.hybrid`` cost models), and an accuracy check runs all three paths on the same seeds.

Artifacts (under ``data/<profile>/engine/``): ``<controller>-timing`` and ``<controller>-accuracy``,
CSVs of raw measurements, upstream the controller and its world model.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ... import cost_model, engine, rollout, sync
from ...controllers.evaluation import policy_fn
from ...envs import make_env
from .. import seeds
from ..context import Context
from ..jobs import DIRECT_STEP_S, PairJob, PairResults, Stage, algo_of_controller, by_pair
from ..store import Artifact
from . import fidelity
from .hybrid import as_ms, step_costs

# --- the section's experiments: each runs one measurement and returns raw rows -----------------------------

ENGINE_PATHS = ("paper", "compiled", "batched")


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
        sync.fast_rollout(members, compiled, fast_model, n, horizon, member_seeds, starts=starts, record=False,
                          arithmetic="compiled")  # the compiled engine's speed, its N = 1 baseline included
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


def in_batches(envs, policy, model, n: int, horizon: int, seeds, arithmetic: str = "auto") -> list:
    """The batched loop over ``seeds`` in batches of ``len(envs)`` from the first seed (as section 3's success
    benchmark batches them): one rollout per seed, in order (``arithmetic``: :func:`hr.engine.arithmetic`)."""
    seeds, out = list(seeds), []
    for lo in range(0, len(seeds), len(envs)):
        chunk = seeds[lo:lo + len(envs)]
        batch = sync.fast_rollout(envs[:len(chunk)], policy, model, n, horizon, chunk, arithmetic=arithmetic)
        out += [batch.member(b) for b in range(len(chunk))]
    return out


def engine_accuracy(sb3, algo: str, model, sync_intervals, horizon: int, episodes: int, batch_size: int,
                     seed: int, batched: dict[int, list] | None = None, arithmetic: str = "auto") -> pd.DataFrame:
    """Every path on the same seeds (episode i: seed + i): one row per (path, N, episode), the rollout's
    summary and its largest observed-position difference from the paper path's rollout of the same seed.

    ``batched``: the batched path's rollouts, {N: [HybridRecord of episode 0, 1, ...]}, where they were run already
    (section 3's success benchmark keeps them: the same seeds, horizon and batches, :func:`batched_from_success`);
    else they are run here, ``batch_size`` at a time. ``arithmetic``: the fast paths' (:func:`hr.engine.arithmetic`;
    ``compiled`` runs the compiled policy at N = 1 too, as ``python -m hr.report.bench verdicts --arithmetic compiled``
    does to count what it would change there)."""
    compiled = engine.CompiledPolicy.from_sb3(sb3, algo)
    engine.arithmetic(compiled, arithmetic, False)  # a bad name: refused before any rollout
    if batched and arithmetic != "auto":
        raise ValueError(f"batched: section 3's rollouts ran with arithmetic 'auto', not {arithmetic!r}")
    policy, fast_model = policy_fn(sb3, algo), engine.CompiledWorldModel(model)
    env = make_env(horizon)
    envs = [make_env(horizon) for _ in range(min(batch_size, episodes))]
    rows = []
    for n in sorted(sync_intervals):
        ep_seeds = [seed + i for i in range(episodes)]
        records = {"paper": [rollout.hybrid_rollout(env, policy, model, n, horizon, s) for s in ep_seeds],
                   "compiled": [sync.fast_rollout(envs[:1], compiled, fast_model, n, horizon, [s],
                                                  arithmetic=arithmetic).member(0)
                                for s in ep_seeds], "batched": list((batched or {}).get(n, []))[:episodes]}
        if len(records["batched"]) not in (0, episodes) or any(len(r.real) != horizon for r in records["batched"]):
            raise ValueError(f"batched: {len(records['batched'])} rollouts at N = {n}, need {episodes} of {horizon} "
                             "steps or none")
        if not records["batched"]:
            records["batched"] = in_batches(envs, compiled, fast_model, n, horizon, ep_seeds, arithmetic)
        for path, recs in records.items():
            for i, rec in enumerate(recs):
                rows.append({"path": path, "sync_interval": n, "episode": i, "seed": ep_seeds[i], **rec.summary(),
                             **divergence(rec.observed, records["paper"][i].observed)})
    return pd.DataFrame(rows)


def divergence(observed: np.ndarray, paper: np.ndarray) -> dict:
    """How a trajectory moved away from the paper path's on the same seed, step by step (rows: the observed
    position after each step, row 0 the reset): the largest difference, the first step at which the two differ
    at all and by how much there (float32 rounding of a position near 0.5 m is about 3e-8 m), and the first
    step at which they are more than 1 mm apart (-1: never)."""
    per_step = np.abs(np.asarray(observed, float) - np.asarray(paper, float)).max(axis=1)
    differs, apart = np.flatnonzero(per_step > 0), np.flatnonzero(per_step > 1e-3)
    first = int(differs[0]) if len(differs) else -1
    return {"max_position_difference": float(per_step.max()), "first_differing_step": first,
            "first_difference": float(per_step[first]) if first >= 0 else 0.0,
            "first_step_over_1mm": int(apart[0]) if len(apart) else -1}


@dataclass(frozen=True)
class EngineTiming:
    """:func:`engine_timing`'s parameters: every path's rollouts at each N, ``runs`` times."""

    sync_intervals: tuple[int, ...]
    horizon: int
    batch_size: int
    runs: int
    seed: int


@dataclass(frozen=True)
class EngineAccuracy:
    """:func:`engine_accuracy`'s parameters: every path on the same ``episodes`` seeds at each N."""

    sync_intervals: tuple[int, ...]
    horizon: int
    episodes: int
    batch_size: int
    seed: int


VERSION = 3  # 2: the accuracy rows say where each trajectory began to differ (divergence); 3: N = 1 on SB3 rows
KINDS = {"timing": EngineTiming, "accuracy": EngineAccuracy}
PATHS = ENGINE_PATHS
TARGETS = {"compiled": 25.0, "batched": 50.0}  # speedup at N = 100, T = 500 (issue: the fast engine)
TARGET_BATCH = 64  # the batched target is defined for B = 64
RATIO_TARGET = 0.8


def batched_from_success(success: Artifact, p: EngineAccuracy) -> dict[int, list] | None:
    """The batched path's rollouts for the accuracy check ``p`` from section 3's success benchmark (``success``:
    its artifact), {N: the first ``p.episodes`` records}, where that benchmark kept them (its parameters: the
    check's first seed and horizon, every N of the check among those kept, at least that many episodes); else
    None. They are the rollouts section 3 reports, in the batches it ran them in (``engine.batch_size`` at a
    time from the first seed, as the check would run them, but for a last partial batch of its own)."""
    from .hybrid import load_records

    kept = success.manifest["params"]
    if (kept["seed"] != p.seed or kept["reference_horizon"] != p.horizon
            or not set(p.sync_intervals) <= set(kept["record_intervals"])
            or min(kept["record_episodes"], kept["episodes"]) < p.episodes):
        return None
    records = load_records(success.file("trajectories.npz"), p.episodes)
    return {n: records[n] for n in p.sync_intervals}


@dataclass(frozen=True)
class EngineJob(PairJob, stage="engine", version=VERSION, kinds=KINDS):
    success: Artifact | None = None  # accuracy: section 3's success benchmark, whose kept rollouts are its batched path

    @property
    def spec(self):
        spec = super().spec
        if self.success is None:
            return spec
        return dataclasses.replace(spec, upstream={**spec.upstream, "success": self.success})

    @property
    def cost(self) -> float:
        """Estimated core-seconds: simulator steps dominate (about 1.2 ms each), N = 1 of each path."""
        p, sim = self.params, DIRECT_STEP_S
        # calibration on the quick cold runs (measured CPU over the bare formula): timing 1.40 (274065d) and 1.60
        # (af4d1a5), accuracy 1.56 and 1.41: the simulator steps of two workers side by side cost more than the
        # step measured alone, and the paper path's per-step work is not in the formula
        if self.kind == "timing":
            steps = p.horizon * sum(1 / n for n in p.sync_intervals)
            return 1.5 * p.runs * sim * (steps * (2 + p.batch_size) + 3 * p.horizon * 5)
        paths = 3 if self.success is None else 2  # the batched path taken from section 3 costs nothing here
        return 1.45 * p.episodes * p.horizon * sim * paths * sum(max(1 / n, 0.3) for n in p.sync_intervals)

    def build(self, folder):
        import torch

        torch.set_num_threads(1)
        if self.kind == "timing":
            df = engine_timing(self.load_sb3(), self.algo, self.load_world_model(), **self.arguments)
        else:
            batched = batched_from_success(self.success, self.params) if self.success is not None else None
            df = engine_accuracy(self.load_sb3(), self.algo, self.load_world_model(), **self.arguments,
                                 batched=batched)
        df.to_csv(folder / f"{self.kind}.csv", index=False)
        return {}


# --- the section ----------------------------------------------------------------------------------------


@dataclass
class EngineResults(PairResults):
    """Section 4's artifacts by (controller, kind), and the timing horizon."""

    horizon: int = 0


def engine_jobs(ctx: Context, finals: dict[str, Artifact], models: dict[str, Artifact],
                success: dict[str, Artifact] | None = None) -> tuple[list[EngineJob], list[EngineJob]]:
    """(accuracy jobs, timing jobs). Accuracy uses the seeds of section 3's success runs; ``success``: their
    artifacts by controller, whose kept rollouts are the accuracy check's batched path where they match
    (:func:`batched_from_success`)."""
    cfg, e = ctx.cfg, ctx.cfg.engine
    names, plain = EngineJob.factory(ctx, finals, models)
    success = success or {}

    def job(c, kind, params):
        made = plain(c, kind, params)
        return dataclasses.replace(made, success=success.get(c)) if kind == "accuracy" else made

    accuracy = EngineAccuracy(tuple(sorted(e.accuracy_intervals)), cfg.hybrid.reference_horizon, e.accuracy_episodes,
                              e.batch_size, seeds.episode_base(cfg, "hybrid"))
    timing = EngineTiming(tuple(sorted(e.sync_intervals)), e.horizon, e.batch_size, e.timing_runs,
                          seeds.episode_base(cfg, "engine"))
    return [job(c, "accuracy", accuracy) for c in names], [job(c, "timing", timing) for c in names]


def cost_table(timing: dict[str, pd.DataFrame], horizon: int) -> pd.DataFrame:
    """``engine_costs``: per path, the median component costs over runs (ms per step, all B for the
    simulator), and the rest: measured ms per step minus the components, at N = 1 and at the largest N.
    ``timing``: each controller's :func:`measure_timing` frame."""
    rows = []
    for c, df in timing.items():
        comp, roll = df[df.kind == "component"], df[df.kind == "rollout"]
        for path, sub in comp.groupby("path", sort=False):
            costs = sub.groupby("component")["ms"].median().to_dict()
            r = roll[roll.path == path]
            n_max = int(r.sync_interval.max())
            row = {"controller": c, "path": path, "batch": int(r.batch.iloc[0]), **costs}
            for n in (1, n_max):
                step_ms = r[r.sync_interval == n].runtime_ms.mean() / horizon
                row[f"measured_ms_per_step_N{n}"] = step_ms
                row[f"rest_ms_per_step_N{n}"] = step_ms - cost_model.modeled_ms(costs, horizon, n)[1] / horizon
            rows.append(row)
    out = pd.DataFrame(rows)
    if "synthetic_observation_ms" in out:  # the compiled paths build observations inside the loop
        out["synthetic_observation_ms"] = out["synthetic_observation_ms"].astype(object).where(
            out["synthetic_observation_ms"].notna(), "not a separate step on this path (in rest)")
    return out


def speedup_table(timing: dict[str, pd.DataFrame], horizon: int) -> pd.DataFrame:
    """``engine_speedup``: per (controller, path, N) runtime mean +- std, speedup against the path's own
    N = 1, the implied speedup, measured / implied, and env-steps per second (all B rollouts)."""
    costs = cost_table(timing, horizon)
    rows = []
    for c, df in timing.items():
        roll = df[df.kind == "rollout"]
        for path, sub in roll.groupby("path", sort=False):
            pc = costs[(costs.controller == c) & (costs.path == path)].iloc[0].to_dict()
            base = sub[sub.sync_interval == 1].runtime_ms.mean()
            for n, s in sub.groupby("sync_interval"):
                speed = base / s.runtime_ms.mean()
                imp = cost_model.implied_speedup(pc, horizon, int(n))
                rows.append({"controller": c, "path": path, "batch": int(s.batch.iloc[0]), "horizon": horizon,
                             "sync_interval": int(n), "runtime_ms_mean": s.runtime_ms.mean(),
                             "runtime_ms_std": s.runtime_ms.std(ddof=1) if len(s) > 1 else "one run: no spread",
                             "runs": int(len(s)), "speedup": speed, "implied_speedup": imp,
                             "measured_over_implied": speed / imp,
                             "env_steps_per_s": s.batch.iloc[0] * horizon / (s.runtime_ms.mean() / 1e3)})
    return pd.DataFrame(rows)


def targets_table(speedup: pd.DataFrame, at: int = 100) -> pd.DataFrame:
    """The issue's targets at N = ``at`` (T = 500): speedup and measured / implied, each "met", "not met" or
    "not assessed" with the reason (a target for another batch size, or N = ``at`` not measured); never an
    empty cell."""
    rows = []
    for (c, path), s in speedup.groupby(["controller", "path"], sort=False):
        r = s[s.sync_interval == at]
        target = TARGETS.get(path)
        batch = int(s.batch.iloc[0])
        if not len(r):
            why = f"not assessed: this profile does not measure N = {at}"
            rows.append({"controller": c, "path": path, "batch": batch, "sync_interval": at,
                         "horizon": int(s.horizon.iloc[0]), "speedup": "not measured",
                         "speedup_target": target if target is not None else "none",
                         "speedup_met": why, "measured_over_implied": "not measured",
                         "measured_over_implied_target": RATIO_TARGET, "measured_over_implied_met": why})
            continue
        measured, ratio = float(r.speedup.iloc[0]), float(r.measured_over_implied.iloc[0])
        if target is None:
            target, met = "none", "no target for this path (the paper-faithful path is the baseline)"
        elif path == "batched" and batch != TARGET_BATCH:
            met = (f"not assessed: the target is for B = {TARGET_BATCH}; this profile runs B = {batch} "
                   "(python -m hr.report.bench engine runs 64)")
        else:
            met = "met" if measured >= target else "not met"
        rows.append({"controller": c, "path": path, "batch": batch, "sync_interval": at, "horizon": int(s.horizon.iloc[0]),
                     "speedup": measured, "speedup_target": target, "speedup_met": met,
                     "measured_over_implied": ratio, "measured_over_implied_target": RATIO_TARGET,
                     "measured_over_implied_met": "met" if ratio >= RATIO_TARGET else "not met"})
    return pd.DataFrame(rows)


VERDICTS = ("any_time_success", "final_state_success")


def split_changes(df: pd.DataFrame, n: int, path_rows: pd.DataFrame) -> dict[str, tuple[int, int]]:
    """Per verdict (:data:`VERDICTS`), the episodes of ``path_rows`` (one path's episodes at N = ``n`` of an
    :func:`engine_accuracy` frame ``df``) whose verdict differs from the paper path's episode of the same seed, as
    (lost, gained): a success on the paper path and not on this one, and the reverse."""
    paper = df[(df.sync_interval == n) & (df.path == "paper")].set_index("seed")
    mine = path_rows.set_index("seed")
    out = {}
    for m in VERDICTS:
        fast, ref = mine[m].astype(bool), paper[m].reindex(mine.index).astype(bool)
        out[m] = (int((ref & ~fast).sum()), int((fast & ~ref).sum()))
    return out


def count_changes(df: pd.DataFrame, n: int, path_rows: pd.DataFrame) -> dict[str, int]:
    """Per verdict, how many episodes change it either way (:func:`split_changes`)."""
    return {m: lost + gained for m, (lost, gained) in split_changes(df, n, path_rows).items()}


def paired_difference(lost: int, gained: int, episodes: int) -> dict:
    """What the changed verdicts do to a success rate on the same ``episodes`` seeds: the fast path's rate minus
    the paper path's, (gained - lost) / episodes; the 95% interval of its size and whether it lies within 0.05,
    by section 5's own test of its goal (:func:`~hr.report.sections.fidelity.paired_error_interval` and
    :func:`~hr.report.sections.fidelity.equivalence` at its margin); and the exact McNemar test of no bias (the
    two-sided binomial test of lost against gained at one half; 1 where nothing changed)."""
    from scipy.stats import binomtest

    fast, paper = np.zeros(episodes, bool), np.zeros(episodes, bool)
    fast[:gained], paper[gained:gained + lost] = True, True  # the concordant episodes do not enter either test
    low, high = fidelity.paired_error_interval(fast, paper)
    return {"difference": (gained - lost) / episodes, "size_low": low, "size_high": high,
            "margin": fidelity.GOAL_TOLERANCE, "equivalence": fidelity.equivalence(low, high),
            "mcnemar_p": float(binomtest(lost, lost + gained, 0.5).pvalue) if lost + gained else 1.0}


def accuracy_table(res: EngineResults) -> pd.DataFrame:
    """``engine_accuracy``: per (controller, N, path) the success and distance metrics on the same seeds,
    how many episodes change verdict against the paper path (any-time, final-state success), and the largest
    observed-position difference from the paper path over all episodes and steps."""
    rows = []
    for c in res.controllers:
        df = res.frame(c, "accuracy")
        for (n, path), s in df.groupby(["sync_interval", "path"], sort=False):
            changed = count_changes(df, n, s)
            rows.append({"controller": c, "sync_interval": int(n), "path": path, "episodes": int(len(s)),
                         "any_time_verdict_changes": changed["any_time_success"],
                         "final_state_verdict_changes": changed["final_state_success"],
                         "any_time_success": s.any_time_success.mean(),
                         "final_state_success": s.final_state_success.mean(), "reward_mean": s.reward.mean(),
                         "final_distance_mean": s.final_distance.mean(),
                         "max_position_difference_m": s.max_position_difference.max(),
                         "episodes_within_1mm": float((s.max_position_difference < 1e-3).mean())})
    return pd.DataFrame(rows)


def verdict_changes(res: EngineResults) -> pd.DataFrame:
    """``engine_verdict_changes``: every episode whose any-time or final-state success differs between the
    paper path and a fast path on the same seed, with what shows its cause: both final distances beside
    the 0.05 m threshold, the largest position difference between the two trajectories, and where it began
    (:func:`divergence`: the first step the two differ and by how much, the first step they are 1 mm apart)."""
    rows = []
    for c in res.controllers:
        df = res.frame(c, "accuracy")
        paper = df[df.path == "paper"].set_index(["sync_interval", "seed"])
        for _, r in df[df.path != "paper"].iterrows():
            p = paper.loc[(r.sync_interval, r.seed)]
            for m in VERDICTS:
                if bool(r[m]) != bool(p[m]):
                    rows.append({"controller": c, "sync_interval": int(r.sync_interval), "path": r.path,
                                 "seed": int(r.seed), "verdict": m, "paper": bool(p[m]), "fast_path": bool(r[m]),
                                 "paper_final_distance_m": float(p.final_distance),
                                 "fast_final_distance_m": float(r.final_distance),
                                 "max_position_difference_m": float(r.max_position_difference),
                                 "first_differing_step": int(r.first_differing_step),
                                 "first_difference_m": float(r.first_difference),
                                 "first_step_over_1mm": int(r.first_step_over_1mm)})
    return pd.DataFrame(rows, columns=["controller", "sync_interval", "path", "seed", "verdict", "paper", "fast_path",
                                       "paper_final_distance_m", "fast_final_distance_m", "max_position_difference_m",
                                       "first_differing_step", "first_difference_m", "first_step_over_1mm"])


VERDICT_CHANGE_RATE = 0.01  # the bound: at most 1 in 100 episodes of a (controller, N, path) changes verdict
GROUPED = ("grpo",)  # draws its candidates from torch's stream on the paper path, numpy's on the fast paths


def verdict_note(accuracy: pd.DataFrame, changes: pd.DataFrame) -> str:
    """The verdict changes in words. For the deterministic controllers: how many, the bound of 1 in 100 per
    (controller, N, path) and which configurations exceed it, and what traces them (where the trajectories began
    to differ, and by how much). The grouped controller draws other candidates on the fast paths, so its
    episodes part at the first step by design: its paths are compared as samples (success rates), not episode
    for episode."""
    grouped = accuracy.controller.map(algo_of_controller).isin(GROUPED)
    fast = accuracy[(accuracy.path != "paper") & ~grouped]
    mine = changes[~changes.controller.map(algo_of_controller).isin(GROUPED)] if len(changes) else changes
    parts = []
    if len(fast):
        pairs = int(fast.episodes.sum()) * 2
        worst = fast.assign(changed=fast[["any_time_verdict_changes", "final_state_verdict_changes"]].max(axis=1))
        over = worst[worst.changed > VERDICT_CHANGE_RATE * worst.episodes]
        def over_text(r) -> str:
            lo, hi = rate_interval(int(r.changed), int(r.episodes))
            verdict = ("final_state_success" if r.final_state_verdict_changes >= r.any_time_verdict_changes
                       else "any_time_success")
            lost, _ = _lost_gained(mine, r, verdict)
            return (f"{r.controller.upper()} at N = {r.sync_interval}, {r.path}: {r.any_time_verdict_changes} any-time "
                    f"and {r.final_state_verdict_changes} final-state of {r.episodes} (a rate of "
                    f"{r.changed / r.episodes:.1%}, exact 95% interval [{lo:.1%}, {hi:.1%}]: "
                    + ("above the bound" if against_bound(int(r.changed), int(r.episodes)) == "above" else
                       "above it at this sample, not shown to "
                       f"exceed it; `python -m hr.report.bench verdicts --controllers {r.controller} --intervals "
                       f"{r.sync_interval}` counts on more episodes") + "; "
                    + bias_text(lost, int(r.changed) - lost, int(r.episodes), verdict) + ")")

        bound = ("every (controller, N, path) within it" if not len(over) else
                 "above it: " + "; ".join(over_text(r) for r in over.itertuples())
                 + ". `python -m hr.report.bench verdicts` counts them on more episodes beside a reference path, "
                 "`sb3_batched`: SB3's own network on the same batches, with no compiled arithmetic, i.e. the changes "
                 "torch's own rounding between a batch of one and a batch of several makes")
        tested, apart_rates = 0, []
        for r in fast.itertuples():
            for verdict in VERDICTS:
                d = paired_difference(*_lost_gained(mine, r, verdict), int(r.episodes))
                tested += 1
                if d["equivalence"] != "within":
                    apart_rates.append(f"{r.controller.upper()} at N = {r.sync_interval}, {r.path}, "
                                       f"{verdict.replace('_', ' ')} ({d['equivalence']})")
        equal = (f" By section 5's test of its goal, every one of the {tested} success rates (any-time and final-state "
                 f"per controller, N and fast path) lies within {fidelity.GOAL_TOLERANCE} of the paper path's on the same seeds."
                 if not apart_rates else " By section 5's test of its goal, these success rates are not shown within "
                 f"{fidelity.GOAL_TOLERANCE} of the paper path's: " + "; ".join(apart_rates) + ".")
        if not len(mine):
            parts.append(f"**Verdict changes:** none of {pairs} (episode, verdict) pairs of the deterministic "
                         "controllers on the fast paths differs from the paper path." + equal)
        else:
            apart = mine[mine.first_step_over_1mm >= 0].first_step_over_1mm
            parts.append(
                f"**Verdict changes:** {len(mine)} of {pairs} (episode, verdict) pairs of the deterministic controllers "
                f"on the fast paths differ from the paper path; the bound is {VERDICT_CHANGE_RATE * 100:.0f} in 100 "
                f"episodes per (controller, N, path), {bound}. Each is traced in the table above: the two trajectories "
                f"first differ at step {mine.first_differing_step.min()}-{mine.first_differing_step.max()}, by at most "
                f"{mine.first_difference_m.max():.1e} m there (float32 rounding: both paths compute in float32, in "
                "different orders), "
                + (f"are 1 mm apart from step {apart.min()}-{apart.max()}" if len(apart) else "never 1 mm apart")
                + ", and the verdict follows whichever side of the 0.05 m threshold each final distance lies." + equal)
    real = fast[fast.sync_interval == 1]  # every step real: SB3's own network row by row (hr.engine.arithmetic)
    if len(real):
        apart = real[real.max_position_difference_m != 0]
        parts.append("**At N = 1** every step is real and the fast paths run the controller's own SB3 network one row at "
                     "a time, so they must be the paper path bit for bit: "
                     + ("they are, in every episode of " + ", ".join(sorted(real.controller.str.upper().unique()))
                        + " (largest position difference 0)." if not len(apart) else
                        "**they are not**, " + "; ".join(f"{r.controller.upper()} {r.path}: largest position difference "
                                                         f"{r.max_position_difference_m:.1e} m"
                                                         for r in apart.itertuples())
                        + " (a fault: `tests/test_engine.py` holds them to bit-for-bit equality)."))
    for c in accuracy[grouped].controller.unique():
        sub = accuracy[accuracy.controller == c]
        rates = []
        for n, g in sub.groupby("sync_interval"):
            paper = g[g.path == "paper"].iloc[0]
            for r in g[g.path != "paper"].itertuples():
                d, half = _difference(r.final_state_success, paper.final_state_success, int(r.episodes))
                rates.append(f"N = {n}, {r.path}: {r.final_state_success:.2f} against {paper.final_state_success:.2f} "
                             f"(difference {d:+.2f}, 95% interval +-{half:.2f})")
        parts.append(f"**{c.upper()}** draws its candidates from torch's random stream on the paper path and from "
                     "numpy's, seeded per episode, on the fast paths, so its trajectories part at the first step by "
                     "design and its verdict changes (listed above) are not rounding: its paths are compared as "
                     f"samples, final-state success {'; '.join(rates)}.")
    parts.append("Section 3's success numbers come from the batched path: the batched episodes above are its own.")
    return " ".join(parts)


def _lost_gained(changes: pd.DataFrame, r, verdict: str) -> tuple[int, int]:
    """(lost, gained) successes of ``verdict`` among the :func:`verdict_changes` rows of the configuration ``r``
    (an :func:`accuracy_table` row: controller, N, path)."""
    if not len(changes):
        return 0, 0
    these = changes[(changes.controller == r.controller) & (changes.sync_interval == r.sync_interval)
                    & (changes.path == r.path) & (changes.verdict == verdict)]
    lost = int((these.paper.astype(bool) & ~these.fast_path.astype(bool)).sum())
    return lost, len(these) - lost


def bias_text(lost: int, gained: int, episodes: int, verdict: str = "final_state_success") -> str:
    """What ``lost`` and ``gained`` verdicts (:func:`split_changes`) do to the success rate, in words."""
    d = paired_difference(lost, gained, episodes)
    name = verdict.replace("_success", "").replace("_", "-")
    equal = {"within": "within", "outside": "outside", "not shown": "not shown within"}[d["equivalence"]]
    return (f"{lost} lost and {gained} gained a success, so the fast path's {name} success rate differs from the "
            f"paper path's by {d['difference']:+.3f}, 95% interval of its size [{d['size_low']:.3f}, "
            f"{d['size_high']:.3f}]: {equal} section 5's margin of {d['margin']:.2f} by its goal's test; exact McNemar "
            f"p = {d['mcnemar_p']:.2f}, "
            + ("no bias shown: rounding moves verdicts both ways" if d["mcnemar_p"] >= 0.05 else
               "the changes lean one way"))


def rate_interval(k: int, n: int) -> tuple[float, float]:
    """The exact (Clopper-Pearson) 95% interval of a rate of ``k`` events in ``n`` episodes."""
    from scipy.stats import beta

    lo = float(beta.ppf(0.025, k, n - k + 1)) if k else 0.0
    hi = float(beta.ppf(0.975, k + 1, n - k)) if k < n else 1.0
    return lo, hi


def against_bound(k: int, n: int, bound: float = VERDICT_CHANGE_RATE) -> str:
    """``k`` verdict changes in ``n`` episodes against the bound on their rate, by :func:`rate_interval`: "at most"
    (the whole interval at or below it), "above" (the whole interval above it), else "not decided"."""
    lo, hi = rate_interval(k, n)
    return "at most" if hi <= bound else "above" if lo > bound else "not decided"


def _difference(a: float, b: float, n: int) -> tuple[float, float]:
    """The difference of two success rates on n episodes each, and its 95% half-width (two independent samples)."""
    return a - b, fidelity.Z95 * float(np.sqrt((a * (1 - a) + b * (1 - b)) / n))


# --- the section's stages (hr.report.pipeline walks them) -----------------------------------------------------------

STAGES: tuple[Stage, ...] = (
    Stage("engine_accuracy", "04_fast_engine", "engine accuracy", ("controllers", "world_models", "hybrid_success"),
          lambda ctx, up: engine_jobs(ctx, up["controllers"].usable, up["world_models"][0],
                                      {c: a for (c, kind), a in up["hybrid_success"].items() if kind == "success"})[0],
          by_pair),
    # the section's result (EngineResults): the accuracy check, then the timings
    Stage("engine_timing", "04_fast_engine", "engine timing", ("controllers", "world_models", "engine_accuracy"),
          lambda ctx, up: engine_jobs(ctx, up["controllers"].usable, up["world_models"][0])[1],
          lambda ctx, jobs, arts, up: EngineResults({**up["engine_accuracy"], **by_pair(ctx, jobs, arts, up)},
                                                     ctx.cfg.engine.horizon)),
)
