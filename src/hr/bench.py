"""Benchmarks that print ratios measured side by side in one process (``python -m hr.bench --help``).

Absolute times on a shared machine are noise; ratios of alternating measurements in one process are not.

    python -m hr.bench training            # hr's training path against plain SB3, PPO and SAC
    python -m hr.bench world-model         # world-model training time; inference vs one simulator step
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time


def _plain_sb3(algo: str, hyper: dict, timesteps: int, seed: int) -> float:
    import gymnasium as gym
    import panda_gym  # noqa: F401
    from stable_baselines3 import PPO, SAC

    cls = {"ppo": PPO, "sac": SAC}[algo]
    model = cls("MultiInputPolicy", gym.make("PandaReach-v3"), seed=seed, verbose=0, device="cpu", **hyper)
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    return time.perf_counter() - t0


def _through_hr_train(algo: str, hyper: dict, timesteps: int, seed: int) -> float:
    """hr's full ``train`` entry point (progress reporting on, checkpoint evaluation off)."""
    from .controllers.training import train

    t0 = time.perf_counter()
    train(algo, hyper, timesteps, seed, stage="bench")
    return time.perf_counter() - t0


def training(ppo_steps: int, sac_steps: int, repeats: int) -> list[dict]:
    import torch

    from .context import Context
    from .controllers.section import final_hyper

    torch.set_num_threads(1)
    ctx = Context.create("paper")
    rows = []
    for algo, steps in (("ppo", ppo_steps), ("sac", sac_steps)):
        hyper = final_hyper(ctx, algo)
        plain, ours = [], []
        for r in range(repeats):  # alternate, so drifts in machine load hit both sides alike
            plain.append(_plain_sb3(algo, hyper, steps, seed=r))
            ours.append(_through_hr_train(algo, hyper, steps, seed=r))
        p, o = statistics.median(plain), statistics.median(ours)
        rows.append({"algo": algo, "timesteps": steps, "repeats": repeats, "plain_sb3_steps_per_s": steps / p,
                     "hr_steps_per_s": steps / o, "ratio_hr_over_sb3": p / o})
    return rows


def world_model(transitions: int, epochs: int, repeats: int) -> dict:
    """Training time of the paper's world model, and batch-1 inference beside one PandaReach step."""
    import numpy as np
    import pandas as pd
    import torch

    from . import world_model as wm
    from .datasets import COLUMNS
    from .envs import make_env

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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hr.bench", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="which", required=True)
    t = sub.add_parser("training", help="training throughput through hr vs plain SB3 (ratio >= 0.95 expected)")
    t.add_argument("--ppo-steps", type=int, default=8192)
    t.add_argument("--sac-steps", type=int, default=1500)
    t.add_argument("--repeats", type=int, default=3)
    w = sub.add_parser("world-model", help="world-model training time and inference cost vs a simulator step")
    w.add_argument("--transitions", type=int, default=125_000)
    w.add_argument("--epochs", type=int, default=50)
    w.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    if args.which == "world-model":
        r = world_model(args.transitions, args.epochs, args.repeats)
        print(f"world-model training: {r['transitions']} transitions x {r['epochs']} epochs, MLP 6-256-256-3, "
              f"batch 256, 1 thread: {r['train_s']:.1f} s (goal <= 120 s)")
        print(f"batch-1 world-model step (WorldModel.predict_delta, the rollouts' path): {r['model_step_us']:.1f} us")
        print(f"one PandaReach-v3 step (same run):                                 {r['simulator_step_us']:.1f} us")
        print(f"simulator step / model step: {r['simulator_over_model']:.1f}x (paper: 1.53 ms / 0.085 ms = 18x)")
    if args.which == "training":
        for name, v in (("--ppo-steps", args.ppo_steps), ("--sac-steps", args.sac_steps), ("--repeats", args.repeats)):
            if v <= 0:
                ap.error(f"{name}: must be > 0, got {v}")
        rows = training(args.ppo_steps, args.sac_steps, args.repeats)
        print(f"{'algo':5} {'steps':>7} {'plain SB3 steps/s':>18} {'hr steps/s':>11} {'ratio hr/SB3':>13}")
        for r in rows:
            print(f"{r['algo']:5} {r['timesteps']:7d} {r['plain_sb3_steps_per_s']:18.1f} {r['hr_steps_per_s']:11.1f} "
                  f"{r['ratio_hr_over_sb3']:13.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
