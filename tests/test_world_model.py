import numpy as np
import pandas as pd
import pytest
import torch as th

from hr import datasets, metrics, rollout
from hr import world_model as wm
from hr.engine import CompiledWorldModel
from hr.envs import make_env
from hr.guards import NonFiniteError


def _synthetic(n_episodes=60, steps=40, seed=0):
    """Known dynamics: delta = 0.023 a + 0.004 tanh(4 x), like a position-controlled arm."""
    rng = np.random.default_rng(seed)
    rows = []
    for e in range(n_episodes):
        x = rng.uniform(-0.2, 0.2, 3)
        for t in range(steps):
            a = rng.uniform(-1, 1, 3)
            d = 0.023 * a + 0.004 * np.tanh(4 * x)
            rows.append([e, t, *x, *a, *d])
            x = np.clip(x + d, -0.3, 0.3)
    return pd.DataFrame(rows, columns=["episode", "step"] + datasets.COLUMNS)


def test_world_model_learns_known_dynamics():
    df = _synthetic(n_episodes=100, steps=50)
    model, history = wm.fit(df, hidden=(64, 64), epochs=40, batch_size=32, learning_rate=2e-3,
                            validation_fraction=0.2, seed=0, controller="ppo")
    held = _synthetic(n_episodes=10, seed=1)
    pred = model.predict_delta(held[datasets.STATE].to_numpy(), held[datasets.ACTION].to_numpy())
    r2 = metrics.r2_per_axis(held[datasets.DELTA].to_numpy(), pred)
    assert (r2 > 0.99).all(), r2
    assert list(history.columns) == ["epoch", "train_mse", "validation_mse"] and len(history) == 40
    assert history.validation_mse.iloc[-1] < history.validation_mse.iloc[0]


def test_training_is_deterministic_for_a_seed():
    df = _synthetic(n_episodes=10, steps=10)
    kw = dict(hidden=(16,), epochs=2, batch_size=32, learning_rate=1e-3, validation_fraction=0.2, seed=3)
    a, _ = wm.fit(df, **kw)
    b, _ = wm.fit(df, **kw)
    for (k, va), (_, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert th.equal(va, vb), k


def test_r2_and_mse_follow_the_standard_definitions():
    y = np.array([[1.0, 0.0], [2.0, 1.0], [3.0, 2.0], [4.0, 5.0]])
    p = np.array([[1.5, 0.0], [2.0, 1.0], [2.5, 2.0], [4.0, 3.0]])
    # axis 0: SS_res = 0.25 + 0 + 0.25 + 0 = 0.5, mean 2.5, SS_tot = 2.25 + 0.25 + 0.25 + 2.25 = 5
    # axis 1: SS_res = 4, mean 2, SS_tot = 4 + 1 + 0 + 9 = 14
    np.testing.assert_allclose(metrics.r2_per_axis(y, p), [1 - 0.5 / 5, 1 - 4 / 14])
    np.testing.assert_allclose(metrics.mse_per_axis(y, p), [0.5 / 4, 4 / 4])
    np.testing.assert_allclose(metrics.r2_per_axis(y, y), [1.0, 1.0])
    with pytest.raises(ValueError, match="y_true, y_pred"):
        metrics.r2_per_axis(y, p[:3])


def test_first_crossing():
    assert metrics.first_crossing(np.array([0.01, 0.04, 0.06, 0.2]), 0.05) == 3
    assert metrics.first_crossing(np.array([0.01, 0.02]), 0.05) is None
    assert metrics.first_crossing(np.array([0.01, 0.05, 0.06]), 0.05) == 3  # "exceeds": reaching it is not crossing


def test_r2_of_a_constant_column_and_the_inputs_r2_accepts():
    """A column whose truth never varies (SS_tot = 0) scores 1 where predicted exactly, else 0, silently (no numpy
    warning); float32 inputs are computed in float64 (the same numbers as float64 inputs); one row is enough, an
    empty or 1-D pair is refused."""
    import warnings

    y = np.array([[1.0, 2.0, 0.5], [1.0, 3.0, 0.5], [1.0, 4.0, 0.5]])
    p = np.array([[1.0, 2.5, 0.7], [1.0, 3.0, 0.1], [1.0, 3.5, 0.5]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # divide (SS_res > 0) and invalid (0 / 0) stay silent
        np.testing.assert_array_equal(metrics.r2_per_axis(y, p), [1.0, 1 - 0.5 / 2, 0.0])
    rng = np.random.default_rng(0)
    y32 = rng.normal(0.3, 0.01, (1000, 3)).astype(np.float32)
    p32 = (y32 + rng.normal(0, 0.005, (1000, 3))).astype(np.float32)
    r2 = metrics.r2_per_axis(y32, p32)
    assert r2.dtype == np.float64
    np.testing.assert_array_equal(r2, metrics.r2_per_axis(y32.astype(np.float64), p32.astype(np.float64)))
    np.testing.assert_array_equal(metrics.r2_per_axis(y[:1], p[:1]), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(metrics.mse_per_axis(y[:1], p[:1]), [0.0, 0.25, 0.04], rtol=1e-12)
    for bad_true, bad_pred in ((y[:0], p[:0]), (y[:, 0], p[:, 0])):
        with pytest.raises(ValueError, match="need equal non-empty"):
            metrics.r2_per_axis(bad_true, bad_pred)


def test_is_success_is_strictly_within_the_radius():
    np.testing.assert_array_equal(metrics.is_success(np.array([0.0, 0.049, 0.05, 0.2])), [True, True, False, False])
    assert metrics.is_success(0.05, threshold=0.06) and not metrics.is_success(0.05)


class SimulatorTwin:
    """A perfect world model: its own PandaReach, reset with the same seeds, stepped with the same actions."""

    def __init__(self, seed, steps_per_trial):
        self.env, self.seed, self.steps, self.calls = make_env(steps_per_trial), seed, steps_per_trial, 0

    def predict_delta(self, state, action):
        if self.calls % self.steps == 0:
            obs, _ = self.env.reset(seed=self.seed + self.calls // self.steps)
            self.pos = np.asarray(obs["observation"][:3], dtype=np.float64)
        self.calls += 1
        obs, *_ = self.env.step(action)
        new = np.asarray(obs["observation"][:3], dtype=np.float64)
        delta, self.pos = new - self.pos, new
        return delta


def _toward_goal(obs):
    return np.clip((obs["desired_goal"] - obs["achieved_goal"]) / 0.05, -1, 1)


def test_drift_of_a_perfect_model_is_zero():
    d = rollout.drift(_toward_goal, SimulatorTwin(seed=7, steps_per_trial=8), trials=3, horizon=8, seed=7)
    assert d.shape == (3, 8)
    np.testing.assert_allclose(d, 0.0, atol=1e-6)


def test_imagination_with_a_perfect_model_matches_the_simulator():
    df = rollout.imagination(_toward_goal, SimulatorTwin(seed=11, steps_per_trial=10), trials=3, horizons=[4, 10],
                             seed=11)
    assert len(df) == 6
    np.testing.assert_allclose(df.final_distance, df.simulator_final_distance, atol=1e-6)
    assert (df.loc[df.horizon == 10, "final_distance"] < 0.05).all()  # the oracle reaches every goal


def test_imagined_observation_keeps_the_goal():
    obs = {"observation": np.arange(6, dtype=np.float32), "achieved_goal": np.zeros(3, np.float32),
           "desired_goal": np.array([0.1, 0.2, 0.3], np.float32)}
    s = rollout.synthetic_observation(obs, np.array([1.0, 2.0, 3.0]))
    np.testing.assert_array_equal(s["desired_goal"], obs["desired_goal"])
    np.testing.assert_array_equal(s["achieved_goal"], [1, 2, 3])
    np.testing.assert_array_equal(s["observation"], [1, 2, 3, 3, 4, 5])
    np.testing.assert_array_equal(obs["observation"], np.arange(6))  # the real observation is untouched
    with pytest.raises(ValueError, match="position"):
        rollout.synthetic_observation(obs, np.zeros(6))


def test_a_nan_action_stops_collection_and_nan_rows_are_rejected():
    calls = {"n": 0}

    def sometimes_nan(obs):
        calls["n"] += 1
        return np.full(3, np.nan) if calls["n"] == 5 else _toward_goal(obs)

    with pytest.raises(NonFiniteError, match=r"^step 4: action is not finite \(nan\)") as e:
        datasets.collect(sometimes_nan, episodes=2, max_steps=6, seed=0, stop_on_success=False)
    assert "\n" not in str(e.value)
    df = datasets.collect(_toward_goal, episodes=2, max_steps=6, seed=0, stop_on_success=False)
    assert len(df) == 12 and np.isfinite(df[datasets.COLUMNS].to_numpy()).all()
    bad = df.copy()
    bad.loc[bad.index[:3], "dx"] = np.nan
    with pytest.raises(ValueError, match=r"^dataset: 3 of \d+ rows have NaN or infinite values"):
        datasets.check_transitions(bad)
    with pytest.raises(ValueError, match="dataset: 3 of"):
        wm.fit(bad, hidden=(8,), epochs=1, batch_size=8, learning_rate=1e-3, validation_fraction=0.2, seed=0)
    with pytest.raises(ValueError, match="missing columns dz"):
        datasets.check_transitions(df.drop(columns="dz"))


def test_stop_on_success_ends_episodes_at_the_goal():
    df = datasets.collect(_toward_goal, episodes=3, max_steps=30, seed=0, stop_on_success=True)
    full = datasets.collect(_toward_goal, episodes=3, max_steps=30, seed=0, stop_on_success=False)
    assert len(full) == 90 and len(df) < 30


def test_bad_shapes_pairing_and_files_are_clear_errors(tmp_path):
    model = wm.WorldModel((8,), controller="ppo")
    with pytest.raises(ValueError, match=r"state, action: need matching \(\.\.\., 3\) arrays"):
        model.predict_delta(np.zeros(6), np.zeros(3))
    assert model.predict_delta(np.zeros((4, 3)), np.zeros((4, 3))).shape == (4, 3)
    wm.save(model, tmp_path / "m.pt")
    with pytest.raises(ValueError, match="trained on ppo data, cannot be paired with sac"):
        wm.load(tmp_path / "m.pt", controller="sac")
    assert wm.load(tmp_path / "m.pt", controller="ppo").hidden == (8,)
    th.save({"state_dict": wm.WorldModel((16,)).state_dict(), "hidden": [8], "controller": "ppo"}, tmp_path / "x.pt")
    with pytest.raises(ValueError, match="cannot be loaded") as e:
        wm.load(tmp_path / "x.pt")
    assert "\n" not in str(e.value)
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="cannot be loaded"):
        wm.load(tmp_path / "junk.pt")


def test_a_file_saved_before_output_scales_and_widths_loads_as_the_same_model(tmp_path):
    model, _ = wm.fit(_synthetic(n_episodes=10, steps=10), hidden=(8,), epochs=1, batch_size=32, seed=0, controller="ppo")
    old = {k: v for k, v in model.state_dict().items() if k != "output_std"}  # the format of earlier runs' files
    th.save({"state_dict": old, "hidden": [8], "controller": "ppo", "inputs": "position"}, tmp_path / "old.pt")
    loaded = wm.load(tmp_path / "old.pt", controller="ppo")
    assert loaded.width == 3 and th.equal(loaded.output_std, th.ones(3))
    x, a = np.random.default_rng(0).uniform(-0.2, 0.2, (2, 5, 3))
    np.testing.assert_array_equal(loaded.predict_delta(x, a), model.predict_delta(x, a))
    np.testing.assert_array_equal(CompiledWorldModel(loaded).predict_delta(x, a), CompiledWorldModel(model).predict_delta(x, a))


def test_one_fit_loop_for_a_dataset_and_for_transitions_given_directly():
    df = _synthetic(n_episodes=10, steps=10)
    kw = dict(hidden=(16,), epochs=2, batch_size=32, learning_rate=1e-3, validation_fraction=0.2, seed=3)
    a, history_a = wm.fit(df, **kw)
    b, history_b = wm.fit(wm.Transitions.from_frame(df), **kw)
    for (k, va), (_, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert th.equal(va, vb), k
    pd.testing.assert_frame_equal(history_a, history_b)
    # outputs normalized, nothing held out (section 9's fits): the scale is the deltas' spread, no validation curve
    c, history_c = wm.fit(df, **{**kw, "validation_fraction": None}, normalize_outputs=True)
    np.testing.assert_allclose(c.output_std.numpy(), df[datasets.DELTA].std().to_numpy(), rtol=1e-5)
    assert history_c.validation_mse.isna().all()
    with pytest.raises(ValueError, match=r"transitions: inputs of shape \(6,\) per row, but a 'window' model"):
        wm.fit(wm.Transitions.from_frame(df), inputs="window", hidden=(8,))
    with pytest.raises(ValueError, match=r"hidden: a window model has one layer \(GRU or transformer\)"):
        wm.WorldModel((8, 8), inputs="window")
    with pytest.raises(ValueError, match="predict_delta: a window or context model needs its history"):
        wm.WorldModel((8,), inputs="window").predict_delta(np.zeros(3), np.zeros(3))


def test_the_compiled_model_folds_its_normalization_only_where_that_costs_no_accuracy(monkeypatch):
    import hr.engine

    df = _synthetic(n_episodes=20, steps=20)
    kw = dict(hidden=(32, 32), epochs=2, batch_size=32, learning_rate=1e-3, seed=0)
    varied, _ = wm.fit(df, **kw)
    flat = df.assign(z=0.3 + 1e-5 * np.random.default_rng(0).standard_normal(len(df)))  # a height that barely varies
    still, _ = wm.fit(flat, **kw)
    assert CompiledWorldModel(varied).normalize is None and CompiledWorldModel(still).normalize is not None
    for model, data in ((varied, df), (still, flat)):
        x = data[wm.FEATURES].to_numpy(np.float32)
        truth = model.double()(th.tensor(x, dtype=th.float64)).detach().numpy()
        model.float()
        err = np.abs(CompiledWorldModel(model)(x) - truth).max()
        assert err <= 3 * np.abs(model.predict(x) - truth).max() + 1e-9  # as close as torch's own float32
        if model is still:  # folded anyway, it cancels: far from the float64 model
            monkeypatch.setattr(hr.engine, "FOLD_LIMIT", np.inf)
            assert np.abs(CompiledWorldModel(model)(x) - truth).max() > 10 * err


def test_markov_variant_uses_velocity_where_position_alone_cannot_predict():
    rng = np.random.default_rng(0)
    n = 4000
    x, v, a = rng.uniform(-0.2, 0.2, (n, 3)), rng.uniform(-0.5, 0.5, (n, 3)), rng.uniform(-1, 1, (n, 3))
    d = 0.02 * a + 0.04 * v  # the response depends on how the arm already moves
    df = pd.DataFrame(np.hstack([x, a, d, v]), columns=datasets.COLUMNS + datasets.VELOCITY)
    df.insert(0, "episode", np.arange(n) // 40)
    kw = dict(hidden=(64, 64), epochs=25, batch_size=32, learning_rate=2e-3, validation_fraction=0.2, seed=0)
    paper, _ = wm.fit(df, **kw)
    markov, _ = wm.fit(df, inputs="position_velocity", **kw)
    r2_paper = metrics.r2_per_axis(d, paper.predict_delta(x, a))
    r2_markov = metrics.r2_per_axis(d, markov.predict_delta(x, a, v))
    # half the variance of the delta comes from the velocity: position and action explain at most ~0.5
    assert (r2_markov > 0.98).all() and (r2_paper < 0.6).all(), (r2_paper, r2_markov)
    with pytest.raises(ValueError, match="velocity: this world model needs the end-effector velocity"):
        markov.predict_delta(x, a)
    with pytest.raises(ValueError, match="inputs: unknown 'torque'"):
        wm.WorldModel(inputs="torque")
