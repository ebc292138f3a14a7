import math

import gymnasium as gym
import numpy as np
import pytest

from hr import rollout
from hr.envs import ActionRepeat, make_env


class LinearModel:
    """A stand-in world model: the commanded displacement, about half of 0.05 * a."""

    def predict_delta(self, state, action):
        return 0.023 * np.asarray(action, dtype=np.float64)


class CountingEnv(gym.Wrapper):
    """Counts simulator steps of a real PandaReach."""

    def __init__(self, horizon):
        super().__init__(make_env(horizon))
        self.steps = 0

    def step(self, action):
        self.steps += 1
        return self.env.step(action)


def toward_goal(obs):
    return np.clip((obs["desired_goal"] - obs["achieved_goal"]) / 0.05, -1, 1)


@pytest.mark.parametrize("horizon, n", [(20, 1), (20, 3), (20, 7), (20, 20), (20, 25), (17, 5)])
def test_simulator_steps_equal_ceil_t_over_n(horizon, n):
    env = CountingEnv(horizon)
    rec = rollout.hybrid_rollout(env, toward_goal, LinearModel(), n, horizon, seed=0)
    assert env.steps == math.ceil(horizon / n) == rec.real.sum()
    assert rec.real[0] and all(rec.real[t] == (t % n == 0) for t in range(horizon))
    assert len(rec.distance) == horizon  # reaching the goal does not end the rollout


def test_n1_hybrid_is_the_pure_simulator_rollout():
    rec = rollout.hybrid_rollout(make_env(15), toward_goal, LinearModel(), 1, 15, seed=3)
    env = make_env(15)
    obs, _ = env.reset(seed=3)
    positions = [obs["observation"][:3]]
    for _ in range(15):
        obs, *_ = env.step(toward_goal(obs))
        positions.append(obs["observation"][:3])
    np.testing.assert_array_equal(rec.observed, np.asarray(positions, dtype=np.float64))
    np.testing.assert_array_equal(rec.observed, rec.simulator)


def test_imagined_observations_keep_the_goal_and_the_simulator_waits():
    seen = []

    def recording(obs):
        seen.append({k: np.array(v) for k, v in obs.items()})
        return toward_goal(obs)

    rec = rollout.hybrid_rollout(make_env(12), recording, LinearModel(), 4, 12, seed=1)
    goals = np.array([o["desired_goal"] for o in seen])
    np.testing.assert_array_equal(goals, np.repeat(goals[:1], len(goals), axis=0))
    for t in range(1, 12):  # the controller saw the observed state
        np.testing.assert_allclose(seen[t]["achieved_goal"], rec.observed[t], atol=1e-6)
    for t in range(12):  # the simulated arm only moves at real steps
        if not rec.real[t]:
            np.testing.assert_array_equal(rec.simulator[t + 1], rec.simulator[t])
    s = rec.summary()
    assert s["simulator_steps"] == 3 and s["length"] == 12


def test_frame_skip_1_equals_the_plain_rollout():
    plain = rollout.hybrid_rollout(make_env(25), toward_goal, LinearModel(), 1, 25, seed=5).summary()
    skip1 = rollout.frame_skip_rollout(make_env(25), toward_goal, 1, 25, seed=5)
    for key in ("any_time_success", "final_state_success", "reward", "final_distance", "length"):
        assert skip1[key] == plain[key], key  # the same simulator steps from the same reset: equal, not close
    assert skip1["any_time_success_every_step"] == plain["any_time_success"] and skip1["policy_calls"] == 25
    assert plain["reward"] > -25 and plain["final_distance"] < 0.05  # the controller reaches the goal: not vacuous


def test_action_repeat_steps_the_simulator_k_times_per_decision():
    inner = CountingEnv(40)
    wrapped = ActionRepeat(inner, 5)
    wrapped.reset(seed=0)
    _, reward, *_ = wrapped.step(np.zeros(3))
    assert inner.steps == 5 and reward == pytest.approx(-5.0)
    r = rollout.frame_skip_rollout(make_env(23), toward_goal, 5, 23, seed=0)
    assert r["length"] == 23 and r["policy_calls"] == 5


@pytest.mark.parametrize("kwargs, message", [
    ({"sync_interval": 0}, "sync_interval: must be an integer >= 1, got 0"),
    ({"sync_interval": -3}, "sync_interval: must be an integer >= 1, got -3"),
    ({"sync_interval": 2.5}, "sync_interval: must be an integer >= 1, got 2.5"),
    ({"horizon": 0}, "horizon: must be an integer >= 1, got 0"),
    ({"horizon": -1}, "horizon: must be an integer >= 1, got -1"),
])
def test_bad_n_and_t_are_refused(kwargs, message):
    args = {"sync_interval": 2, "horizon": 10, **kwargs}
    with pytest.raises(ValueError) as e:
        rollout.hybrid_rollout(make_env(10), toward_goal, LinearModel(), seed=0, **args)
    assert str(e.value) == message


def test_bad_frame_skip_is_refused():
    with pytest.raises(ValueError, match=r"^frame_skip: must be an integer >= 1, got 0$"):
        rollout.frame_skip_rollout(make_env(10), toward_goal, 0, 10, seed=0)
    with pytest.raises(ValueError, match=r"^frame_skip: must be an integer >= 1, got 0$"):
        ActionRepeat(make_env(10), 0)


def test_implied_speedup_from_component_costs():
    import pandas as pd

    from hr.cost_model import implied_speedup

    costs = pd.Series({"policy_ms": 0.2, "simulator_ms": 1.2, "world_model_ms": 0.05, "synthetic_observation_ms": 0.0})
    assert implied_speedup(costs, 500, 1) == pytest.approx(1.0)
    # N = 100: 5 simulator steps, 495 model steps
    expected = 500 * 1.4 / (500 * 0.2 + 5 * 1.2 + 495 * 0.05)
    assert implied_speedup(costs, 500, 100) == pytest.approx(expected)


def _panda_path(env, seed, steps=30):
    """The end effector read back from PyBullet (not from the observation) along a fixed action sequence."""
    import pybullet

    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    u = env.unwrapped
    body, link = u.sim._bodies_idx[u.robot.body_name], u.robot.ee_link
    out = []
    for a in rng.uniform(-1, 1, (steps, 3)).astype(np.float32):
        env.step(a)
        out.append(pybullet.getLinkState(body, link, physicsClientId=u.sim.physics_client._client)[0])
    return np.asarray(out)


def test_the_caching_client_makes_the_same_simulation_and_still_closes():
    from pybullet_utils.bullet_client import BulletClient

    from hr.envs import CachingClient

    fast, plain = make_env(), make_env()
    plain.unwrapped.sim.physics_client.__class__ = BulletClient  # what panda-gym makes
    assert type(fast.unwrapped.sim.physics_client) is CachingClient
    np.testing.assert_array_equal(_panda_path(fast, 7), _panda_path(plain, 7))
    client = fast.unwrapped.sim.physics_client
    assert "stepSimulation" in vars(client)  # kept after the first step
    fast.close()
    assert client._client == -1 and "disconnect" not in vars(client)


def _record(distances, real=None):
    """A HybridRecord whose observed state after step t is ``distances[t]`` metres from the goal along x."""
    from hr.records import HybridRecord

    d = np.asarray(distances, dtype=float)
    observed = np.zeros((len(d) + 1, 3))
    observed[0, 0], observed[1:, 0] = 0.5, d
    simulator = observed.copy()
    simulator[-1, 0] = 0.2
    real = np.ones(len(d), bool) if real is None else np.asarray(real)
    return HybridRecord(real, observed, simulator, np.zeros((len(d), 3)), -(d > 0.05).astype(float), np.zeros(3))


def test_the_summarys_final_state_verdict_is_the_last_steps():
    """Final-state success is decided on the observed state after the LAST step only (Table 5, section 5's fidelity
    goal): a record that was within 0.05 m one step before the end but not at it fails, one that only gets there at
    the last step succeeds; any-time success is any step's."""
    left = _record([0.3, 0.04, 0.06], real=[True, False, False]).summary()
    assert left["final_state_success"] is False and left["any_time_success"] is True
    assert left["final_distance"] == 0.06 and left["length"] == 3 and left["reward"] == -2.0
    assert left["simulator_final_distance"] == 0.2 and left["simulator_steps"] == 1
    arrived = _record([0.3, 0.2, 0.049]).summary()
    assert arrived["final_state_success"] is True and arrived["any_time_success"] is True
    assert arrived["final_distance"] == 0.049 and arrived["simulator_steps"] == 3
    never = _record([0.3, 0.2, 0.06]).summary()
    assert never["final_state_success"] is False and never["any_time_success"] is False
    edge = _record([0.3, 0.05]).summary()  # eq. 13 is strict: exactly 0.05 m is not success
    assert edge["final_state_success"] is False and edge["any_time_success"] is False
    coarse = _record([0.3, 0.04, 0.06, 0.2, 0.3]).coarse_summary(2)  # the policy observes after steps 2, 4 and 5
    assert coarse["final_state_success"] is False and coarse["any_time_success"] is True
    assert coarse["policy_calls"] == 3 and coarse["final_distance"] == 0.3
    assert _record([0.3, 0.04, 0.06, 0.2, 0.01]).coarse_summary(2)["final_state_success"] is True


def test_a_prefix_is_the_first_steps_of_every_field_and_refuses_a_longer_horizon():
    """HybridRecord.prefix(h): real, actions and rewards cut to h steps, the positions to h + 1 rows (the reset
    row kept), the goal as it is; its summary is the one of a rollout of h steps (final state: row h)."""
    from hr.records import HybridRecord

    t = 6
    rng = np.random.default_rng(3)
    real = np.array([True, False, False, True, False, False])
    observed, simulator = rng.normal(size=(t + 1, 3)), rng.normal(size=(t + 1, 3))
    actions, rewards, goal = rng.normal(size=(t, 3)), -np.ones(t), observed[4].copy()
    rec = HybridRecord(real, observed, simulator, actions, rewards, goal)
    p = rec.prefix(4)
    assert np.array_equal(p.real, real[:4]) and np.array_equal(p.actions, actions[:4])
    assert np.array_equal(p.rewards, rewards[:4]) and np.array_equal(p.goal, goal)
    assert np.array_equal(p.observed, observed[:5]) and np.array_equal(p.simulator, simulator[:5])
    s = p.summary()
    assert s["final_state_success"] and s["final_distance"] == 0.0 and s["length"] == 4  # row 4 is the goal
    assert rec.summary()["final_distance"] == np.linalg.norm(observed[6] - goal)  # the whole rollout's: row 6
    full = rec.prefix(t)
    assert np.array_equal(full.observed, observed) and np.array_equal(full.real, real)
    with pytest.raises(ValueError, match=r"^horizon: at most the rollout's 6 steps, got 7$"):
        rec.prefix(7)
    with pytest.raises(ValueError, match=r"^horizon: must be an integer >= 1, got 0$"):
        rec.prefix(0)


def test_the_coarse_summary_is_strict_at_the_threshold_and_counts_every_steps_passage_and_the_simulator_reads_its_own():
    """The frame-skip baseline's metrics from a record (mutation survivors of hr.records): exactly 0.05 m is not
    success, in any of the three; passing through the goal between the policy's observations counts for
    ``any_time_success_every_step`` only; the simulator's final distance is measured to a goal away from the origin."""
    edge = _record([0.3, 0.05, 0.05, 0.05]).coarse_summary(2)
    assert (edge["any_time_success"], edge["any_time_success_every_step"], edge["final_state_success"]) == (False,) * 3
    between = _record([0.3, 0.3, 0.01, 0.3]).coarse_summary(2)  # observed after steps 2 and 4 only (indices 1, 3)
    assert between["any_time_success_every_step"] is True and between["any_time_success"] is False
    from hr.records import HybridRecord

    goal = np.array([0.1, -0.2, 0.3])
    observed = np.tile(goal, (3, 1))
    simulator = observed + np.array([0.0, 0.03, 0.04])
    s = HybridRecord(np.ones(2, bool), observed, simulator, np.zeros((2, 3)), np.zeros(2), goal).summary()
    assert s["simulator_final_distance"] == pytest.approx(0.05) and s["final_distance"] == 0.0
