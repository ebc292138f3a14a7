"""Training twice with one seed gives the same controller (as SB3's own tests/test_deterministic.py)."""

import pytest
import torch as th

from hr.controllers.training import train

HYPER = {
    "ppo": {"learning_rate": 3e-4, "gamma": 0.98, "n_steps": 128, "batch_size": 64},
    "sac": {"learning_rate": 1e-3, "gamma": 0.98, "batch_size": 32, "learning_starts": 50},
    "grpo": {"n_steps": 128, "batch_size": 64, "n_epochs": 2, "group_size": 8, "top_k": 3},
}


@pytest.mark.parametrize("algo, steps", [("ppo", 256), ("sac", 120), ("grpo", 256)])
def test_same_seed_same_controller(algo, steps):
    # several 50-step episodes: the unseeded resets after the first must repeat too
    a = train(algo, HYPER[algo], steps, seed=1, eval_freq=steps // 2, eval_episodes=2, eval_seed=9,
              eval_mode="grouped" if algo == "grpo" else "deterministic")
    b = train(algo, HYPER[algo], steps, seed=1, eval_freq=steps // 2, eval_episodes=2, eval_seed=9,
              eval_mode="grouped" if algo == "grpo" else "deterministic")
    for (name, pa), pb in zip(a.model.policy.state_dict().items(), b.model.policy.state_dict().values()):
        assert th.equal(pa, pb), name
    from hr.report.compare import untimed

    assert untimed(a.checkpoints).equals(untimed(b.checkpoints))  # wall and CPU seconds aside
