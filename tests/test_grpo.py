import numpy as np
import pandas as pd
import pytest
import torch as th
from stable_baselines3 import PPO

from hr.controllers import GRPO, load_model, make_model, score_candidates, select_top_k
from hr.controllers.evaluation import run_episodes, summarize


def test_scores_follow_eq5_on_hand_made_candidates():
    position = th.tensor([[0.0, 0.0, 0.0]])
    goal = th.tensor([[0.05, 0.0, 0.0]])
    candidates = th.tensor([[[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]], [[-1.0, 0.0, 0.0]], [[0.5, 0.0, 0.0]]])
    s = score_candidates(position, goal, candidates, step_scale=0.05, action_penalty=0.0)
    assert s.shape == (4, 1)
    np.testing.assert_allclose(s[:, 0].numpy(), [0.0, -np.hypot(0.05, 0.05), -0.10, -0.025], atol=1e-7)
    s = score_candidates(position, goal, candidates, step_scale=0.05, action_penalty=0.1)
    np.testing.assert_allclose(s[:, 0].numpy(), [-0.1, -np.hypot(0.05, 0.05) - 0.1, -0.2, -0.075], atol=1e-7)


def test_top_k_draws_only_and_all_of_the_k_best():
    scores = th.tensor([[0.1], [0.9], [0.5], [0.7], [0.2]])  # best three: indices 1, 3, 2
    g = th.Generator().manual_seed(0)
    picks = [int(select_top_k(scores, 3, g)[0]) for _ in range(300)]
    assert set(picks) == {1, 2, 3}
    assert min(picks.count(i) for i in (1, 2, 3)) > 60  # uniform among the three
    assert int(select_top_k(scores, 1, g)[0]) == 1


def test_top_k_works_per_batch_column():
    scores = th.tensor([[0.0, 5.0], [1.0, 0.0], [2.0, 1.0]])
    assert select_top_k(scores, 1).tolist() == [2, 0]


def _small_grpo(**kw):
    hyper = dict(n_steps=32, batch_size=16, n_epochs=1, group_size=16, top_k=3, action_penalty=0.01)
    hyper.update(kw)
    return make_model("grpo", hyper, seed=0)


def test_grpo_subclasses_ppo_and_round_trips_its_settings(tmp_path):
    assert issubclass(GRPO, PPO)
    model = _small_grpo(group_size=8, top_k=2, action_penalty=0.3)
    model.save(tmp_path / "m.zip")
    loaded = load_model("grpo", tmp_path / "m.zip")
    assert (loaded.policy.group_size, loaded.policy.top_k, loaded.policy.action_penalty) == (8, 2, 0.3)


def test_grpo_refuses_top_k_larger_than_group():
    with pytest.raises(ValueError, match="top_k"):
        _small_grpo(group_size=2, top_k=3)


def test_only_the_executed_action_enters_the_buffer_with_its_current_log_prob():
    from stable_baselines3.common.callbacks import CallbackList

    model = _small_grpo()
    model._setup_learn(total_timesteps=32, callback=None)
    cb = CallbackList([])
    cb.init_callback(model)
    model.collect_rollouts(model.env, cb, model.rollout_buffer, n_rollout_steps=32)
    buf = model.rollout_buffer
    obs = {k: th.as_tensor(v.reshape(32, -1)) for k, v in buf.observations.items()}
    actions = th.as_tensor(buf.actions.reshape(32, -1))
    with th.no_grad():
        values, log_prob, _ = model.policy.evaluate_actions(obs, actions)
    np.testing.assert_allclose(log_prob.numpy(), buf.log_probs.reshape(-1), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(values.numpy().reshape(-1), buf.values.reshape(-1), rtol=1e-5, atol=1e-5)


def test_grouped_choice_is_among_the_best_candidates():
    model = _small_grpo(group_size=64, top_k=1, action_penalty=0.0)
    obs = {"observation": th.zeros(1, 6), "achieved_goal": th.zeros(1, 3), "desired_goal": th.tensor([[0.1, 0, 0]])}
    th.manual_seed(0)
    with th.no_grad():
        a = model.policy._predict(obs, deterministic=False)
    # with 64 candidates from N(0, 1) and top-1, the chosen action points at the goal along +x
    assert a[0, 0] > 0.5 and abs(float(a[0, 1])) < 1.0


def test_deterministic_predict_is_the_actor_mean():
    model = _small_grpo()
    obs = {"observation": np.zeros(6, np.float32), "achieved_goal": np.zeros(3, np.float32),
           "desired_goal": np.array([0.1, 0, 0], np.float32)}
    a1, _ = model.predict(obs, deterministic=True)
    a2, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a1, a2)
    with th.no_grad():
        obs_t, _ = model.policy.obs_to_tensor(obs)
        mean = model.policy.get_distribution(obs_t).distribution.mean.numpy()[0]
    np.testing.assert_allclose(a1, np.clip(mean, -1, 1), atol=1e-6)


class _Oracle:
    """Moves straight at the goal: solves PandaReach in a few steps."""

    def predict(self, obs, deterministic=True):
        d = obs["desired_goal"] - obs["achieved_goal"]
        return np.clip(d / 0.05, -1, 1), None


def test_evaluation_protocol_on_an_oracle_controller():
    eps = run_episodes(_Oracle(), "deterministic", episodes=5, seed=123, max_episode_steps=50)
    assert list(eps["seed"]) == [123, 124, 125, 126, 127]
    s = summarize(eps)
    assert s["success_rate"] == 1.0 and s["length_mean"] < 10
    # sparse reward: -1 per step before the successful one
    np.testing.assert_allclose(eps["reward"], -(eps["length"] - 1))
    again = run_episodes(_Oracle(), "deterministic", episodes=5, seed=123, max_episode_steps=50)
    np.testing.assert_array_equal(eps["final_distance"], again["final_distance"])


class _FailsFarGoals(_Oracle):
    """The oracle, but it never moves for a goal on the far side (x > 0.02): those episodes fail."""

    def predict(self, obs, deterministic=True):
        if obs["desired_goal"][0] > 0.02:
            return np.zeros(3, np.float32), None
        return super().predict(obs, deterministic)


def test_an_evaluation_that_can_no_longer_reach_what_it_needs_ends_at_the_next_block():
    full = run_episodes(_FailsFarGoals(), "deterministic", episodes=60, seed=123, max_episode_steps=50)
    first_failure = int(np.argmax(~full["success"].to_numpy()))
    assert not full["success"].all() and first_failure < 25  # the case this test is about
    cut = run_episodes(_FailsFarGoals(), "deterministic", episodes=60, seed=123, max_episode_steps=50, needed=1.0)
    assert len(cut) == 25  # the first look after the first failure
    pd.testing.assert_frame_equal(cut, full.iloc[:25])  # the first episodes of the full evaluation, unchanged
    # a rate that allows every failure there is: never cut
    allowed = 1.0 - (~full["success"]).sum() / 60
    kept = run_episodes(_FailsFarGoals(), "deterministic", episodes=60, seed=123, max_episode_steps=50, needed=allowed)
    pd.testing.assert_frame_equal(kept, full)
    # a perfect controller is never cut: all 60 episodes
    assert len(run_episodes(_Oracle(), "deterministic", episodes=60, seed=123, max_episode_steps=50, needed=1.0)) == 60
