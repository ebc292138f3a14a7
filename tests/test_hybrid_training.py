"""Hybrid rollout as a training environment (hr.hybrid_env, hr.hybrid_training, report section 8)."""

import math

import numpy as np
import pandas as pd
import pytest

from conftest import random_world_model
from hr.envs import make_env
from hr.hybrid_env import HybridReach, HybridVecEnv
from hr.hybrid_training import HybridTraining, first_reaching, learner_hyper, train_hybrid


def _random_actions(n, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (n, 3)).astype(np.float32)


def test_n1_is_the_plain_environment_step_for_step():
    plain, hybrid = make_env(50), HybridReach(1, random_world_model())  # N = 1: the model is never asked
    for seed in (3, 4):
        o1, _ = plain.reset(seed=seed)
        o2, _ = hybrid.reset(seed=seed)
        assert all(np.array_equal(o1[k], o2[k]) for k in o1)
        for t, a in enumerate(_random_actions(50, seed)):
            s1, s2 = plain.step(a), hybrid.step(a)
            assert all(np.array_equal(s1[0][k], s2[0][k]) for k in s1[0]), t
            assert s1[1:4] == s2[1:4], t
            assert s2[4]["is_real"] and s2[4]["is_success"] == s1[4]["is_success"]
            if s1[2] or s1[3]:
                break


@pytest.mark.parametrize("n", [1, 3, 7, 20])
def test_simulator_steps_are_ceil_t_over_n_per_episode(n):
    horizon = 20
    env = HybridReach(n, random_world_model(), max_episode_steps=horizon)
    env.reset(seed=1)
    real, steps, truncated = 0, 0, False
    while not truncated:
        _, _, terminated, truncated, info = env.step(np.array([0.0, 0.0, -1.0], np.float32))  # into the table
        assert not terminated
        real += info["is_real"]
        steps += 1
    assert steps == horizon and real == math.ceil(horizon / n) == env.members.simulator_steps
    assert env.members.replay.count == real  # only real transitions are kept


def test_it_passes_gymnasium_and_sb3_check_env():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    check_env(HybridReach(5, random_world_model()), skip_render_check=True)
    sb3_check_env(HybridReach(5, random_world_model()), warn=False)


def test_imagined_steps_follow_the_model_and_the_real_ones_the_simulator():
    model = random_world_model(inputs="position_velocity", seed=2)
    env = HybridReach(4, model)
    obs, _ = env.reset(seed=0)
    a = np.array([0.3, -0.2, 0.1], np.float32)
    sim_before = env.members.sim_pv[0].copy()
    first, *_ = env.step(a)  # t = 0: real
    assert not np.allclose(first["observation"][:3], sim_before[:3])
    second, _, _, _, info = env.step(a)  # t = 1: imagined
    expected = first["observation"][:3].astype(np.float64) + model.predict_delta(
        first["observation"][:3], a, first["observation"][3:6])
    assert not info["is_real"]
    np.testing.assert_allclose(second["observation"][:3], expected, atol=1e-6)
    np.testing.assert_allclose(second["achieved_goal"], second["observation"][:3])
    np.testing.assert_allclose(second["observation"][3:], (expected - first["observation"][:3]) / env.members.dt,
                               rtol=1e-4)  # the Markov model's imagined velocity
    np.testing.assert_array_equal(env.members.sim_pv[0], first["observation"])  # the simulator did not move
    assert info["simulator_is_success"] == (np.linalg.norm(first["observation"][:3] - obs["desired_goal"]) < 0.05)


def test_the_vectorized_env_is_b_single_envs():
    model = random_world_model(seed=3)
    vec = HybridVecEnv(3, 4, model)
    vec.seed(10)
    obs = vec.reset()
    singles = [HybridReach(4, model) for _ in range(3)]
    for b, s in enumerate(singles):
        o, _ = s.reset(seed=10 + b)
        np.testing.assert_array_equal(o["observation"], obs["observation"][b])
    actions = _random_actions(12, 5).reshape(4, 3, 3)
    for step in actions:
        obs, rewards, dones, infos = vec.step(step)
        for b, s in enumerate(singles):
            o, r, term, trunc, info = s.step(step[b])
            assert not (term or trunc) or dones[b]
            if not dones[b]:
                np.testing.assert_allclose(o["observation"], obs["observation"][b], atol=1e-6)
            assert r == rewards[b] and info["is_real"] == infos[b]["is_real"]


def test_train_hybrid_fits_the_model_from_real_transitions_and_evaluates_on_the_simulator():
    hyper = {"learning_rate": 3e-4, "gamma": 0.98, "n_steps": 64, "batch_size": 32}
    fit = {"hidden": (32, 32), "epochs": 2, "batch_size": 64, "learning_rate": 1e-3, "validation_fraction": 0.1}
    out = train_hybrid(HybridTraining("ppo", hyper, 5, "position_velocity", 0, 512, 2, eval_freq=256, eval_episodes=2,
                                      eval_seed=10_000, warmup=100, refresh_every=40, fit=fit))
    curve, refresh = out["checkpoints"], out["refresh"]
    assert list(curve.timesteps) == [256, 512]
    assert (curve.simulator_steps < curve.timesteps).all()  # imagined steps after the warm-up
    assert (curve.simulator_steps + curve.imagined_steps == curve.timesteps).all()
    assert (curve.cpu_s > 0).all() and (curve.wall_s > 0).all()
    assert (curve.simulator_cpu_s > 0).all() and (curve.simulator_cpu_s < curve.cpu_s).all()  # a part of the run's clock
    assert len(refresh) >= 2 and refresh.real_transitions.iloc[0] >= 100
    assert refresh.held_out.iloc[-1] > 0 and refresh[["r2_x", "r2_y", "r2_z"]].notna().all().all()
    plain = train_hybrid(HybridTraining("ppo", hyper, 1, "position", 0, 256, 2, eval_freq=256, eval_episodes=2,
                                        eval_seed=10_000, warmup=100, refresh_every=150, fit=fit))
    assert plain["refresh"].empty and (plain["checkpoints"].simulator_steps == plain["checkpoints"].timesteps).all()


def test_section_1s_ppo_is_the_hybrid_environment_at_n_1_step_for_step():
    """Section 8's N = 1 is section 1's final training (one artifact): train(n_envs = B) and train_hybrid at
    N = 1 with B members are the same training (the same checkpoints and the same weights)."""
    from hr.controllers import train

    hyper = {"learning_rate": 3e-4, "gamma": 0.98, "n_steps": 64, "batch_size": 32}
    fit = {"hidden": (32,), "epochs": 1, "batch_size": 64, "learning_rate": 1e-3, "validation_fraction": 0.1}
    a = train("ppo", hyper, 256, 3, eval_freq=128, eval_episodes=2, eval_seed=110_000, n_envs=2)
    b = train_hybrid(HybridTraining("ppo", hyper, 1, "position", 3, 256, 2, eval_freq=128, eval_episodes=2,
                                    eval_seed=110_000, warmup=100, refresh_every=100, fit=fit, stop_at=1.0))["checkpoints"]
    same = ["timesteps", "success_rate", "reward_mean", "final_distance_mean", "simulator_steps"]
    pd.testing.assert_frame_equal(a.checkpoints[same], b[same])
    assert (a.checkpoints.simulator_steps == a.checkpoints.timesteps).all()


def test_runs_trained_in_turns_are_the_runs_trained_alone_on_their_own_clocks():
    """train_interleaved: N = 1 and N = 5 (which fits world models, drawing on the global torch stream) in turns
    of 64 learner steps give the checkpoints and model fits each gives trained alone, value for value; and each
    run's clock counts its own turns only: the two runs' CPU seconds add up to no more than the process spent."""
    import time

    from hr.hybrid_training import train_interleaved

    hyper = {"learning_rate": 3e-4, "gamma": 0.98, "n_steps": 64, "batch_size": 32}
    fit = {"hidden": (32,), "epochs": 2, "batch_size": 64, "learning_rate": 1e-3, "validation_fraction": 0.1}
    runs = [HybridTraining("ppo", hyper, n, "position_velocity", 4, 384, 2, eval_freq=128, eval_episodes=2,
                           eval_seed=10_000, warmup=100, refresh_every=20, fit=fit) for n in (1, 5)]
    alone = [train_hybrid(r) for r in runs]
    seen = []
    cpu0 = time.process_time()
    turns = train_interleaved(runs, every=64, progress=lambda r: lambda done, total: seen.append((r.sync_interval, done)))
    spent = time.process_time() - cpu0
    clocks = {"cpu_s", "wall_s", "simulator_cpu_s"}
    for a, b in zip(alone, turns):
        pd.testing.assert_frame_equal(a["checkpoints"].drop(columns=list(clocks)), b["checkpoints"].drop(columns=list(clocks)))
        pd.testing.assert_frame_equal(a["refresh"].drop(columns=["fit_s", "wall_s"]), b["refresh"].drop(columns=["fit_s", "wall_s"]))
    assert len(turns[1]["refresh"]) >= 2 and turns[0]["refresh"].empty
    used = [t["checkpoints"].cpu_s.iloc[-1] for t in turns]
    assert min(used) > 0 and sum(used) <= spent
    # in turns: the N = 5 run reported progress before the N = 1 run was done
    assert min(i for i, (n, _) in enumerate(seen) if n == 5) < max(i for i, (n, _) in enumerate(seen) if n == 1)
    with pytest.raises(ValueError, match="every: learner steps a turn, a positive integer; got 0"):
        train_interleaved(runs, every=0)
    with pytest.raises(ValueError, match="runs: at least one training"):
        train_interleaved([])


def test_the_simulator_steps_cpu_time_is_counted_at_real_steps_only():
    """HybridVecEnv's simulator_cpu_s: every real step's CPU time (a step made 3 ms dearer by a busy wait adds at
    least that), none of an imagined step's."""
    from hr.controllers.training import hybrid_venv
    from hr.engine import CompiledWorldModel

    venv = hybrid_venv(2, 4, 0, 50, simulator_extra_ms=3.0)
    venv.reset()
    for _ in range(4):  # no model yet: every step real
        venv.step(np.zeros((2, 3), np.float32))
    m = venv.members
    assert m.simulator_steps == 8 and 8 * 3e-3 * 0.9 <= m.simulator_cpu_s < 8 * 3e-3 + 1.0
    venv.set_model(CompiledWorldModel(lambda x: 0 * x[:, :3]))
    before, steps = m.simulator_cpu_s, m.simulator_steps
    for _ in range(8):
        venv.step(np.zeros((2, 3), np.float32))
    real = m.simulator_steps - steps
    assert m.imagined_steps > 0 and real < 16
    assert real * 3e-3 * 0.9 <= m.simulator_cpu_s - before < (real + 1) * 3e-3 + 0.5


def test_bad_training_input_is_refused_on_one_line():
    with pytest.raises(ValueError, match="algo: hybrid training supports ppo, sac, got 'grpo'"):
        HybridTraining("grpo", {}, 5, "position", 0, 10, 1, 10, 1, 0, 10, 10, {})
    with pytest.raises(ValueError, match="inputs: unknown 'velocity'"):
        HybridTraining("ppo", {}, 5, "velocity", 0, 10, 1, 10, 1, 0, 10, 10, {})
    with pytest.raises(ValueError, match="n_envs: PPO's n_steps 100 must split evenly over 8 environments"):
        learner_hyper("ppo", {"n_steps": 100}, 8)
    with pytest.raises(ValueError, match="sync_interval: must be an integer >= 1"):
        HybridReach(0)


def test_first_reaching_interpolates_between_checkpoints():
    curve = pd.DataFrame({"learner_steps": [10, 20, 30], "simulator_steps": [10, 20, 30], "wall_s": [1.0, 2.0, 3.0],
                          "success": [0.5, 0.9, 1.0]})
    # 0.95 lies halfway between the checkpoints at 0.9 (20 steps) and 1.0 (30 steps)
    assert first_reaching(curve, "simulator_steps", success="success") == pytest.approx(25.0)
    assert first_reaching(curve, "wall_s", success="success") == pytest.approx(2.5)
    assert first_reaching(curve.assign(success=[0.96, 1.0, 1.0]), "wall_s", success="success") == 1.0
    assert math.isnan(first_reaching(curve.assign(success=0.9), "wall_s", success="success"))


def _summary(rows):
    out = []
    for n, seed, reached, at, total in rows:
        r = {"algo": "ppo", "sync_interval": n, "model": "none" if n == 1 else "m", "seed": seed, "reached_095": reached,
             "last_checkpoint_success": 1.0 if reached else 0.2}
        for q, scale in (("learner_steps", 1000), ("simulator_steps", 1000 / n), ("cpu_s", 1.0), ("wall_s", 1.2)):
            r[f"{q}_to_095"] = at * scale if reached else np.nan
            r[q] = total * scale
        out.append(r)
    return pd.DataFrame(out)


def test_a_seed_that_never_reaches_095_is_censored_not_dropped():
    """A configuration that reached 0.95 on 1 seed of 2 (the other ended at 0.2) is not decided faster, however
    fast its one seed was; where every seed reached, the ratio is on CPU seconds."""
    from hr.report.sections import hybrid_training as section

    summary = _summary([(1, 0, True, 100, 120), (1, 1, True, 120, 120), (10, 0, True, 30, 120), (10, 1, False, 0, 120),
                        (5, 0, True, 50, 90), (5, 1, True, 70, 90)])
    gains = section.gains_table(summary).set_index("sync_interval")
    assert gains.loc[10, "seeds_reaching_095"] == 1 and gains.loc[10, "seeds"] == 2
    assert math.isnan(gains.loc[10, "cpu_s_vs_n1"]) and math.isnan(gains.loc[10, "median_cpu_s_to_095"])
    assert gains.loc[5, "cpu_s_vs_n1"] == pytest.approx(60 / 110)
    assert gains.loc[1, "cpu_s_vs_n1"] == 1.0
    shown = section.shown(gains.reset_index()).set_index("sync_interval")
    assert shown.loc[10, "cpu_s_vs_n1"].startswith("not decided")
    text = section.answer(gains.reset_index(), pd.DataFrame(columns=["misled", "evaluations"]))
    assert text.startswith("1 hybrid configuration(s) reached 0.95 on every seed in less CPU time")
    assert "N = 5" in text and "0.55x the CPU time" in text
    only_censored = section.gains_table(summary[summary.sync_interval != 5]).reset_index()
    text = section.answer(only_censored, pd.DataFrame(columns=["misled", "evaluations"]))
    assert text.startswith("No hybrid configuration is decided") and "N = 10 1 of 2" in text


def test_every_seed_trains_its_n_in_turns_in_one_artifact_of_its_own():
    from hr.report.context import Context
    from hr.report.sections import controllers
    from hr.report.sections import hybrid_training as section

    ctx = Context.create("quick")
    jobs = section.hybrid_training_jobs(ctx)
    assert len({j.spec.key for j in jobs}) == len(jobs) == 2  # seeds 0, 1
    assert [j.label for j in jobs] == ["ppo-s0", "ppo-s1"]
    assert [[section.run_label(r) for r in j.configs] for j in jobs] == [
        ["ppo-N1-none-s0", "ppo-N10-position_velocity-s0"], ["ppo-N1-none-s1", "ppo-N10-position_velocity-s1"]]
    # N = 1 is trained here, beside N = 10 (no longer section 1's artifact), with section 1's settings
    finals = {j.spec.key for j in controllers.training_jobs(ctx) if j.stage == "controllers"}
    assert not {j.spec.key for j in jobs} & finals
    assert {(r.timesteps, r.batch, r.eval_freq, r.eval_episodes, r.stop_after) for j in jobs for r in j.configs} == {
        (ctx.cfg.ppo.final_timesteps, ctx.cfg.ppo.n_envs, ctx.cfg.ppo.eval_freq, ctx.cfg.ppo.eval_episodes,
         ctx.cfg.ppo.stop_after_perfect)}
    assert jobs[0].cost == pytest.approx(sum(section.run_cost(r) for r in jobs[0].configs))
    assert section.SIMULATOR_SHARE["ppo"] / 10 < jobs[0].simulator_share < section.SIMULATOR_SHARE["ppo"]


def test_an_empty_number_in_the_report_says_why():
    from hr.report.sections import hybrid_training as section

    summary = pd.DataFrame({"algo": ["ppo"], "sync_interval": [5], "wall_s_to_095": [np.nan], "final_success": [0.2]})
    out = section.shown(summary)
    assert out.wall_s_to_095.iloc[0] == "not reached within the budget" and out.final_success.iloc[0] == 0.2
    assert not out.isna().any().any()
