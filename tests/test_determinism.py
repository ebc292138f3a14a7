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


def test_the_flat_mode_switch_trains_the_same_sac_and_sets_the_same_flags(monkeypatch):
    from hr.controllers import training

    a = train("sac", HYPER["sac"], 120, seed=3)
    policy = a.model.policy
    assert "set_training_mode" in vars(policy)  # make_model put the flat switch in place
    policy.set_training_mode(True)
    assert policy.training and policy.actor.training and all(m.training for m in policy.critic.modules())
    assert not any(m.training for m in policy.critic_target.modules())  # the target critic untouched, as in SB3
    policy.set_training_mode(False)
    assert not any(m.training for m in policy.modules())
    monkeypatch.setattr(training, "flat_mode_switch", lambda policy: None)  # SB3's own recursive switch
    b = train("sac", HYPER["sac"], 120, seed=3)
    assert "set_training_mode" not in vars(b.model.policy)
    for (name, pa), pb in zip(a.model.policy.state_dict().items(), b.model.policy.state_dict().values()):
        assert th.equal(pa, pb), name
