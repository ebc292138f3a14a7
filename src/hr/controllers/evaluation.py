"""The evaluation protocol (paper, "Baseline Controller Performance under Real Environment Interaction").

Episodes run on PandaReach-v3 with its time limit; episode i is reset with seed ``base + i`` so every
controller meets the same goals. PPO and SAC act deterministically; GRPO in one of two modes:
``deterministic`` (actor mean) or ``grouped`` (grouped candidate selection, as in training).
Metrics are measured on the simulator's own state: success is panda-gym's ``is_success`` at the last step
(distance < 0.05 m, and the episode ends on success), reward is the sum of the sparse rewards.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..envs import goal_distance, make_env

MODES = ("deterministic", "grouped")


def check_mode(algo: str, mode: str) -> None:
    allowed = MODES if algo == "grpo" else ("deterministic",)
    if mode not in allowed:
        raise ValueError(f"mode: {algo} supports {', '.join(allowed)}, got {mode!r}")


BLOCK = 25  # episodes between two looks of an evaluation that may end early (run_episodes' ``needed``)


def run_episodes(model, mode: str, episodes: int, seed: int, max_episode_steps: int, env=None,
                 needed: float | None = None) -> pd.DataFrame:
    """One row per episode: seed, success, reward, length, initial and final goal distance.

    ``needed``: the evaluation only asks whether the success rate over the ``episodes`` reaches ``needed``;
    after every :data:`BLOCK` episodes it ends once more episodes failed than ``needed`` allows (the rate over
    all of them could no longer reach it), so the episodes it ran are the first ones of the full evaluation,
    random stream included, and the answer is the same."""
    env = env or make_env(max_episode_steps)
    deterministic = mode == "deterministic"
    allowed = None if needed is None else int(np.floor((1.0 - needed) * episodes + 1e-9))
    import torch as th  # here, not at the top: the report's notebooks read this module without loading torch

    th.manual_seed(seed)  # grouped selection draws candidates from torch's generator
    rows: list[dict] = []
    failures = 0
    for i in range(episodes):
        if allowed is not None and i and i % BLOCK == 0 and failures > allowed:
            break
        obs, _ = env.reset(seed=seed + i)
        initial = goal_distance(obs)
        reward, length, info = 0.0, 0, {}
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=deterministic)
            obs, r, terminated, truncated, info = env.step(action)
            reward += float(r)
            length += 1
            done = terminated or truncated
        rows.append({
            "episode": i, "seed": seed + i, "success": bool(info.get("is_success", False)),
            "reward": reward, "length": length, "initial_distance": initial, "final_distance": goal_distance(obs),
        })
        failures += not rows[-1]["success"]
    return pd.DataFrame(rows)


def summarize(episodes: pd.DataFrame) -> dict[str, float]:
    """The columns of the controller evaluation table for a set of episodes."""
    return {
        "episodes": int(len(episodes)),
        "success_rate": float(episodes["success"].mean()),
        "reward_mean": float(episodes["reward"].mean()),
        "reward_std": float(episodes["reward"].std(ddof=0)),
        "length_mean": float(episodes["length"].mean()),
        "length_std": float(episodes["length"].std(ddof=0)),
        "final_distance_mean": float(np.mean(episodes["final_distance"])),
    }


def policy_fn(model, algo: str):
    """The controller as the rest of the pipeline uses it: observation -> action.

    PPO and SAC act deterministically; GRPO with grouped selection (the paper's mode for every experiment
    after the controller evaluation)."""
    deterministic = algo != "grpo"

    def act(obs):
        return model.predict(obs, deterministic=deterministic)[0]

    return act
