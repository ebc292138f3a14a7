"""hr.rollout's open-loop drift, imagination-only control, the sparse reward and the reference loops' refusals,
each read back from PyBullet or from what the model and the controller were handed (issue 42: mutation survivors)."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from hr import rollout
from hr.envs import make_env
from hr.guards import NonFiniteError


class ConstantModel:
    """A world model that moves the state by ``delta`` every step and keeps what it was asked."""

    def __init__(self, delta):
        self.delta, self.calls = np.asarray(delta, dtype=np.float64), []

    def predict_delta(self, state, action):
        self.calls.append((np.array(state, copy=True), np.array(action, copy=True)))
        return self.delta.copy()


class NaNAfter(ConstantModel):
    def __init__(self, steps):
        super().__init__([0.001, 0.0, 0.0])
        self.steps = steps

    def predict_delta(self, state, action):
        out = super().predict_delta(state, action)
        return out * np.nan if len(self.calls) > self.steps else out


class Recording:
    """A controller that acts ``scale`` times a fixed direction (beyond the action bounds where scale > 1), draws
    from torch's generator where ``noisy`` (as GRPO's grouped selection does) and keeps every observation."""

    def __init__(self, scale=1.0, noisy=False):
        self.scale, self.noisy, self.seen = scale, noisy, []

    def __call__(self, obs):
        self.seen.append({k: np.array(v, copy=True) for k, v in obs.items()})
        a = self.scale * np.array([0.6, -0.4, 0.2])
        return a + (torch.rand(3).numpy() - 0.5) if self.noisy else a


def _resets(seed, trials, horizon):
    env = make_env(horizon)
    return [env.reset(seed=seed + i)[0] for i in range(trials)]


@pytest.mark.parametrize("kwargs, message", [
    ({"trials": 0}, "trials: must be an integer >= 1, got 0"),
    ({"seed": -1}, "seed: must be an integer >= 0, got -1"),
    ({"seed": 1.5}, "seed: must be an integer >= 0, got 1.5"),
    ({"horizon": 0}, "horizon: must be an integer >= 1, got 0"),
])
def test_drift_refuses_bad_trials_seed_and_horizon_on_one_line(kwargs, message):
    args = {"trials": 1, "horizon": 3, "seed": 0, **kwargs}
    with pytest.raises(ValueError) as e:
        rollout.drift(Recording(), ConstantModel([0, 0, 0]), **args)
    assert str(e.value) == message


@pytest.mark.parametrize("horizons, message", [
    (5, "horizons: need a non-empty list of integers >= 1, got 5"),
    ([], "horizons: need a non-empty list of integers >= 1, got []"),
    ([3, 0], "horizons entry: must be an integer >= 1, got 0"),
])
def test_imagination_refuses_bad_horizons_on_one_line(horizons, message):
    with pytest.raises(ValueError) as e:
        rollout.imagination(Recording(), ConstantModel([0, 0, 0]), 1, horizons, seed=0)
    assert str(e.value) == message
    with pytest.raises(ValueError, match="^trials: must be an integer >= 1, got 0$"):
        rollout.imagination(Recording(), ConstantModel([0, 0, 0]), 0, [3], seed=0)


def test_drift_is_the_distance_from_pybullet_to_the_models_state_accumulated_in_float64():
    """Seed 0 is allowed; each trial t resets with seed + t; the controller is handed the imagined state (float32)
    over the reset's other fields; its actions are clipped to [-1, 1] before model and simulator see them; the
    model's state accumulates in float64 (a step of 1e-9 m would vanish in float32 at 0.3 m)."""
    step = np.array([1e-9, -2e-9, 3e-9])
    model, policy = ConstantModel(step), Recording(scale=5.0)
    d = rollout.drift(policy, model, trials=2, horizon=4, seed=0)
    assert d.shape == (2, 4)
    env = make_env(4)
    for i, reset in enumerate(_resets(0, 2, 4)):
        env.reset(seed=i)
        start = np.asarray(reset["observation"][:3], dtype=np.float64)
        imagined = start
        for t in range(4):
            state, action = model.calls[4 * i + t]
            np.testing.assert_array_equal(action, [1.0, -1.0, 1.0])  # 5 x (0.6, -0.4, 0.2), clipped
            np.testing.assert_array_equal(state, imagined)
            seen = policy.seen[4 * i + t]
            np.testing.assert_array_equal(seen["observation"][:3], imagined.astype(np.float32))
            assert not t or not np.array_equal(imagined, start)  # 1e-9 steps kept: float64
            real, *_ = env.step(action)
            imagined = imagined + step
            assert d[i, t] == np.linalg.norm(np.asarray(real["observation"][:3]) - imagined)
            np.testing.assert_array_equal(seen["observation"][3:], reset["observation"][3:])
            np.testing.assert_array_equal(seen["desired_goal"], reset["desired_goal"])
    assert (np.diff(d, axis=1) != 0).all()  # the simulator's arm moves: the distances are not all one number


def test_drift_seeds_each_trials_reset_and_controller_with_seed_plus_its_index():
    both = rollout.drift(Recording(noisy=True), ConstantModel([0.002, 0, 0]), trials=2, horizon=3, seed=4)
    second = rollout.drift(Recording(noisy=True), ConstantModel([0.002, 0, 0]), trials=1, horizon=3, seed=5)
    np.testing.assert_array_equal(both[1], second[0])
    assert not np.array_equal(both[0], both[1])


def test_drift_names_the_step_where_the_models_state_went_non_finite():
    with pytest.raises(NonFiniteError, match=r"^step 2: world-model state is not finite \(nan\); the rollout stops here$"):
        rollout.drift(Recording(), NaNAfter(2), trials=1, horizon=5, seed=0)


def test_imagination_reads_each_horizon_off_one_rollout_and_replays_its_actions_on_pybullet():
    step = np.array([0.004, -0.002, 0.001])
    model, policy = ConstantModel(step), Recording(scale=3.0)
    df = rollout.imagination(policy, model, trials=2, horizons=[5, 2, 5], seed=0)
    assert list(df.columns) == ["trial", "horizon", "initial_distance", "final_distance", "simulator_final_distance"]
    assert df[["trial", "horizon"]].values.tolist() == [[0, 2], [0, 5], [1, 2], [1, 5]]  # sorted, once each
    assert len(model.calls) == 10  # one 5-step rollout per trial
    env = make_env(5)
    for i, reset in enumerate(_resets(0, 2, 5)):
        goal = np.asarray(reset["desired_goal"], dtype=np.float64)
        start = np.asarray(reset["observation"][:3], dtype=np.float64)
        rows = df[df.trial == i].set_index("horizon")
        assert rows.initial_distance.tolist() == [np.linalg.norm(start - goal)] * 2
        env.reset(seed=i)
        state = start
        for t in range(5):
            np.testing.assert_array_equal(model.calls[5 * i + t][0], state)
            np.testing.assert_array_equal(model.calls[5 * i + t][1], np.clip(3.0 * np.array([0.6, -0.4, 0.2]), -1, 1))
            np.testing.assert_array_equal(policy.seen[5 * i + t]["observation"][:3], state.astype(np.float32))
            real, *_ = env.step(model.calls[5 * i + t][1])
            state = state + step
            if t + 1 in rows.index:
                assert rows.final_distance[t + 1] == np.linalg.norm(state - goal)
                assert rows.simulator_final_distance[t + 1] == np.linalg.norm(
                    np.asarray(real["achieved_goal"]) - goal)
    no_replay = rollout.imagination(Recording(scale=3.0), ConstantModel(step), trials=2, horizons=[2, 5], seed=0,
                                    replay=False)
    assert "simulator_final_distance" not in no_replay
    np.testing.assert_array_equal(no_replay.final_distance, df.final_distance)


def test_imagination_seeds_each_trial_and_names_a_non_finite_state_or_action():
    both = rollout.imagination(Recording(noisy=True), ConstantModel([0.002, 0, 0]), 2, [3], seed=4)
    second = rollout.imagination(Recording(noisy=True), ConstantModel([0.002, 0, 0]), 1, [3], seed=5)
    assert both.iloc[1, 2:].tolist() == second.iloc[0, 2:].tolist()
    with pytest.raises(NonFiniteError, match=r"^step 1: world-model state is not finite \(nan\)"):
        rollout.imagination(Recording(), NaNAfter(1), 1, [4], seed=0)
    with pytest.raises(NonFiniteError, match=r"^step 0: action is not finite \(nan\)"):
        rollout.imagination(lambda o: np.full(3, np.nan), ConstantModel([0, 0, 0]), 1, [4], seed=0)


def test_the_sparse_reward_is_panda_gyms_and_refuses_nan():
    assert rollout.sparse_reward(0.0) == 0.0 and rollout.sparse_reward(0.05) == 0.0  # panda-gym: -(d > 0.05)
    assert rollout.sparse_reward(0.0500001) == -1.0 and rollout.sparse_reward(3.0) == -1.0
    assert type(rollout.sparse_reward(0.2)) is float
    with pytest.raises(NonFiniteError, match=r"^goal distance is not finite \(nan\)"):
        rollout.sparse_reward(float("nan"))


def test_a_synthetic_observation_is_float32_like_panda_gyms():
    obs = {"observation": np.arange(6, dtype=np.float64), "achieved_goal": np.zeros(3, np.float32),
           "desired_goal": np.ones(3, np.float32)}
    s = rollout.synthetic_observation(obs, np.array([0.1, 0.2, 0.3]))
    assert s["observation"].dtype == np.float32 and s["achieved_goal"].dtype == np.float32
    np.testing.assert_array_equal(s["achieved_goal"], np.float32([0.1, 0.2, 0.3]))
    s["achieved_goal"][0] = 9.0  # the two are separate arrays
    assert s["observation"][0] == np.float32(0.1)


def test_the_reference_loop_steps_pybullet_every_nth_step_and_needs_only_those_steps_of_time_limit():
    model = ConstantModel([0.001, 0.0, 0.0])
    rec = rollout.hybrid_rollout(make_env(3), Recording(), model, 4, 10, seed=0)  # real at t = 0, 4, 8
    assert rec.real.tolist() == [t % 4 == 0 for t in range(10)]
    assert rollout.hybrid_rollout(make_env(3), Recording(), model, 4, 10, seed=0, record=False) is None
    with pytest.raises(ValueError, match=r"^env: its time limit is 3 steps, the rollout needs 4;"):
        rollout.hybrid_rollout(make_env(3), Recording(), model, 3, 10, seed=0)
    goal = rec.goal
    for t in range(10):  # imagined steps earn the sparse reward of the model's state; real ones PyBullet's
        if not rec.real[t]:
            assert rec.rewards[t] == -float(np.linalg.norm(rec.observed[t + 1] - goal) > 0.05)


def test_the_frame_skip_baseline_needs_its_whole_horizon_of_time_limit_and_measures_in_float64():
    with pytest.raises(ValueError, match=r"^env: its time limit is 9 steps, the rollout needs 10;"):
        rollout.frame_skip_rollout(make_env(9), Recording(), 2, 10, seed=0)
    r = rollout.frame_skip_rollout(make_env(10), Recording(scale=4.0), 3, 10, seed=0)
    assert r["length"] == 10 and r["policy_calls"] == 4  # blocks of 3, 3, 3, 1
    env = make_env(10)
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step(np.clip(4.0 * np.array([0.6, -0.4, 0.2]), -1, 1))
    goal = np.asarray(obs["desired_goal"], dtype=np.float64)
    assert r["final_distance"] == np.linalg.norm(np.asarray(obs["achieved_goal"], dtype=np.float64) - goal)


class Float32Model(ConstantModel):
    """A world model whose deltas are float32, as hr.WorldModel's are."""

    def predict_delta(self, state, action):
        return super().predict_delta(state, action).astype(np.float32)


def test_drift_and_imagination_accumulate_a_float32_models_deltas_in_float64():
    """A model of float32 deltas (hr.WorldModel's) moves a float64 state: steps of 1e-9 m, which a float32 state at
    0.3 m would lose, are kept, in both loops."""
    step = np.array([1e-9, -2e-9, 3e-9], np.float32)
    model = Float32Model(step)
    d = rollout.drift(Recording(), model, trials=1, horizon=3, seed=0)
    start = np.asarray(_resets(0, 1, 3)[0]["observation"][:3], dtype=np.float64)
    for t, (state, _) in enumerate(model.calls):
        assert state.dtype == np.float64
        np.testing.assert_array_equal(state, start + t * step.astype(np.float64))
    assert d.shape == (1, 3)
    model = Float32Model(step)
    df = rollout.imagination(Recording(), model, trials=1, horizons=[3], seed=0, replay=False)
    goal = np.asarray(_resets(0, 1, 3)[0]["desired_goal"], dtype=np.float64)
    assert df.final_distance.iloc[0] == np.linalg.norm(start + 3 * step.astype(np.float64) - goal)
    assert [s.dtype for s, _ in model.calls] == [np.float64] * 3


def test_imagination_refuses_a_non_finite_action_itself_without_a_replay():
    """The controller's NaN is refused where it is made, not left to the replay's simulator or to the model."""
    with pytest.raises(NonFiniteError, match=r"^step 0: action is not finite \(nan\)"):
        rollout.imagination(lambda o: np.full(3, np.nan), ConstantModel([0, 0, 0]), 1, [4], seed=0, replay=False)


class CountingResets(gym.Wrapper):
    """An environment whose resets are counted and whose stepped actions are kept."""

    def __init__(self, env):
        super().__init__(env)
        self.resets, self.actions = 0, []

    def reset(self, **kwargs):
        self.resets += 1
        return self.env.reset(**kwargs)

    def step(self, action):
        self.actions.append(np.array(action, copy=True))
        return self.env.step(action)


def test_the_reference_loop_starts_from_the_callers_reset_clips_its_actions_and_records_a_boolean_mask():
    env = CountingResets(make_env(10))
    start = env.reset(seed=3)[0]
    rec = rollout.hybrid_rollout(env, Recording(scale=-5.0), ConstantModel([0.001, 0.0, 0.0]), 2, 6, seed=3,
                                 start=start)
    assert env.resets == 1  # the caller's reset only: the loop starts from its observation
    assert rec.real.dtype == bool and rec.real.tolist() == [True, False] * 3
    np.testing.assert_array_equal(rec.actions, np.tile([-1.0, 1.0, -1.0], (6, 1)))  # -5 x (0.6, -0.4, 0.2), clipped
    assert all(np.array_equal(a, [-1.0, 1.0, -1.0]) for a in env.actions)  # what PyBullet was handed
    env = CountingResets(make_env(10))
    rec = rollout.hybrid_rollout(env, Recording(scale=5.0), ConstantModel([0.001, 0.0, 0.0]), 2, 4, seed=3)
    np.testing.assert_array_equal(rec.actions, np.tile([1.0, -1.0, 1.0], (4, 1)))
    assert env.resets == 1 and all(np.array_equal(a, [1.0, -1.0, 1.0]) for a in env.actions)
    with pytest.raises(NonFiniteError, match=r"^step 0: action is not finite \(nan\)"):
        rollout.hybrid_rollout(make_env(10), lambda o: np.full(3, np.nan), ConstantModel([0, 0, 0]), 2, 4, seed=3)


def test_the_frame_skip_baseline_refuses_a_bad_horizon_starts_from_the_callers_reset_and_clips():
    with pytest.raises(ValueError, match=r"^horizon: must be an integer >= 1, got 0$"):
        rollout.frame_skip_rollout(make_env(10), Recording(), 2, 0, seed=0)
    env = CountingResets(make_env(10))
    from hr.envs import ActionRepeat

    start = ActionRepeat(env, 2).reset(seed=1)[0]
    r = rollout.frame_skip_rollout(env, Recording(scale=5.0), 2, 6, seed=1, start=start)
    assert env.resets == 1 and r["length"] == 6 and r["policy_calls"] == 3
    assert all(np.array_equal(a, [1.0, -1.0, 1.0]) for a in env.actions) and len(env.actions) == 6
    env = CountingResets(make_env(10))
    rollout.frame_skip_rollout(env, Recording(scale=-5.0), 3, 6, seed=1)
    assert all(np.array_equal(a, [-1.0, 1.0, -1.0]) for a in env.actions)


def test_the_frame_skip_baselines_success_is_strictly_within_the_threshold_and_final_means_the_last_block(monkeypatch):
    """Success is panda-gym's: distance strictly below the threshold; final-state success reads the last decision's
    state. The threshold is set to distances this rollout measured, so that a <= or another step would differ."""
    from hr.envs import scripted_reach

    def run():
        return rollout.frame_skip_rollout(make_env(30), scripted_reach, 2, 30, seed=2)

    base = run()
    d = base["final_distance"]
    monkeypatch.setattr(rollout, "SUCCESS_THRESHOLD", d)  # exactly the final distance: not within
    r = run()
    assert not r["final_state_success"] and r["final_distance"] == d
    monkeypatch.setattr(rollout, "SUCCESS_THRESHOLD", d * (1 + 1e-9))
    assert run()["final_state_success"]
    distances, every = [], []
    wrapped = CountingResets(make_env(30))
    obs = wrapped.reset(seed=2)[0]
    for t in range(30):  # the decisions' states, as the baseline sees them (every 2nd step), and every step's
        if t % 2 == 0:
            action = np.clip(scripted_reach(obs), -1.0, 1.0)
        obs = wrapped.step(action)[0]
        every.append(np.linalg.norm(np.asarray(obs["achieved_goal"]) - np.asarray(obs["desired_goal"])))
        if t % 2 == 1:
            distances.append(np.linalg.norm(np.asarray(obs["achieved_goal"], np.float64) - np.asarray(obs["desired_goal"],
                                                                                                    np.float64)))
    assert distances[-1] == d and distances[-2] > d and distances[1] > d  # the arm still closing in at the end
    monkeypatch.setattr(rollout, "SUCCESS_THRESHOLD", (distances[-2] + d) / 2)  # the last block within, the one before not
    assert run()["final_state_success"]
    closest = min(distances)
    monkeypatch.setattr(rollout, "SUCCESS_THRESHOLD", closest)  # the closest decision exactly at it: never within
    r = run()
    assert not r["any_time_success"] and not r["final_state_success"]
    monkeypatch.setattr(rollout, "SUCCESS_THRESHOLD", float(min(every)))  # the closest of every step exactly at it
    r = run()
    assert not r["any_time_success_every_step"]
    monkeypatch.setattr(rollout, "SUCCESS_THRESHOLD", float(min(every)) + 1e-12)
    assert run()["any_time_success_every_step"]


def test_a_synthetic_observation_of_a_wider_state_writes_its_positions_and_the_end_effector_as_the_achieved_goal():
    from hr import joints

    obs = {"observation": np.arange(20, dtype=np.float32), "achieved_goal": np.zeros(3, np.float32),
           "desired_goal": np.ones(3, np.float32)}
    state = np.linspace(0.1, 1.0, 10)
    s = rollout.synthetic_observation(obs, state, joints.POSITIONS)
    np.testing.assert_array_equal(s["observation"][list(joints.POSITIONS)], state.astype(np.float32))
    np.testing.assert_array_equal(s["observation"][list(joints.VELOCITIES)], obs["observation"][list(joints.VELOCITIES)])
    assert s["achieved_goal"].shape == (3,)
    np.testing.assert_array_equal(s["achieved_goal"], state[:3].astype(np.float32))
    with pytest.raises(ValueError, match=r"^position: need the state's 10 positions .*got \(3,\)$"):
        rollout.synthetic_observation(obs, state[:3], joints.POSITIONS)


def test_the_time_limit_check_accepts_an_environment_without_a_spec_or_a_limit():
    class Bare:  # no spec attribute at all
        pass

    class Unlimited:
        spec = None

    rollout.check_time_limit(Bare(), 10_000)
    rollout.check_time_limit(Unlimited(), 10_000)
    with pytest.raises(ValueError, match=r"^env: its time limit is 5 steps, the rollout needs 6;"):
        rollout.check_time_limit(make_env(5), 6)


def test_the_reference_loop_refuses_a_non_finite_action_or_model_state_at_an_imagined_step():
    """An imagined step's NaN action (which the simulator never sees) and a model state gone NaN are refused where they
    happen, naming the step."""
    def nan_at_1(obs, calls=[]):  # noqa: B006  (counts the calls of one rollout)
        calls.append(1)
        return np.full(3, np.nan) if len(calls) == 2 else np.array([0.3, 0.0, 0.0])

    with pytest.raises(NonFiniteError, match=r"^step 1: action is not finite \(nan\)"):
        rollout.hybrid_rollout(make_env(10), nan_at_1, ConstantModel([0.001, 0, 0]), 2, 4, seed=3)
    with pytest.raises(NonFiniteError, match=r"^step 1: world-model state is not finite \(nan\); the rollout stops here$"):
        rollout.hybrid_rollout(make_env(10), Recording(), NaNAfter(0), 4, 8, seed=3)


class HalfReward(gym.RewardWrapper):
    def reward(self, reward):
        return 0.5


def test_the_reference_loops_real_steps_earn_the_simulators_own_reward():
    rec = rollout.hybrid_rollout(HalfReward(make_env(10)), Recording(), ConstantModel([0.001, 0, 0]), 3, 9, seed=3)
    assert rec.rewards[rec.real].tolist() == [0.5] * 3  # the environment's reward, as it returned it
    assert set(rec.rewards[~rec.real].tolist()) <= {0.0, -1.0}  # the imagined steps' sparse reward
