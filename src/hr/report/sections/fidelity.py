"""Beyond the paper: can the cheap evaluation be trusted? Fidelity of hybrid estimates, sync modes,
the Markov world model, ensembles with adaptive synchronization, and the frontier (report section 5).

For every configuration (schedule, sync mode, world model), each controller runs the same episodes
(seeds, goals) on the batched engine (``hr.sync.fast_rollout``); the pure-simulator estimate is the
N = 1 configuration of the same job. Fidelity is how far each hybrid estimate (any-time and final-state
success, mean return, final distance; observed state, as the paper measures) lies from the simulator's.
Speedups are the measured wall time of the whole evaluation against the N = 1 evaluation, in the same
process, on the fast engine (resets excluded); the simulator-step share is reported beside them.

Artifacts: ``data/<profile>/world_models/<controller>-ensemble<i>`` (E bootstrapped models) and
``data/<profile>/fidelity/<controller>-fidelity`` (per-episode rows, per-configuration runtimes, IK
placement records, open-loop drift of both world-model variants).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from ... import engine, sync
from ...envs import make_env
from .. import seeds
from ..context import Context
from ..jobs import DIRECT_STEP_S, Job, Stage, algo_of_controller
from ..store import Artifact, Spec, Store
from .world_models import WorldModels, ensemble_jobs

IK_STEP_S = 0.4e-3  # one teleport's IK placement (section 5's fidelity_ik table)

VERSION = 4  # 2: measured on one core (BLAS limited to one thread, as torch); 3: CPU seconds, section 3's
# configurations of the paper's schedule reused; 4: the pure-simulator baseline on SB3 rows (hr.engine.arithmetic)
def _paper_best_speedup() -> float:
    """The paper's best speedup (SAC at N = 100, T = 500: 3.34x), from data/paper_reference.yaml."""
    from .. import reference

    return max(float(r["speedup"]) for r in reference.entry("hybrid_runtime")["rows"] if "speedup" in r)


PAPER_BEST_SPEEDUP = _paper_best_speedup()
GOAL_TOLERANCE = 0.05  # final-state success within 0.05 of the pure simulator's


@dataclass(frozen=True)
class Configuration:
    """One configuration of the study: a fixed N (``tau`` None) or an adaptive schedule (``tau``, N_max =
    ``sync_interval``), a sync mode, and the world model (``paper``, ``markov`` or ``ensemble``)."""

    schedule: str
    sync_interval: int
    tau: float | None
    mode: str
    model: str

    @property
    def label(self) -> str:
        if self.schedule == "fixed":
            return "simulator (N = 1)" if self.sync_interval == 1 else f"N = {self.sync_interval}, {self.mode}, {self.model}"
        return f"adaptive tau = {self.tau:g}, N_max = {self.sync_interval}, {self.mode}"

    @property
    def paper_schedule(self) -> bool:
        """Fixed N, reset, the paper's model: what section 3's success grid runs."""
        return self.schedule == "fixed" and self.mode == "reset" and self.model == "paper"


SIMULATOR = Configuration("fixed", 1, None, "reset", "paper")


def configurations(cfg) -> tuple[Configuration, ...]:
    """Every configuration of the study: fixed N for both sync modes and both world models, then the
    adaptive schedules (ensemble, N_max) for both sync modes. N = 1 appears once (every mode and model
    is the pure simulator there)."""
    f = cfg.fidelity
    out = [SIMULATOR]
    for n in sorted(f.sync_intervals):
        if n == 1:
            continue
        for mode in sync.SYNC_MODES:
            for model in ("paper", "markov"):
                out.append(Configuration("fixed", n, None, mode, model))
    for tau in sorted(f.taus):
        for mode in sync.SYNC_MODES:
            out.append(Configuration("adaptive", f.max_interval, float(tau), mode, "ensemble"))
    return tuple(out)


@dataclass(frozen=True)
class FidelityStudy:
    """What section 5 runs for one controller, built from the profile once (:func:`fidelity_jobs`): the
    configurations, the episodes (seeds ``seed`` + i) and their horizon and batch, and the open-loop drift."""

    configurations: tuple[Configuration, ...]
    episodes: int
    horizon: int
    batch_size: int
    seed: int
    drift_trials: int
    drift_horizon: int
    drift_seed: int


# --- the section's experiments: each runs one measurement and returns raw rows -----------------------------

def fidelity_study(policy: engine.CompiledPolicy, models: dict[str, list], p: FidelityStudy,
                   reuse: dict[str, pd.DataFrame] | None = None, extras: bool = True) -> dict[str, pd.DataFrame]:
    """Section 5's measurements for one controller: every configuration of ``p.configurations`` on the
    same episodes (batched, :func:`hr.sync.fast_rollout`; CPU and wall seconds per configuration, resets
    excluded), the IK placement comparison, and the open-loop drift of the ``paper`` and ``markov`` models.
    ``models``: compiled world models by name (``paper``, ``markov``, ``ensemble``: a list each).

    ``reuse``: section 3's success grid (:func:`hybrid_success`'s frames). A configuration of the paper's
    schedule (fixed N, reset, the paper's model) that it ran on the same episodes, horizon and batch is
    taken from there, rows and clock, instead of being run again: the same loop on the same seeds.
    ``extras=False``: the configurations only (no IK comparison, no drift; their frames are empty)."""
    episodes, horizon = p.episodes, p.horizon
    envs = [make_env(horizon) for _ in range(min(p.batch_size, episodes))]
    ep_seeds = [p.seed + i for i in range(episodes)]
    rows, runs, placements = [], [], []
    for k, c in enumerate(p.configurations):
        found = _reused(reuse, c, p, len(envs))
        if found is not None:
            eps, clock = found
            rows += [{"configuration": k, **r} for r in eps.to_dict("records")]
            runs.append({"configuration": k, **dataclasses.asdict(c), "label": c.label, **clock, "reused": True})
            continue
        cpu = wall = 0.0
        for lo in range(0, episodes, len(envs)):
            chunk = ep_seeds[lo:lo + len(envs)]
            members = envs[:len(chunk)]
            starts = engine.reset_batch(members, chunk)
            c0, t0 = time.process_time(), time.perf_counter()
            rec = sync.fast_rollout(members, policy, models[c.model], c.sync_interval, horizon, chunk,
                                    tau=c.tau, mode=c.mode, starts=starts)
            cpu, wall = cpu + time.process_time() - c0, wall + time.perf_counter() - t0
            for b, s in enumerate(chunk):
                summary = rec.member(b).summary()
                rows.append({"configuration": k, "episode": lo + b, "seed": s, **summary})
            placements += [{"configuration": k, "error_m": e, "ms": ms}
                           for e, ms in zip(rec.placement_error, rec.placement_ms)]
        runs.append({"configuration": k, **dataclasses.asdict(c), "label": c.label, "runtime_ms": wall * 1e3,
                     "cpu_s": cpu, "reused": False})
    ik = ik_comparison(envs[0], ep_seeds[0]) if extras else pd.DataFrame()
    drift = []
    for variant in ("paper", "markov") if extras else ():
        d = batched_drift(policy, models[variant][0], p)
        drift += [{"model": variant, "step": t + 1, "drift_mean": float(d[:, t].mean()), "drift_std": float(d[:, t].std())}
                  for t in range(d.shape[1])]
    return {"episodes": pd.DataFrame(rows), "configurations": pd.DataFrame(runs),
            "placements": pd.DataFrame(placements, columns=["configuration", "error_m", "ms"]), "ik": ik,
            "drift": pd.DataFrame(drift)}


def _reused(reuse, c: Configuration, p: FidelityStudy, batch: int):
    """(episode rows, clock) of configuration ``c`` from section 3's success grid, or None if it did not run
    exactly this (fixed N, reset, the paper's model; the same seeds, horizon, episode count and batch)."""
    if reuse is None or not c.paper_schedule:
        return None
    timing = reuse["success_timing"]
    t = timing[(timing.sync_interval == c.sync_interval) & (timing.horizon == p.horizon)
               & (timing.episodes == p.episodes) & (timing.batch == batch)]
    if not len(t):
        return None
    s = reuse["success"]
    s = s[(s.sync_interval == c.sync_interval) & (s.horizon == p.horizon)].sort_values("episode")
    if list(s.seed) != [p.seed + i for i in range(p.episodes)]:
        return None
    eps = s.drop(columns=["horizon", "sync_interval"])
    return eps, {"runtime_ms": float(t.wall_s.iloc[0]) * 1e3, "cpu_s": float(t.cpu_s.iloc[0])}


def batched_drift(policy, model, p: FidelityStudy) -> np.ndarray:
    """Open-loop drift over ``p.drift_trials`` trials in batches of 16 (:func:`hr.sync.open_loop_drift`)."""
    trials = p.drift_trials
    envs = [make_env(p.drift_horizon) for _ in range(min(16, trials))]
    out = []
    for lo in range(0, trials, len(envs)):
        chunk = [p.drift_seed + i for i in range(lo, min(lo + len(envs), trials))]
        out.append(sync.open_loop_drift(envs[:len(chunk)], policy, model, p.drift_horizon, chunk))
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


@dataclass(frozen=True)
class FidelityJob(Job):
    store: Store
    controller: str
    model: Artifact
    world_model: Artifact
    markov: Artifact
    ensemble: tuple[Artifact, ...]
    params: FidelityStudy
    success: Artifact | None = None  # section 3's success grid, whose paper-schedule configurations are reused

    @property
    def spec(self) -> Spec:
        up = {"controller": self.model, "world_model": self.world_model, "markov": self.markov}
        up.update({f"ensemble{i}": a for i, a in enumerate(self.ensemble)})
        if self.success is not None:
            up["success"] = self.success
        return Spec("fidelity", f"{self.controller}-fidelity", dataclasses.asdict(self.params), up, VERSION,
                    self.params.seed)

    @property
    def cost(self) -> float:
        """Estimated core-seconds (calibrated on the quick cold run): simulator steps, IK for teleports, the
        model calls; nothing for the configurations taken from section 3's success grid."""
        p = self.params
        steps = p.episodes * p.horizon
        total = p.drift_trials * p.drift_horizon * 2 * DIRECT_STEP_S
        for c in p.configurations:
            if self.success is not None and c.paper_schedule:
                continue  # reused (section 3 ran it)
            # an adaptive schedule syncs about every 1 + 100 tau steps (quick cold run: tau = 0.005 every 1.2,
            # 0.05 every 6.8, 0.2 every 15)
            every = min(1 + 100 * c.tau, c.sync_interval) if c.schedule == "adaptive" else c.sync_interval
            real = DIRECT_STEP_S + (IK_STEP_S if c.mode == "teleport" else 0.0)
            # the model calls are batched: about 3 us a member-step a model (quick cold run: N = 100 costs
            # 0.4-0.8 s for 32,000 member-steps, the ensemble's five models included)
            total += steps * (real / every + 3e-6 * (5 if c.model == "ensemble" else 1))
        # calibration on the quick cold runs: the bare sum measured 1.29 (274065d), 1.33 (ee8ec35), 1.46 (af4d1a5)
        return 1.35 * total


    def study(self, params: FidelityStudy, reuse: dict[str, pd.DataFrame] | None = None,
              extras: bool = True) -> dict[str, pd.DataFrame]:
        """:func:`fidelity_study` of this job's controller and world models (compiled) under ``params``, on one
        core as the engine timings of section 4 (torch and BLAS limited to one thread)."""
        import torch
        from threadpoolctl import threadpool_limits

        torch.set_num_threads(1)
        policy, models = self.compiled()
        with threadpool_limits(limits=1):
            return fidelity_study(policy, models, params, reuse, extras)

    def compiled(self) -> tuple[engine.CompiledPolicy, dict[str, list]]:
        """The controller and the world models of the study, compiled: (policy, models by name)."""
        from ... import world_model as wm  # here, with SB3: torch loads only where a study runs
        from ...controllers.training import load_model

        algo = algo_of_controller(self.controller)
        policy = engine.CompiledPolicy.from_sb3(load_model(algo, self.model.file("model.zip")), algo)

        def compiled(art):
            return engine.CompiledWorldModel(wm.load(art.file("model.pt"), self.controller))

        return policy, {"paper": [compiled(self.world_model)], "markov": [compiled(self.markov)],
                        "ensemble": [compiled(a) for a in self.ensemble]}

    def build(self, folder):
        reuse = None
        if self.success is not None:
            reuse = {n: pd.read_csv(self.success.file(f"{n}.csv")) for n in ("success", "success_timing")}
        frames = self.study(self.params, reuse)
        for name, df in frames.items():
            df.to_csv(folder / f"{name}.csv", index=False)
        return {}


# --- the section ----------------------------------------------------------------------------------------


@dataclass
class FidelityResults:
    artifacts: dict[str, Artifact]

    def frame(self, controller: str, name: str) -> pd.DataFrame:
        return pd.read_csv(self.artifacts[controller].file(f"{name}.csv"))

    def frames(self, name: str) -> pd.DataFrame:
        return pd.concat([self.frame(c, name).assign(controller=c) for c in self.artifacts], ignore_index=True)


def fidelity_jobs(ctx: Context, finals: dict[str, Artifact], models: WorldModels,
                  ensembles: dict[str, tuple[Artifact, ...]], success: dict | None = None) -> list[FidelityJob]:
    """One job per controller; ``success``: section 3's success artifacts by controller (reused where they
    ran the same configuration on the same episodes)."""
    cfg = ctx.cfg
    params = FidelityStudy(configurations(cfg), cfg.fidelity.episodes, cfg.hybrid.reference_horizon,
                           cfg.engine.batch_size, seeds.episode_base(cfg, "hybrid"), cfg.validation.drift_trials,
                           cfg.validation.drift_horizon, seeds.episode_base(cfg, "drift"))
    success = success or {}
    return [FidelityJob(ctx.store, c, finals[c], models.models[c], models.markov[c], ensembles[c], params, success.get(c))
            for c in cfg.run.controllers if c in models.models and c in models.markov]


def fidelity_table(res: FidelityResults) -> pd.DataFrame:
    """``fidelity``: per (controller, configuration) the hybrid estimates, their distance from the pure
    simulator's on the same episodes, the simulator-step share and the measured speedup."""
    rows = []
    for c in res.artifacts:
        eps, confs = res.frame(c, "episodes"), res.frame(c, "configurations")
        sim = eps[eps.configuration == 0].set_index("episode")
        base_cpu = float(confs.loc[confs.configuration == 0, "cpu_s"].iloc[0])
        for _, conf in confs.iterrows():
            e = eps[eps.configuration == conf.configuration].set_index("episode")
            d_err = (e.final_distance - sim.final_distance.reindex(e.index)).abs()
            hyb, truth = e.final_state_success.to_numpy(bool), sim.final_state_success.reindex(e.index).to_numpy(bool)
            err = paired_error_interval(hyb, truth)
            rows.append({"controller": c, "configuration": conf.label, "schedule": conf.schedule,
                         "sync_interval": int(conf.sync_interval),
                         "tau": conf.tau if pd.notna(conf.tau) else "none (fixed N)", "mode": conf["mode"],
                         "model": conf.model, "episodes": int(len(e)),
                         "simulator_step_share": e.simulator_steps.sum() / (len(e) * e.length.iloc[0]),
                         "speedup": base_cpu / conf.cpu_s, "cpu_s": conf.cpu_s,
                         "reused_from_section_3": bool(conf.reused),
                         "any_time_success": e.any_time_success.mean(), "final_state_success": e.final_state_success.mean(),
                         "reward_mean": e.reward.mean(), "final_distance_median": e.final_distance.median(),
                         "any_time_error": abs(e.any_time_success.mean() - sim.any_time_success.mean()),
                         "simulator_final_state_success": sim.final_state_success.mean(),
                         "final_state_error": abs(e.final_state_success.mean() - sim.final_state_success.mean()),
                         "final_state_error_low": err[0], "final_state_error_high": err[1],
                         "hybrid_only_successes": int((hyb & ~truth).sum()),
                         "simulator_only_successes": int((~hyb & truth).sum()),
                         "reward_error": abs(e.reward.mean() - sim.reward.mean()),
                         "final_distance_error_median": d_err.median(),
                         "final_state_agreement": float((e.final_state_success == sim.final_state_success.reindex(e.index)).mean())})
    return pd.DataFrame(rows)


def frontier(table: pd.DataFrame) -> pd.DataFrame:
    """Per controller, the configurations that dominate some configuration of the paper's schedule (fixed N,
    reset, the paper's model, N > 1): at least its speedup and at most its final-state error, one strictly."""
    rows = []
    for c, sub in table.groupby("controller", sort=False):
        paper = sub[(sub.schedule == "fixed") & (sub["mode"] == "reset") & (sub.model == "paper") & (sub.sync_interval > 1)]
        others = sub[~sub.index.isin(paper.index) & (sub.sync_interval > 1)]  # adaptive: N_max > 1
        for _, o in others.iterrows():
            beaten = [p.configuration for _, p in paper.iterrows()
                      if o.speedup >= p.speedup and o.final_state_error <= p.final_state_error
                      and (o.speedup > p.speedup or o.final_state_error < p.final_state_error)]
            if beaten:
                rows.append({"controller": c, "configuration": o.configuration, "speedup": o.speedup,
                             "final_state_error": o.final_state_error, "dominates": "; ".join(beaten)})
    return pd.DataFrame(rows, columns=["controller", "configuration", "speedup", "final_state_error", "dominates"])


Z95 = 1.959963984540054  # the two-sided 95% normal quantile


def paired_error_interval(hybrid: np.ndarray, simulator: np.ndarray) -> tuple[float, float]:
    """A 95% interval for |hybrid success - simulator success| on the same episodes.

    The difference of two paired proportions is (b - c) / n, where b episodes succeed for the hybrid
    estimate only and c for the simulator only; its interval is Agresti and Min's (2005) adjusted Wald
    interval, the Wald interval of the 2x2 table with 0.5 added to every cell (no zero-width interval where
    nothing disagrees: with no disagreement the high end is z / (n + 2)). The interval of the difference,
    [lo, hi], becomes one for its size: [0, max(|lo|, |hi|)] where it contains 0, else [min, max]."""
    n = len(hybrid)
    b, c = int((hybrid & ~simulator).sum()) + 0.5, int((~hybrid & simulator).sum()) + 0.5
    m = n + 2.0
    diff = (b - c) / m
    se = np.sqrt(max(b + c - (b - c) ** 2 / m, 0.0)) / m
    lo, hi = diff - Z95 * se, diff + Z95 * se
    high = float(min(max(abs(lo), abs(hi)), 1.0))
    low = 0.0 if lo <= 0.0 <= hi else float(min(abs(lo), abs(hi)))
    return low, high


def sample_size(margin: float = GOAL_TOLERANCE, confidence: float = 0.95) -> dict[str, float]:
    """What the goal's episode count must be for its interval (:func:`paired_error_interval`) to decide at
    ``margin``: ``fewest_to_meet``, the fewest episodes whose high end can fall below the margin at all (no
    disagreement: z / (n + 2) <= margin), and ``for_width``, the fewest episodes at which the interval is at most
    ``margin`` wide for every share d of disagreeing episodes up to the margin itself
    (:func:`episodes_for_width` at d = margin: its width grows with d)."""
    import math

    from scipy.stats import norm

    z = float(norm.ppf(1 - (1 - confidence) / 2))
    return {"margin": margin, "confidence": confidence, "fewest_to_meet": math.ceil(z / margin - 2),
            "for_width": episodes_for_width(margin, margin, z)}


def decided_up_to(episodes: int, margin: float = GOAL_TOLERANCE) -> float:
    """The largest share of disagreeing episodes (split evenly between the two ways) at which ``episodes``
    still decide "met" (the high end of the interval at or below ``margin``)."""
    ok = [k for k in range(0, episodes + 1, 2)
          if paired_error_interval(np.r_[np.zeros(k // 2, bool), np.ones(episodes - k // 2, bool)],
                                   np.r_[np.ones(k // 2, bool), np.zeros(k // 2, bool),
                                         np.ones(episodes - k, bool)])[1] <= margin]
    return max(ok) / episodes if ok else float("nan")


def episodes_to_decide(share: float, difference: float, margin: float = GOAL_TOLERANCE) -> float:
    """About how many episodes clear the margin for a configuration whose disagreeing share is ``share`` and whose
    difference is ``difference``, were both to stay as measured: the interval's half width z sqrt(d / n) must fit
    between the difference and the margin (below it: "met"; above it: "not met: outside the margin"). Infinite
    where the difference is the margin."""
    gap = abs(margin - abs(difference))
    return float("inf") if gap == 0 else float(np.ceil(Z95 ** 2 * max(share, 1e-9) / gap ** 2))


def episodes_for_width(share: float, margin: float = GOAL_TOLERANCE, z: float = Z95) -> int:
    """The fewest episodes at which the goal's 95% interval (:func:`paired_error_interval`, a difference near
    0) is at most ``margin`` wide for a measured share ``d`` of disagreeing episodes: about (2 z)^2 d /
    margin^2, exactly 2 z sqrt(d n + 1) / (n + 2) <= margin with the 0.5 added to each cell (so at least 77
    episodes even where nothing disagrees, and 323 where d is the 0.05 margin itself)."""
    def fits(n: int) -> bool:
        return 2 * z * np.sqrt(share * n + 1.0) / (n + 2.0) <= margin
    n = max(1, int(np.ceil((2 * z) ** 2 * share / margin ** 2)))
    while not fits(n):
        n += 1
    while n > 1 and fits(n - 1):
        n -= 1
    return n


NOT_SHOWN = "not met: not shown within the margin"
OUTSIDE = "not met: outside the margin"


def equivalence(low: float, high: float, margin: float = GOAL_TOLERANCE) -> str:
    """The equivalence test on a 95% interval [low, high] of a difference's size: "within" where it lies at or
    below ``margin``, "outside" where it lies above it, else "not shown" (it reaches above the margin). Section 5's
    goal and section 9's verdict are this test."""
    return "within" if high <= margin else "outside" if low > margin else "not shown"


def sample_note(episodes: int) -> str:
    """The goal's sample size in words, computed from the margin."""
    n = sample_size()
    share = decided_up_to(episodes)
    state = ("enough" if episodes >= n["for_width"] else
             f"too few: `-p fidelity.episodes={n['for_width']} -p hybrid.success_episodes={n['for_width']}` is enough")
    met = (f"a configuration is \"met\" when at most {share:.1%} of its episodes disagree with the simulator (evenly "
           "both ways) and its difference is near 0" if share == share else "no configuration can be \"met\"")
    return (f"**Sample size, from the margin.** The goal's margin is {n['margin']}; the 95% interval of the paired "
            f"difference can fall below it only from {n['fewest_to_meet']} episodes (with no disagreement at all), and "
            f"its width (2·z·√(d·n + 1)/(n + 2) for a share d of disagreeing episodes, about 2·z·√(d/n), with "
            f"z = {Z95:.2f}) "
            f"stays under the margin for every d up to the margin from {n['for_width']} episodes. "
            f"This run: **{episodes} episodes per configuration**, "
            f"{state}; {met}. A controller whose own final state is random from run to run (GRPO's grouped selection "
            "draws new candidates every step) disagrees with itself in many episodes and needs more for a narrow "
            "interval: the goal table's `episodes_for_width` computes it from the chosen configuration's measured "
            "share. **The decision rule** is an equivalence test: the goal is a claim (the hybrid's final-state "
            f"success within {GOAL_TOLERANCE} of the simulator's), so it is \"met\" only where the whole 95% interval lies at or "
            "below the margin, and \"not met\" otherwise, either \"outside the margin\" (the whole interval above "
            f"it) or \"{NOT_SHOWN.removeprefix('not met: ')}\" (the interval reaches above the margin: this sample "
            "cannot show the claim); every controller's goal reads met or not met (or \"not assessable\" where the "
            "simulator itself never succeeds).")


def goal_verdict(r) -> str:
    """met / not met for one configuration, as an equivalence test at the goal's margin: "met" only where the
    95% interval of the difference lies at or below the tolerance; "not met: outside the margin" where it lies
    above it; "not met: not shown within the margin" where it reaches above it (the claim is not shown by this
    sample). Never met on a simulator that does not succeed (a goal met because both sides are 0 is not met)."""
    if r.simulator_final_state_success == 0:
        return "not assessable: the simulator's final-state success is 0"
    if r.speedup < PAPER_BEST_SPEEDUP:
        return "not met: too slow"
    test = equivalence(r.final_state_error_low, r.final_state_error_high)
    if test == "within":
        return "met"
    if test == "outside":
        return OUTSIDE
    return (f"{NOT_SHOWN} (95% interval [{r.final_state_error_low:.3f}, {r.final_state_error_high:.3f}] on "
            f"{int(r.episodes)} episodes)")


def goal_table(table: pd.DataFrame) -> pd.DataFrame:
    """The goal: speedup >= the paper's best (3.34x) with final-state success within 0.05 of the simulator's,
    decided on the interval of the difference (:func:`goal_verdict`), not on its point estimate. Per
    controller the fastest configuration that meets it, else the fastest not shown within the margin, else the
    closest (smallest error among those fast enough), else the fastest.
    ``episodes_for_width``: the episodes at which the chosen configuration's interval would be narrower than the
    margin, from its measured disagreeing share; ``episodes_to_clear_margin``: where it is not shown within
    the margin, about how many would clear the margin either way were its numbers to stay."""
    rows = []
    for c, sub in table.groupby("controller", sort=False):
        sub = sub.assign(goal=[goal_verdict(r) for r in sub.itertuples()])
        fast = sub[sub.speedup >= PAPER_BEST_SPEEDUP]
        ok, shown_not = fast[fast.goal == "met"], fast[fast.goal.str.startswith(NOT_SHOWN)]
        pick = (ok.sort_values("speedup", ascending=False).head(1) if len(ok)
                else shown_not.sort_values("speedup", ascending=False).head(1) if len(shown_not)
                else fast.sort_values("final_state_error").head(1) if len(fast)
                else sub.sort_values("speedup", ascending=False).head(1))
        for _, r in pick.iterrows():
            share = (r.hybrid_only_successes + r.simulator_only_successes) / r.episodes
            rows.append({"controller": c, "configuration": r.configuration, "speedup": r.speedup,
                         "episodes": r.episodes, "final_state_success": r.final_state_success,
                         "simulator_final_state_success": r.simulator_final_state_success,
                         "final_state_error": r.final_state_error, "error_95_low": r.final_state_error_low,
                         "error_95_high": r.final_state_error_high, "goal": r.goal,
                         "configurations_meeting_goal": int(len(ok)),
                         "configurations_not_shown_within": int(len(shown_not)),
                         "disagreeing_share": share, "episodes_for_width": episodes_for_width(share),
                         "episodes_to_clear_margin": (
                             episodes_to_decide(share, r.final_state_error) if r.goal.startswith(NOT_SHOWN)
                             else "cleared" if r.goal in ("met", OUTSIDE) else "not applicable")})
    return pd.DataFrame(rows)


def decide_note(goal: pd.DataFrame, planned: Callable[[], Sequence[FidelityJob]]) -> str:
    """For every controller whose goal is "not met: not shown within the margin": how many episodes would make
    its interval narrower than the margin and clear it (from its chosen configuration's measured disagreement
    and difference), and what --plan prices that at ('' when every chosen configuration cleared the margin).
    ``planned``: the stage's jobs as --plan sees them (``hr.report.pipeline.plan_jobs(ctx, "fidelity")``), asked
    only then."""
    rows = goal[goal.goal.str.startswith(NOT_SHOWN)]
    if rows.empty:
        return ""
    jobs = {j.controller: j for j in planned()}
    parts = []
    for r in rows.itertuples():
        w, n = int(r.episodes_for_width), r.episodes_to_clear_margin
        j = jobs.get(r.controller)
        price = (f" (`--plan` prices its fidelity job at {j.cost * w / j.params.episodes / 3600:.2f} core-hours "
                 f"then, now {j.cost / 3600:.2f}, plus section 3's success grid at that count)" if j is not None else "")
        clear = ("its difference sits on the margin: no episode count clears it" if not np.isfinite(n) else
                 f"about {int(n):,} would clear the margin were its difference ({r.final_state_error:.3f}) to stay "
                 f"(it would then read {'met' if r.final_state_error < GOAL_TOLERANCE else 'outside the margin'})")
        parts.append(f"{r.controller.upper()}: {r.disagreeing_share:.0%} of its episodes disagree with the simulator, "
                     f"so its interval is narrower than the margin from {w:,} episodes per configuration "
                     f"(`-p fidelity.episodes={w} -p hybrid.success_episodes={w}`){price}; {clear}")
    return ("**Not shown within the margin at this budget.** " + "; ".join(parts) + ". The counts follow from the "
            "chosen configuration's measured share of disagreeing episodes and its difference, were both to stay "
            "as measured; a difference near the margin needs far more. `python -m hr.report.bench margin` runs "
            "these configurations and the pure simulator again on fresh episodes (4,000 each by default) from this "
            "run's cache and says what they show.")


def margin_check(job: FidelityJob, table: pd.DataFrame, episodes: int, seed: int) -> pd.DataFrame:
    """The controller's configurations not shown within the margin (fast enough, interval reaching above it) again on
    ``episodes`` fresh episodes (seeds ``seed`` + i) with their pure-simulator baseline on the same episodes:
    per configuration the screening's and the fresh episodes' difference, interval and verdict, and the
    episodes that would clear the margin were the fresh measurement to stay (``python -m hr.report.bench margin``)."""
    sub = table[table.controller == job.controller]
    sub = sub.assign(goal=[goal_verdict(r) for r in sub.itertuples()])
    unshown = sub[sub.goal.str.startswith(NOT_SHOWN)]
    by_label = {c.label: c for c in job.params.configurations}
    confs = (SIMULATOR,) + tuple(by_label[label] for label in unshown.configuration)
    frames = job.study(dataclasses.replace(job.params, configurations=confs, episodes=episodes, seed=seed),
                       extras=False)
    eps, runs = frames["episodes"].sort_values(["configuration", "episode"]), frames["configurations"]

    def final_state(k: int) -> np.ndarray:
        return eps[eps.configuration == k].final_state_success.to_numpy(bool)

    sim = final_state(0)
    rows = []
    for k, (_, screen) in enumerate(unshown.iterrows(), start=1):
        hyb = final_state(k)
        low, high = paired_error_interval(hyb, sim)
        r = pd.Series({"speedup": screen.speedup, "simulator_final_state_success": sim.mean(),
                       "final_state_error_low": low, "final_state_error_high": high, "episodes": episodes}, dtype=object)
        diff, share = abs(hyb.mean() - sim.mean()), float((hyb != sim).mean())
        rows.append({"controller": job.controller, "configuration": screen.configuration,
                     "screening_episodes": int(screen.episodes), "screening_error": screen.final_state_error,
                     "screening_interval": f"[{screen.final_state_error_low:.3f}, {screen.final_state_error_high:.3f}]",
                     "episodes": episodes, "simulator_final_state_success": sim.mean(),
                     "final_state_success": hyb.mean(), "final_state_error": diff, "error_95_low": low,
                     "error_95_high": high, "disagreeing_share": share, "goal": goal_verdict(r),
                     "episodes_to_clear_margin": episodes_to_decide(share, diff),
                     "cpu_s": float(runs.cpu_s.iloc[k]), "simulator_cpu_s": float(runs.cpu_s.iloc[0])})
    return pd.DataFrame(rows)


def ik_table(res: FidelityResults) -> pd.DataFrame:
    """IK placement error and cost: the two IK settings on random targets, and the teleports the study made."""
    rows = [r for _, r in res.frames("ik").iterrows()]
    out = pd.DataFrame(rows)
    pl = res.frames("placements")
    if len(pl):
        for c, s in pl.groupby("controller", sort=False):
            out = pd.concat([out, pd.DataFrame([{"ik": "teleports of this study", "controller": c, "targets": len(s),
                                                 "error_mm_mean": 1e3 * s.error_m.mean(),
                                                 "error_mm_p95": 1e3 * s.error_m.quantile(0.95),
                                                 "error_mm_max": 1e3 * s.error_m.max(), "ms_mean": s.ms.mean()}])],
                            ignore_index=True)
    return out


def drift_table(res: FidelityResults) -> pd.DataFrame:
    """Open-loop drift of the paper's and the Markov world model at a few steps."""
    d = res.frames("drift")
    steps = sorted({1, 5, 10, int(d.step.max())} & set(d.step))
    return d[d.step.isin(steps)].pivot_table(index=["controller", "step"], columns="model",
                                             values="drift_mean").reset_index()


# --- the section's stages (hr.report.pipeline walks them) -----------------------------------------------------------


def _ensembles(ctx, jobs, arts, up):
    out: dict[str, list[Artifact]] = {}
    for j, a in zip(jobs, arts):
        out.setdefault(j.controller, []).append(a)
    return {c: tuple(v) for c, v in out.items()}


def _fidelity_jobs(ctx, up):
    models = up["validation"]
    if not models.markov:
        raise ValueError("world_model.markov_variant: section 5 needs the Markov world models; set it to True")
    success = {c: a for (c, kind), a in up["hybrid_success"].items() if kind == "success"}
    return fidelity_jobs(ctx, up["controllers"].usable, models, up["ensembles"], success)


STAGES: tuple[Stage, ...] = (
    Stage("ensembles", "05_fidelity", "train ensembles", ("datasets",),
          lambda ctx, up: ensemble_jobs(ctx, up["datasets"]), _ensembles),
    # the section's result (FidelityResults): every configuration of the study per controller, one job each;
    # its speedups are ratios within the job, so the jobs run side by side (one core each)
    Stage("fidelity", "05_fidelity", "fidelity", ("controllers", "validation", "ensembles", "hybrid_success"),
          _fidelity_jobs, lambda ctx, jobs, arts, up: FidelityResults({j.controller: a for j, a in zip(jobs, arts)})),
)
