"""Benchmarks that print ratios measured side by side in one process (``python -m hr.report.bench --help``).

Absolute times on a shared machine are noise; ratios of alternating measurements in one process are not.

    python -m hr.report.bench training            # hr's training path against plain SB3, PPO and SAC
    python -m hr.report.bench numerics            # the portable numerical setting's cost, and weights' hashes
    python -m hr.report.bench world-model         # world-model training time; inference vs one simulator step
    python -m hr.report.bench hybrid              # paper-faithful hybrid rollout speedups at T = 500, N = 1, 10, 100
    python -m hr.report.bench engine              # paper-faithful vs compiled vs batched (B = 64) paths, N = 1..100
    python -m hr.report.bench hybrid-training     # PPO's training throughput in the hybrid environment (N = 10, B = 8)
    python -m hr.report.bench profile             # where one PPO and one SAC training spend their time (cProfile)
    python -m hr.report.bench margin              # section 5's goal not shown within the margin, again on fresh episodes
    python -m hr.report.bench verdicts            # section 4's verdict changes between paths on more episodes
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

from .jobs import algo_of_controller


def _plain_sb3(algo: str, hyper: dict, timesteps: int, seed: int) -> float:
    import gymnasium as gym
    import panda_gym  # noqa: F401
    from stable_baselines3 import PPO, SAC

    cls = {"ppo": PPO, "sac": SAC}[algo]
    model = cls("MultiInputPolicy", gym.make("PandaReach-v3"), seed=seed, verbose=0, device="cpu", **hyper)
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    return time.perf_counter() - t0


def _through_hr_train(algo: str, hyper: dict, timesteps: int, seed: int, n_envs: int = 1) -> float:
    """hr's full ``train`` entry point (progress reporting on, checkpoint evaluation off)."""
    from ..controllers.training import train

    t0 = time.perf_counter()
    from . import progress

    train(algo, hyper, timesteps, seed, progress=progress.reporter("bench"), n_envs=n_envs)
    return time.perf_counter() - t0


def training(ppo_steps: int, sac_steps: int, repeats: int) -> list[dict]:
    import torch

    from .context import Context
    from .sections.controllers import final_hyper

    torch.set_num_threads(1)
    ctx = Context.create("paper")
    rows = []
    for algo, steps in (("ppo", ppo_steps), ("sac", sac_steps)):
        hyper = final_hyper(ctx, algo)
        plain, ours, vec = [], [], []
        n = ctx.cfg.ppo.n_envs if algo == "ppo" else 1
        for r in range(repeats):  # alternate, so drifts in machine load hit both sides alike
            plain.append(_plain_sb3(algo, hyper, steps, seed=r))
            ours.append(_through_hr_train(algo, hyper, steps, seed=r))
            if n > 1:  # what section 1 trains: ppo.n_envs environments side by side, the same rollout size
                vec.append(_through_hr_train(algo, hyper, steps, seed=r, n_envs=n))
        p, o = statistics.median(plain), statistics.median(ours)
        v = statistics.median(vec) if vec else float("nan")
        rows.append({"algo": algo, "timesteps": steps, "repeats": repeats, "plain_sb3_steps_per_s": steps / p,
                     "hr_steps_per_s": steps / o, "ratio_hr_over_sb3": p / o, "n_envs": n,
                     "hr_vectorized_steps_per_s": steps / v, "ratio_vectorized_over_sb3": p / v})
    return rows


def hybrid_training(steps: int, batch: int, sync_interval: int, repeats: int) -> dict:
    """PPO (the paper's final settings) learning in the plain environment, in the vectorized environment at
    N = 1 (B members, plain simulation) and at N = ``sync_interval`` with a fitted world model; the three
    alternate ``repeats`` times in this process. Environment steps per second of ``model.learn``."""
    import numpy as np
    import torch

    from .. import world_model as wm
    from ..controllers.training import make_model
    from ..envs import make_env
    from ..hybrid_env import HybridVecEnv
    from ..hybrid_training import learner_hyper
    from .context import Context
    from .sections.controllers import final_hyper

    torch.set_num_threads(1)
    hyper = final_hyper(Context.create("paper"), "ppo")
    warm = HybridVecEnv(batch, 1)  # real transitions of random actions, for the world model
    warm.seed(0)
    warm.reset()
    rng = np.random.default_rng(0)
    for _ in range(4000 // batch):
        warm.step(rng.uniform(-1, 1, (batch, 3)))
    fitted, _ = wm.fit(warm.members.replay.train_frame(), hidden=(256, 256), epochs=20, batch_size=256,
                       learning_rate=1e-3, validation_fraction=0.1, seed=0, inputs="position_velocity")

    def plain() -> object:
        return make_env()

    def vec(n: int):
        def make():
            v = HybridVecEnv(batch, n, fitted if n > 1 else None)
            v.seed(0)
            return v
        return make

    makers = {"plain": (plain, hyper), "vectorized N=1": (vec(1), learner_hyper("ppo", hyper, batch)),
              f"vectorized N={sync_interval}": (vec(sync_interval), learner_hyper("ppo", hyper, batch))}
    times: dict[str, list[float]] = {k: [] for k in makers}
    for r in range(repeats):  # alternate, so drifts in machine load hit all alike
        for name, (make, h) in makers.items():
            model = make_model("ppo", h, seed=r, env=make())
            t0 = time.perf_counter()
            model.learn(total_timesteps=steps)
            times[name].append(time.perf_counter() - t0)
    return {name: steps / statistics.median(t) for name, t in times.items()}


def world_model(transitions: int, epochs: int, repeats: int) -> dict:
    """Training time of the paper's world model, and batch-1 inference beside one PandaReach step."""
    import numpy as np
    import pandas as pd
    import torch

    from .. import world_model as wm
    from ..datasets import COLUMNS
    from ..envs import make_env

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    steps = 125
    x = rng.normal(size=(transitions, 9))
    df = pd.DataFrame(x, columns=COLUMNS)
    df.insert(0, "episode", np.arange(transitions) // steps)
    t0 = time.perf_counter()
    model, _ = wm.fit(df, hidden=(256, 256), epochs=epochs, batch_size=256, learning_rate=1e-3,
                      validation_fraction=0.1, seed=0)
    train_s = time.perf_counter() - t0
    env = make_env(10_000)
    env.reset(seed=0)
    state, action = np.zeros(3, np.float32), np.full(3, 0.1, np.float32)
    n = 2000
    model_us, sim_us = [], []
    for _ in range(repeats):  # alternate model and simulator, so load drifts hit both alike
        t0 = time.perf_counter()
        for _ in range(n):
            model.predict_delta(state, action)
        model_us.append((time.perf_counter() - t0) / n * 1e6)
        t0 = time.perf_counter()
        for _ in range(n):
            env.step(action)
        sim_us.append((time.perf_counter() - t0) / n * 1e6)
    m, s = statistics.median(model_us), statistics.median(sim_us)
    return {"transitions": transitions, "epochs": epochs, "train_s": train_s, "model_step_us": m,
            "simulator_step_us": s, "simulator_over_model": s / m}


def _trained(profile: str):
    """The final controllers and world models of ``profile``, from the cache only (hr.report.pipeline)."""
    from . import runenv
    from .context import Context
    from .pipeline import load_cached
    from .sections.world_models import WorldModels

    ctx = Context.create(profile, {"run.workers": 1}, cache_only=True)
    with runenv.exported(HR_PROGRESS_FILE=None):  # the benchmark's own output, no driver's progress file
        got = load_cached(ctx, ["controllers", "datasets", "world_models"])  # no sweeps' results or validation
    models, markov = got["world_models"]
    return ctx, got["controllers"], WorldModels(got["datasets"], models, {}, markov)


def engine(profile: str, horizon: int, intervals: list[int], batch: int, runs: int):
    """The three paths of report section 4, measured side by side in this process for every controller."""
    import torch

    from ..controllers.training import load_model
    from .sections import engine as engine_section

    torch.set_num_threads(1)
    ctx, controllers, models = _trained(profile)
    timing = {}
    for c in controllers.usable:
        algo = algo_of_controller(c)
        sb3 = load_model(algo, controllers.usable[c].file("model.zip"))
        timing[c] = engine_section.engine_timing(sb3, algo, models.model(c), intervals, horizon, batch, runs, seed=0)
    return engine_section.speedup_table(timing, horizon), engine_section.cost_table(timing, horizon)


def hybrid(profile: str, horizon: int, intervals: list[int], runs: int) -> list[dict]:
    """Speedups of the paper-faithful path, measured side by side (:func:`hr.report.sections.hybrid.hybrid_timing`), and
    the cap the component costs imply.

    Uses the trained controllers and world models of ``profile`` from the cache (build them first with
    ``python run_all.py --profile PROFILE``)."""
    import torch

    from ..controllers.evaluation import policy_fn
    from ..controllers.training import load_model
    from ..cost_model import implied_speedup, speedup_cap
    from .sections import hybrid as hybrid_section

    torch.set_num_threads(1)
    ctx, controllers, models = _trained(profile)
    rows = []
    for c in controllers.usable:
        algo = algo_of_controller(c)
        policy = policy_fn(load_model(algo, controllers.usable[c].file("model.zip")), algo)
        # rollouts and component costs alternate, so load drifts hit both alike
        df = hybrid_section.hybrid_timing(policy, models.model(c), [horizon], intervals, [], runs, seed=0)
        costs = hybrid_section.as_ms(df[df.method == "component"].groupby("component")["runtime_ms"].median())
        times = df[df.method == "hybrid"].groupby("interval")["runtime_ms"].mean()
        for n in intervals:
            speedup = times[1] / times[n]
            implied = implied_speedup(costs, horizon, n)
            rows.append({"controller": c, "sync_interval": n, "runtime_ms": float(times[n]), "speedup": speedup,
                         "implied": implied, "ratio": speedup / implied, "cap": speedup_cap(costs)})
    return rows


def margin(profile: str, controllers: list[str], episodes: int):
    """Section 5's configurations whose goal is not shown within the margin, on ``episodes`` fresh episodes each
    with their pure-simulator baseline (:func:`hr.report.sections.fidelity.margin_check`), for every controller
    of ``controllers`` whose chosen configuration is not shown within it; from the cache of a finished run of
    ``profile``."""
    from . import runenv, seeds
    from .context import Context
    from .pipeline import load_cached, plan_jobs
    from .sections import fidelity

    ctx = Context.create(profile, {"run.workers": 1}, cache_only=True)
    with runenv.exported(HR_PROGRESS_FILE=None):
        table = fidelity.fidelity_table(load_cached(ctx, ["fidelity"])["fidelity"])
        jobs = {j.controller: j for j in plan_jobs(ctx, "fidelity")}
    goal = fidelity.goal_table(table)
    frames = [fidelity.margin_check(jobs[c], table, episodes, seeds.episode_base(ctx.cfg, "margin"))
              for c in controllers if c in jobs and goal[goal.controller == c].goal.str.startswith(fidelity.NOT_SHOWN).any()]
    import pandas as pd

    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def verdicts(profile: str, controllers: list[str], intervals: tuple[int, ...], episodes: int, arithmetic: str = "auto"):
    """Section 4's accuracy check (:func:`hr.report.sections.engine.engine_accuracy`: every path on the same seeds) on
    ``episodes`` episodes per N instead of the profile's, from the cache of a finished run of ``profile``: per
    (controller, N, fast path), the episodes whose final-state or any-time verdict differs from the paper path's,
    their rate with its exact (Clopper-Pearson) 95% interval, the rate against the bound of 1 in 100
    (:data:`~hr.report.sections.engine.VERDICT_CHANGE_RATE`), and which way the changes go: ``lost`` and ``gained``
    successes, the success rate's paired difference (fast minus paper), the high end of its size's 95% interval and
    section 5's equivalence test at its margin, and the exact McNemar test of no bias
    (:func:`~hr.report.sections.engine.paired_difference`). The episodes are section 4's seeds and the ones after
    them, so its first ``engine.accuracy_episodes`` are the section's and come out bit for bit on every path (the
    section's batched path is section 3's rollouts, in batches of ``engine.batch_size`` from the first seed, as
    here). For PPO and SAC a reference path ``sb3_batched`` runs SB3's own network on the same batches
    (:func:`_sb3_batched`): how many changes a batched evaluation makes with no compiled arithmetic at all.
    ``arithmetic``: the fast paths' (:func:`hr.engine.arithmetic`): ``auto`` as the report computes, ``compiled`` to
    count what the compiled policy would change at N = 1, where the report runs SB3's own network row by row."""
    import pandas as pd

    from . import runenv
    from .context import Context
    from .pipeline import plan_jobs
    from .sections import engine as engine_section

    ctx = Context.create(profile, {"run.workers": 1}, cache_only=True)
    with runenv.exported(HR_PROGRESS_FILE=None):
        jobs = [j for j in plan_jobs(ctx, "engine_accuracy") if j.kind == "accuracy" and j.controller in controllers]
    if not jobs:
        raise ValueError(f"--controllers: none of {', '.join(controllers)} has a section 4 accuracy job in {profile}")
    rows, first = [], ctx.cfg.engine.accuracy_episodes
    for job in jobs:
        p = job.params
        sb3, model = job.load_sb3(), job.load_world_model()
        df = engine_section.engine_accuracy(sb3, job.algo, model, intervals, p.horizon, episodes, p.batch_size, p.seed,
                                            arithmetic=arithmetic)
        if job.algo not in engine_section.GROUPED:
            df = pd.concat([df, _sb3_batched(sb3, model, intervals, p.horizon, episodes, p.batch_size, p.seed)],
                           ignore_index=True)
        for (n, path), g in df[df.path != "paper"].groupby(["sync_interval", "path"]):
            split = engine_section.split_changes(df, n, g)
            in_first = engine_section.count_changes(df, n, g[g.episode < first])
            for m in engine_section.VERDICTS:
                lost, gained = split[m]
                k = lost + gained
                lo, hi = engine_section.rate_interval(k, episodes)
                d = engine_section.paired_difference(lost, gained, episodes)
                rows.append({"controller": job.controller, "sync_interval": int(n), "path": path, "verdict": m,
                             "episodes": episodes, "changes": k, "rate": k / episodes, "low": lo, "high": hi,
                             f"changes_in_first_{first}": in_first[m],
                             "bound": engine_section.VERDICT_CHANGE_RATE,
                             "against_bound": engine_section.against_bound(k, episodes),
                             "lost": lost, "gained": gained, "success_difference": d["difference"],
                             "size_high": d["size_high"], "within_margin": d["equivalence"],
                             "mcnemar_p": d["mcnemar_p"]})
    return pd.DataFrame(rows)


def _sb3_batched(sb3, model, intervals, horizon: int, episodes: int, batch_size: int, seed: int):
    """The ``sb3_batched`` reference path of :func:`verdicts`: the batched loop (:func:`hr.sync.fast_rollout`, the
    section's batches of ``batch_size`` from ``seed``) with SB3's own network on the batch's stacked observations
    (:class:`hr.engine.SB3BatchPolicy`, as SB3's ``evaluate_policy`` acts on a VecEnv) and the compiled world model.
    At N = 1 no compiled arithmetic is left in it (at B = 1 it is the paper path bit for bit, tested): its verdict
    changes are the ones torch's own rounding between batch sizes makes."""
    import pandas as pd

    from .. import engine
    from ..envs import make_env
    from .sections.engine import in_batches

    policy, fast_model = engine.SB3BatchPolicy(sb3), engine.CompiledWorldModel(model)
    envs = [make_env(horizon) for _ in range(min(batch_size, episodes))]
    seeds = [seed + i for i in range(episodes)]
    return pd.DataFrame([{"path": "sb3_batched", "sync_interval": n, "episode": i, "seed": s, **rec.summary()}
                         for n in sorted(intervals)
                         for i, (s, rec) in enumerate(zip(seeds, in_batches(envs, policy, fast_model, n, horizon, seeds)))])


_CHILD = """
import hashlib, json, sys, time
from hr import numerics
numerics.use()
from hr.controllers.training import train
from hr.report.context import Context
from hr.report.sections.controllers import final_hyper
algo, steps = sys.argv[1], int(sys.argv[2])
t0 = time.perf_counter()
r = train(algo, final_hyper(Context.create("paper"), algo), steps, 0)
dt = time.perf_counter() - t0
h = hashlib.sha256()
for k, v in sorted(r.model.policy.state_dict().items()):
    h.update(k.encode()); h.update(v.detach().numpy().tobytes())
print(json.dumps({"steps_per_s": steps / dt, "hash": h.hexdigest()[:16], **numerics.describe()}))
"""


def _train_child(mode: str, algo: str, steps: int, extra: dict | None = None) -> dict:
    """One training in a fresh process under numerics ``mode`` (MKL reads its setting once, at start)."""
    import json
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if k not in ("MKL_CBWR", "ATEN_CPU_CAPABILITY", "HR_NUMERICS")}
    env.update({"HR_NUMERICS": mode, **(extra or {})})
    out = subprocess.run([sys.executable, "-c", _CHILD, algo, str(steps)], env=env, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"bench child ({mode}, {algo}) failed: {out.stderr.strip().splitlines()[-1:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def numerics_cost(ppo_steps: int, sac_steps: int, repeats: int) -> list[dict]:
    """Training throughput under the portable and the native numerical setting, alternating fresh processes,
    and the weights' hash (seed 0) under each, and under emulated CPUs in the portable setting."""
    rows = []
    for algo, steps in (("ppo", ppo_steps), ("sac", sac_steps)):
        runs: dict[str, list[dict]] = {"native": [], "portable": []}
        for _ in range(repeats):
            for mode in runs:
                runs[mode].append(_train_child(mode, algo, steps))
        emulated = {name: _train_child("portable", algo, steps, extra)["hash"]
                    for name, extra in (("MKL capped at AVX2", {"MKL_ENABLE_INSTRUCTIONS": "AVX2"}),
                                        ("MKL capped at SSE4.2", {"MKL_ENABLE_INSTRUCTIONS": "SSE4_2"}))}
        native_avx2 = _train_child("native", algo, steps, {"MKL_ENABLE_INSTRUCTIONS": "AVX2"})["hash"]
        n = statistics.median(r["steps_per_s"] for r in runs["native"])
        p = statistics.median(r["steps_per_s"] for r in runs["portable"])
        rows.append({"algo": algo, "timesteps": steps, "repeats": repeats, "native_steps_per_s": n,
                     "portable_steps_per_s": p, "ratio_portable_over_native": p / n,
                     "portable_hash": runs["portable"][0]["hash"], "portable_hashes_emulated": emulated,
                     "native_hash": runs["native"][0]["hash"], "native_hash_mkl_avx2": native_avx2,
                     "mkl_auto_branch": runs["native"][0]["mkl_auto_branch"]})
    return rows


# where a training's time goes: (category, file suffix, function); cumulative times, the gradient steps'
# replay sampling shown apart from them
_SPLIT = {
    "ppo": (("evaluation callbacks", "controllers/training.py", "_evaluate"),
            ("simulator (env steps)", "", "step_wait"),
            ("policy forward", "common/policies.py", "forward"),
            ("buffer", "common/buffers.py", "add"),
            ("buffer", "common/buffers.py", "compute_returns_and_advantage"),
            ("gradient steps", "ppo/ppo.py", "train")),
    "sac": (("evaluation callbacks", "controllers/training.py", "_evaluate"),
            ("simulator (env steps)", "", "step_wait"),
            ("policy forward", "common/off_policy_algorithm.py", "_sample_action"),
            ("buffer", "common/buffers.py", "add"),
            ("gradient steps", "sac/sac.py", "train"),
            ("buffer sampling (in the gradient steps)", "common/buffers.py", "sample")),
}


def profile_training(algo: str, steps: int, n_envs: int) -> dict:
    """cProfile one final training (the quick profile's hyperparameters and checkpoint evaluations, a
    shorter budget): seconds per category (:data:`_SPLIT`) and their share of the whole."""
    import cProfile
    import pstats

    import torch

    from ..controllers.training import train
    from . import seeds
    from .context import Context
    from .sections.controllers import final_hyper

    torch.set_num_threads(1)
    ctx = Context.create("quick")
    c = getattr(ctx.cfg, algo)
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    train(algo, final_hyper(ctx, algo), steps, 0, eval_freq=c.eval_freq, eval_episodes=c.eval_episodes,
          eval_seed=seeds.episode_base(ctx.cfg, "checkpoint"), n_envs=n_envs)
    prof.disable()
    total = time.perf_counter() - t0
    stats = pstats.Stats(prof).stats
    split: dict[str, float] = {}
    for category, suffix, func in _SPLIT[algo]:
        cum = sum(v[3] for (f, _, name), v in stats.items() if name == func and f.replace("\\", "/").endswith(suffix)
                  and ("stable_baselines3" in f or "hr" in f))
        split[category] = split.get(category, 0.0) + cum
    inner = split.pop("buffer sampling (in the gradient steps)", None)
    rest = total - sum(split.values())
    if inner is not None:
        split["gradient steps"] -= inner
        split["buffer"] += inner
    split["other (SB3 loop, logging, callbacks)"] = rest
    return {"algo": algo, "steps": steps, "n_envs": n_envs, "total_s": total, "steps_per_s": steps / total,
            "split": split}


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m hr.report.bench", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="which", required=True)
    t = sub.add_parser("training", help="training throughput through hr vs plain SB3 (ratio >= 0.95 expected)")
    t.add_argument("--ppo-steps", type=int, default=8192)
    t.add_argument("--sac-steps", type=int, default=1500)
    t.add_argument("--repeats", type=int, default=3)
    nu = sub.add_parser("numerics", help="cost of the portable numerical setting, and the weights' hashes under "
                        "emulated CPUs")
    nu.add_argument("--ppo-steps", type=int, default=8192)
    nu.add_argument("--sac-steps", type=int, default=1000)
    nu.add_argument("--repeats", type=int, default=2)
    w = sub.add_parser("world-model", help="world-model training time and inference cost vs a simulator step")
    w.add_argument("--transitions", type=int, default=125_000)
    w.add_argument("--epochs", type=int, default=50)
    w.add_argument("--repeats", type=int, default=5)
    hy = sub.add_parser("hybrid", help="paper-faithful hybrid rollout speedups and the cap implied by step costs")
    hy.add_argument("--profile", default="quick")
    hy.add_argument("--horizon", type=int, default=500)
    hy.add_argument("--runs", type=int, default=5)
    en = sub.add_parser("engine", help="paper-faithful, compiled and batched hybrid rollout side by side")
    en.add_argument("--profile", default="quick")
    en.add_argument("--horizon", type=int, default=500)
    en.add_argument("--batch", type=int, default=64)
    en.add_argument("--runs", type=int, default=1)
    en.add_argument("--intervals", default="1,2,5,10,20,50,100")
    ht = sub.add_parser("hybrid-training", help="PPO's training throughput in the hybrid environment vs the plain one")
    ht.add_argument("--steps", type=int, default=16_384)
    ht.add_argument("--batch", type=int, default=8)
    ht.add_argument("--interval", type=int, default=10)
    ht.add_argument("--repeats", type=int, default=3)
    ma = sub.add_parser("margin", help="section 5's fidelity goal where not shown within the margin: those "
                        "configurations and the pure-simulator baseline again on fresh episodes (a finished run's cache)")
    ma.add_argument("--profile", default="quick")
    ma.add_argument("--controllers", default="ppo,sac,grpo")
    ma.add_argument("--episodes", type=int, default=4000)
    ve = sub.add_parser("verdicts", help="section 4's verdict changes between the paper path and the fast paths on "
                        "more episodes (a finished run's cache)")
    ve.add_argument("--profile", default="quick")
    ve.add_argument("--controllers", default="ppo,sac")
    ve.add_argument("--intervals", default="1")
    ve.add_argument("--episodes", type=int, default=400)
    ve.add_argument("--arithmetic", choices=("auto", "compiled"), default="auto",
                    help="the fast paths' policy arithmetic (hr.engine.arithmetic): auto, as the report computes "
                    "(SB3's own network one row at a time at N = 1), or compiled at every N")
    be = sub.add_parser("break-even", help="section 10's training break-even checked: section 8's PPO at N = 1 and its "
                        "hybrid N with every simulator step made dearer (a busy wait)")
    be.add_argument("--tables", default="data/quick/tables", help="a finished run's tables (simulators_break_even.csv)")
    be.add_argument("--profile", default="quick")
    be.add_argument("--extra-ms", type=float, default=1.0)
    be.add_argument("--workers", type=int, default=2)
    pr = sub.add_parser("profile", help="where one PPO and one SAC training spend their time (cProfile; profiling "
                        "itself slows them by about a third)")
    pr.add_argument("--ppo-steps", type=int, default=20_480)
    pr.add_argument("--sac-steps", type=int, default=2_000)
    return ap


def _print_margin(ap, args) -> None:
    from .seeds import SPACING

    _positive_flags(ap, args, ("episodes",))
    if args.episodes >= SPACING:
        ap.error(f"--episodes: at most {SPACING - 1:,} (the margin purpose's seed range), got {args.episodes}")
    out = margin(args.profile, [c.strip() for c in args.controllers.split(",") if c.strip()], args.episodes)
    if out.empty:
        print("no controller's fidelity goal is \"not shown within the margin\" in this run")
        return
    import pandas as pd

    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(out.drop(columns=["screening_episodes"]).to_string(index=False, float_format=lambda v: f"{v:.4g}"))


def _print_verdicts(ap, args) -> None:
    from .profiles.schema import CONTROLLERS
    from .seeds import SPACING

    _positive_flags(ap, args, ("--episodes",))
    if args.episodes >= SPACING:
        ap.error(f"--episodes: at most {SPACING - 1:,} (the hybrid purpose's seed range), got {args.episodes}")
    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if not names or any(c not in CONTROLLERS for c in names):
        ap.error(f"--controllers: comma-separated names among {', '.join(CONTROLLERS)}, got {args.controllers!r}")
    try:
        intervals = tuple(int(v) for v in args.intervals.split(","))
    except ValueError:
        ap.error(f"--intervals: comma-separated positive integers, got {args.intervals!r}")
    if any(n <= 0 for n in intervals):
        ap.error(f"--intervals: comma-separated positive integers, got {args.intervals!r}")
    out = verdicts(args.profile, names, intervals, args.episodes, args.arithmetic)
    import pandas as pd

    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(out.to_string(index=False, float_format=lambda v: f"{v:.4g}"))


def _print_profile(ap, args) -> None:
    from .context import Context

    _positive_flags(ap, args, ("--ppo-steps", "--sac-steps"))
    n = Context.create("quick").cfg.ppo.n_envs
    for algo, steps, envs in (("ppo", args.ppo_steps, n), ("ppo", args.ppo_steps, 1), ("sac", args.sac_steps, 1)):
        r = profile_training(algo, steps, envs)
        print(f"{algo.upper()}, {steps} steps, {envs} environment(s): {r['total_s']:.1f} s under cProfile "
              f"({r['steps_per_s']:.0f} steps/s)")
        for k, v in r["split"].items():
            print(f"  {k:42} {v:8.1f} s {100 * v / r['total_s']:6.1f} %")


def _positive_flags(ap, args, names: tuple[str, ...]) -> None:
    for name in names:
        v = getattr(args, name.lstrip("-").replace("-", "_"))
        if v <= 0:
            ap.error(f"{name}: must be > 0, got {v}")


def _print_engine(ap, args) -> None:
    try:
        intervals = [int(x) for x in args.intervals.split(",")]
    except ValueError:
        ap.error(f"--intervals: comma-separated integers >= 1, got {args.intervals!r}")
    _positive_flags(ap, args, ("--horizon", "--batch", "--runs"))
    if min(intervals) <= 0 or 1 not in intervals:
        ap.error(f"--intervals: integers >= 1 including 1 (each path's pure-simulator baseline), got {args.intervals}")
    speed, costs = engine(args.profile, args.horizon, intervals, args.batch, args.runs)
    print(f"hybrid rollout paths, T = {args.horizon}, {args.runs} run(s), one process; speedup against each "
          f"path's own N = 1 (batched: {args.batch} pure-simulator rollouts run the same way)")
    print(f"{'ctrl':5} {'path':9} {'B':>3} {'N':>4} {'runtime ms':>11} {'speedup':>8} {'implied':>8} "
          f"{'meas/impl':>9} {'env-steps/s':>12}")
    for _, r in speed.iterrows():
        print(f"{r.controller:5} {r.path:9} {r.batch:3d} {r.sync_interval:4d} {r.runtime_ms_mean:11.1f} "
              f"{r.speedup:7.2f}x {r.implied_speedup:7.2f}x {r.measured_over_implied:9.2f} {r.env_steps_per_s:12.0f}")
    print("\ncomponent costs (ms per step; simulator: all B) and the rest (measured minus components)")
    print(costs.to_string(index=False, float_format=lambda v: f"{v:.4f}"))


def _paper_speedups(horizon: int) -> dict[str, float]:
    """The paper's N = 100 speedups at this T (data/paper_reference.yaml), by controller."""
    from . import reference

    return {r["controller"]: float(r["speedup"]) for r in reference.entry("hybrid_runtime")["rows"]
            if r.get("sync_interval") == 100 and r.get("horizon") == horizon and "speedup" in r}


def _print_hybrid(ap, args) -> None:
    _positive_flags(ap, args, ("--horizon", "--runs"))
    paper = _paper_speedups(args.horizon)
    rows = hybrid(args.profile, args.horizon, [1, 10, 100], args.runs)
    print(f"paper-faithful path (SB3 predict every step), T = {args.horizon}, {args.runs} runs, one process")
    print(f"{'ctrl':5} {'N':>4} {'runtime ms':>11} {'speedup':>8} {'implied':>8} {'measured/implied':>17} "
          f"{'cap (N=inf)':>12} {'paper N=100':>12}")
    for r in rows:
        ref = f"{paper[r['controller']]:.2f}x" if r["sync_interval"] == 100 and r["controller"] in paper else ""
        print(f"{r['controller']:5} {r['sync_interval']:4d} {r['runtime_ms']:11.1f} {r['speedup']:7.2f}x "
              f"{r['implied']:7.2f}x {r['ratio']:17.2f} {r['cap']:11.2f}x {ref:>12}")


def _print_world_model(ap, args) -> None:
    _positive_flags(ap, args, ("--transitions", "--epochs", "--repeats"))
    r = world_model(args.transitions, args.epochs, args.repeats)
    print(f"world-model training: {r['transitions']} transitions x {r['epochs']} epochs, MLP 6-256-256-3, "
          f"batch 256, 1 thread: {r['train_s']:.1f} s (goal <= 120 s)")
    print(f"batch-1 world-model step (WorldModel.predict_delta, the rollouts' path): {r['model_step_us']:.1f} us")
    print(f"one PandaReach-v3 step (same run):                                 {r['simulator_step_us']:.1f} us")
    print(f"simulator step / model step: {r['simulator_over_model']:.1f}x (paper: 1.53 ms / 0.085 ms = 18x)")


def _print_numerics(ap, args) -> None:
    _positive_flags(ap, args, ("--ppo-steps", "--sac-steps", "--repeats"))
    rows = numerics_cost(args.ppo_steps, args.sac_steps, args.repeats)
    print("training throughput through hr, fresh process per run, alternating; seed 0, the paper's settings")
    print(f"{'algo':5} {'steps':>6} {'native steps/s':>15} {'portable steps/s':>17} {'portable/native':>16}")
    for r in rows:
        print(f"{r['algo']:5} {r['timesteps']:6d} {r['native_steps_per_s']:15.1f} {r['portable_steps_per_s']:17.1f} "
              f"{r['ratio_portable_over_native']:16.3f}")
    print("\nweights after training (sha256 of the policy's parameters, first 16 hex digits)")
    for r in rows:
        same = len({r["portable_hash"], *r["portable_hashes_emulated"].values()}) == 1
        print(f"{r['algo']}: portable {r['portable_hash']} (emulated: "
              + ", ".join(f"{k} {v}" for k, v in r["portable_hashes_emulated"].items())
              + f"; {'identical' if same else 'NOT identical'}); native on this CPU (MKL auto branch "
              f"{r['mkl_auto_branch']}) {r['native_hash']}, native with MKL capped at AVX2 {r['native_hash_mkl_avx2']}")


def _train_slowed(config) -> dict:
    """One section 8 training (a :class:`hr.hybrid_training.HybridTraining`) in this worker: its crossing of 0.95
    in simulator steps and CPU seconds (NaN where it never reached it) and its totals."""
    import torch
    from threadpoolctl import threadpool_limits

    from ..hybrid_training import SUCCESS_TARGET, first_reaching, train_hybrid

    torch.set_num_threads(1)
    with threadpool_limits(limits=1):
        c = train_hybrid(config)["checkpoints"].rename(columns={"timesteps": "learner_steps", "success_rate": "success"})
    return {"sync_interval": config.sync_interval, "seed": config.seed,
            "reached_095": bool(c.success.max() >= SUCCESS_TARGET),
            **{f"{q}_to_095": first_reaching(c, q, success="success") for q in ("simulator_steps", "cpu_s")},
            "simulator_steps": float(c.simulator_steps.iloc[-1]), "cpu_s": float(c.cpu_s.iloc[-1])}


def break_even(tables: str, profile: str, extra_ms: float, workers: int) -> tuple[dict, list[dict]]:
    """Section 10's training break-even checked: section 8's PPO at N = 1 and at its hybrid N, each seed, as they
    are and with every simulator step of the training environment ``extra_ms`` CPU-milliseconds dearer (a busy
    wait, :class:`hr.stepper.SlowedLayout`), all side by side in ``workers`` processes; the price read from
    ``tables`` (a finished run's ``simulators_break_even.csv``: its break-even and the step it measured)."""
    import dataclasses
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context
    from pathlib import Path

    import pandas as pd

    from .context import Context
    from .sections.hybrid_training import hybrid_training_jobs, run_of

    price = pd.read_csv(Path(tables) / "simulators_break_even.csv")
    price = price[price.algo == "ppo"].dropna(subset=["cpu_s"]).iloc[0].to_dict()
    ctx = Context.create(profile, cache_only=True)
    hybrid = [r for j in hybrid_training_jobs(ctx) for r in j.configs if r.algo == "ppo"
              and r.sync_interval == int(price["sync_interval"]) and run_of(r)["model"] == price["model"]]
    configs = [dataclasses.replace(c, sync_interval=n, simulator_extra_ms=e) for e in (extra_ms, 0.0)
               for n in (1, int(price["sync_interval"])) for c in hybrid]
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        runs = list(pool.map(_train_slowed, configs))
    return {**price, "extra_ms": extra_ms}, [{**r, "extra_ms": c.simulator_extra_ms} for r, c in zip(runs, configs)]


def _print_break_even(ap, args) -> None:
    _positive_flags(ap, args, ("--workers",))
    if not args.extra_ms > 0:
        ap.error(f"--extra-ms: must be > 0 (CPU milliseconds added to every simulator step), got {args.extra_ms}")
    from pathlib import Path

    if not (Path(args.tables) / "simulators_break_even.csv").exists():
        ap.error(f"--tables: {args.tables} has no simulators_break_even.csv (run `python run_all.py` first)")
    import pandas as pd

    from .sections.simulators import predicted_ratio

    price, runs = break_even(args.tables, args.profile, args.extra_ms, args.workers)
    df = pd.DataFrame(runs)
    df["cpu_s_censored"] = df.cpu_s_to_095.where(df.reached_095, df.cpu_s)
    df["steps_censored"] = df.simulator_steps_to_095.where(df.reached_095, df.simulator_steps)
    med = df.groupby(["extra_ms", "sync_interval"])[["cpu_s_censored", "steps_censored"]].median()
    n, e = int(price["sync_interval"]), args.extra_ms
    base = {"cpu_s_n1": med.loc[(0.0, 1)].cpu_s_censored, "simulator_steps_n1": med.loc[(0.0, 1)].steps_censored,
            "cpu_s": med.loc[(0.0, n)].cpu_s_censored, "simulator_steps": med.loc[(0.0, n)].steps_censored}
    print(f"PPO, section 8's settings, each seed at N = 1 and N = {n}, as they are and with every simulator step "
          f"{e:g} ms dearer (a busy wait), side by side; the run's break-even: {price['break_even_step_ms']:.3f} ms "
          f"against {price['step_ms_measured']:.3f} ms measured")
    print(df.drop(columns=["cpu_s_censored", "steps_censored"]).to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    print(f"CPU seconds to 0.95, N = {n} over N = 1 (medians over seeds, a seed short of 0.95 at its total): as they are "
          f"{base['cpu_s'] / base['cpu_s_n1']:.3f}; {e:g} ms dearer measured "
          f"{med.loc[(e, n)].cpu_s_censored / med.loc[(e, 1)].cpu_s_censored:.3f}, predicted from the runs as they are "
          f"(C + S e) {predicted_ratio(base, e / 1e3):.3f}, and from the run's tables {predicted_ratio(price, e / 1e3):.3f}")
    for k in (1, n):
        added = med.loc[(e, k)].cpu_s_censored - med.loc[(0.0, k)].cpu_s_censored
        print(f"N = {k}: the dearer steps added {added:.1f} CPU s against {med.loc[(0.0, k)].steps_censored * e / 1e3:.1f} "
              "priced (S e)")


def _print_hybrid_training(ap, args) -> None:
    _positive_flags(ap, args, ("--steps", "--batch", "--interval", "--repeats"))
    rates = hybrid_training(args.steps, args.batch, args.interval, args.repeats)
    base = rates["plain"]
    print(f"PPO (paper's final settings) learning {args.steps} steps, {args.repeats} alternating repeats, one process; "
          f"vectorized: B = {args.batch}, n_steps split over the members")
    print(f"{'environment':22} {'env-steps/s':>12} {'vs plain':>9}")
    for name, rate in rates.items():
        print(f"{name:22} {rate:12.0f} {rate / base:8.2f}x")


def _print_training(ap, args) -> None:
    _positive_flags(ap, args, ("--ppo-steps", "--sac-steps", "--repeats"))
    rows = training(args.ppo_steps, args.sac_steps, args.repeats)
    print(f"{'algo':5} {'steps':>7} {'plain SB3 steps/s':>18} {'hr steps/s':>11} {'ratio hr/SB3':>13} "
          f"{'hr, n_envs':>11} {'steps/s':>8} {'ratio':>6}")
    for r in rows:
        vec = (f"{r['n_envs']:11d} {r['hr_vectorized_steps_per_s']:8.1f} {r['ratio_vectorized_over_sb3']:6.3f}"
               if r["n_envs"] > 1 else f"{'':11} {'':8} {'':6}")
        print(f"{r['algo']:5} {r['timesteps']:7d} {r['plain_sb3_steps_per_s']:18.1f} {r['hr_steps_per_s']:11.1f} "
              f"{r['ratio_hr_over_sb3']:13.3f} {vec}")


def main(argv: list[str] | None = None) -> int:
    from .. import numerics

    numerics.use()  # the report's numerical setting (HR_NUMERICS), before any benchmark loads torch
    ap = _parser()
    args = ap.parse_args(argv)
    import os
    import tempfile

    # plain SB3 makes a new SB3-<time> folder under the temporary directory on every learn(): one folder, removed
    with tempfile.TemporaryDirectory(prefix="hr-bench-sb3-") as logs:
        os.environ.setdefault("SB3_LOGDIR", logs)
        _run(ap, args)
    return 0


def _run(ap, args) -> None:
    {"engine": _print_engine, "hybrid": _print_hybrid, "world-model": _print_world_model,
     "numerics": _print_numerics, "training": _print_training, "hybrid-training": _print_hybrid_training,
     "profile": _print_profile, "margin": _print_margin, "break-even": _print_break_even,
     "verdicts": _print_verdicts}[args.which](ap, args)


if __name__ == "__main__":
    sys.exit(main())
