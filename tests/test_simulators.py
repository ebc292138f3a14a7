"""Section 10 and the library paths it runs on any reach task: the datasets, the paper-faithful loop and the cost
model's components with ``task=``, read back from MuJoCo's and PyBullet's own state; the section's tables."""

import dataclasses

import numpy as np
import pandas as pd
import pytest

from hr import cost_model, datasets, tasks
from hr.engine import CompiledWorldModel
from hr.rollout import hybrid_rollout
from hr.sync import fast_rollout

FETCH = tasks.task("FetchReach-v4")
PANDA = tasks.task("PandaReach-v3")
GAIN = 0.029  # m per unit action: FetchReach's mean displacement (as tests/test_mujoco.py)


class _Gain:
    """A world model as hybrid_rollout calls it (``predict_delta``) that records MuJoCo's state at every call."""

    def __init__(self, env=None):
        self.env, self.seen = env, []

    def predict_delta(self, state, action):
        if self.env is not None:
            d = self.env.unwrapped.data
            self.seen.append((d.qpos.copy(), d.qvel.copy(), d.time))
        return GAIN * np.asarray(action, np.float64)[:3]


def _site(env) -> np.ndarray:
    u = env.unwrapped
    return u._utils.get_site_xpos(u.model, u.data, "robot0:grip").copy()


def test_a_fetch_dataset_holds_the_positions_mujoco_had_and_the_actions_it_executed():
    policy = tasks.ScriptedReach(0.05, speed=0.3)
    df = datasets.collect(policy.predict, 2, 12, 5, stop_on_success=False, task=FETCH)
    env = FETCH.make(12)
    for e in range(2):
        obs = env.reset(seed=5 + e)[0]
        rows = df[df.episode == e]
        for r in rows.itertuples():
            before = _site(env)
            assert np.allclose([r.x, r.y, r.z], before, atol=1e-12)
            a = np.clip(policy.predict(obs), -1, 1)
            assert np.array_equal([r.a_x, r.a_y, r.a_z], a)
            obs = env.step(FETCH.env_action(a))[0]
            assert np.allclose([r.dx, r.dy, r.dz], _site(env) - before, atol=1e-12)
    assert len(df) == 24


def test_the_paper_faithful_loop_on_fetch_at_n_1_is_the_environment_stepped_and_imagined_steps_leave_mujoco_alone():
    policy = tasks.ScriptedReach(0.05)
    env, ref = FETCH.make(), FETCH.make()
    rec = hybrid_rollout(env, policy.predict, _Gain(), 1, 15, seed=9, task=FETCH)
    obs = ref.reset(seed=9)[0]
    for t in range(15):
        obs = ref.step(FETCH.env_action(np.clip(policy.predict(obs), -1, 1)))[0]
        assert np.array_equal(rec.observed[t + 1], obs["observation"][:3])
    model = _Gain(env)
    rec = hybrid_rollout(env, policy.predict, model, 5, 15, seed=9, task=FETCH)
    assert len(model.seen) == 12  # imagined steps: 15 - 3 real
    for k in range(0, 12, 4):  # the 4 imagined steps after one real step all see the state that step left
        q, v, time_ = model.seen[k]
        for q2, v2, t2 in model.seen[k + 1:k + 4]:
            assert np.array_equal(q, q2) and np.array_equal(v, v2) and time_ == t2
    assert not rec.real[1:5].any() and rec.real[0] and rec.real[5]
    assert np.array_equal(rec.simulator[5], rec.simulator[1])  # the simulator's position stood still meanwhile


def test_the_paper_faithful_loop_with_the_panda_task_equals_it_without():
    from hr.envs import make_env

    policy = tasks.ScriptedReach(0.05, speed=0.2)
    a = hybrid_rollout(make_env(), policy.predict, _Gain(), 5, 20, seed=4)
    b = hybrid_rollout(make_env(), policy.predict, _Gain(), 5, 20, seed=4, task=PANDA)
    assert np.array_equal(a.observed, b.observed) and np.array_equal(a.simulator, b.simulator)


def test_a_task_that_is_not_a_reach_task_or_not_a_task_is_refused_with_one_line():
    with pytest.raises(ValueError, match=r"^task: needs a reach task \(the goal the end effector's, positions 0-2\); "
                                         r"FetchPush-v4's goal is positions 3-5; allowed: PandaReach-v3, "
                                         r"PandaReachJoints-v3, FetchReach-v4$"):
        hybrid_rollout(FETCH.make(), FETCH.policy.predict, _Gain(), 2, 5, seed=0, task="FetchPush-v4")
    with pytest.raises(ValueError, match=r"^task: needs an hr.tasks.Task"):
        datasets.collect(FETCH.policy.predict, 1, 5, 0, False, task="FetchReach-v4")


def test_a_slow_scripted_controller_never_asks_for_more_than_its_speed():
    policy = tasks.ScriptedReach(0.05, speed=0.05)
    far = {"observation": np.zeros(6), "desired_goal": np.array([0.3, -0.2, 0.001])}
    assert np.allclose(policy.predict(far), [0.05, -0.05, 0.02])
    assert np.allclose(tasks.ScriptedReach(0.05).predict(far), [1.0, -1.0, 0.02])


def test_the_cost_models_simulator_step_is_the_tasks_own():
    """component_costs times the step through the task's layout: on Fetch the replayed steps move MuJoCo (the time
    advances), and every component is positive and finite."""
    envs = [FETCH.make() for _ in range(2)]
    model = CompiledWorldModel(lambda x: GAIN * x[:, 3:6], inputs="position")
    costs = cost_model.component_costs(envs, FETCH.policy, model, 10, [1, 2], samples=5, replayed=2, task=FETCH)
    assert set(costs) == {"policy_ms", "world_model_ms", "simulator_ms"}
    assert all(np.isfinite(v) and v > 0 for v in costs.values())
    assert envs[0].unwrapped.data.time > 0  # the last round's replayed steps, read from MuJoCo


# --- section 10 ------------------------------------------------------------------------------------------------


def _smoke_study():
    from hr.report.context import Context
    from hr.report.sections import simulators as section

    return section, section.simulator_jobs(Context.create("smoke"))


def test_run_seed_moves_section_10s_model_fit_and_nothing_else():
    from hr.report.context import Context
    from hr.report.sections import simulators as section

    base, moved = (section.simulator_jobs(Context.create("smoke", {"run.seed": s}))[0] for s in (0, 5))
    assert dataclasses.replace(moved.params, train_seed=0) == base.params and moved.params.train_seed == 5
    assert base.spec.key != moved.spec.key


@pytest.fixture(scope="module")
def smoke_frames():
    section, jobs = _smoke_study()
    frames = {}
    for j in jobs:
        f, _ = section.study(j.task, j.params)
        for k, v in f.items():
            frames.setdefault(k, []).append(v)
    return {k: pd.concat(v, ignore_index=True) for k, v in frames.items()}, jobs[0].params


def test_section_10_measures_every_task_configuration_and_episode(smoke_frames):
    from hr.report.sections import simulators as section

    frames, p = smoke_frames
    grid = section._grid(p)
    assert grid == [("reset", 1), ("reset", 5), ("teleport", 5)]
    eps = frames["episodes"]
    for task in p_tasks(frames):
        e = eps[eps.task == task]
        assert len(e) == p.episodes * len(grid) and set(e.seed) == {p.bench_seed + i for i in range(p.episodes)}
    runs = frames["runs"]
    assert len(p_tasks(frames)) == 3  # PandaReach, PandaReach under joint control, FetchReach
    assert (runs.cpu_s_per_episode > 0).all() and len(runs) == 3 * len(grid) * -(-p.episodes // p.batch)
    tele = runs[runs.sync_mode == "teleport"]
    assert (tele.teleports == p.batch * (-(-p.steps // 5) - 1)).all()  # one before every real step but the first
    fetch_err = tele[tele.task == "FetchReach-v4"].placement_error_mm_max.max()
    assert fetch_err < 1e-5  # MuJoCo's state written: the site lands on the imagined position


def p_tasks(frames):
    return list(frames["costs"].task.unique())


class _Res:
    def __init__(self, frames):
        self._f = frames

    def frames(self, name):
        return self._f[name]


def test_section_10s_speedup_is_the_median_over_runs_and_its_verdict_reads_the_paired_interval(smoke_frames):
    from hr.report.sections import simulators as section

    frames, p = smoke_frames
    runs = frames["runs"].copy()
    eps = frames["episodes"].copy()
    # timings rewritten: N = 1 costs 4, 5, 100 (one slow run must not move the median), N = 5 costs 1
    runs.loc[runs.sync_interval == 1, "cpu_s_per_episode"] = np.resize([4.0, 5.0, 100.0], (runs.sync_interval == 1).sum())
    runs.loc[runs.sync_interval == 5, "cpu_s_per_episode"] = 1.0
    eps["simulator_final_state_success"] = True
    eps["final_state_success"] = True
    table = section.speedup_table(_Res({**frames, "runs": runs, "episodes": eps}), p.steps)
    b = table[(table.path == "batched") & (table.sync_interval == 5)]
    per_run = runs[(runs.sync_interval == 1)].groupby("task").cpu_s_per_episode.median()
    for r in b.itertuples():
        assert r.speedup == pytest.approx(float(np.median(runs[(runs.task == r.task) & (runs.sync_interval == 1)]
                                                           .cpu_s_per_episode)) / 1.0)
        assert r.final_state_error == 0.0 and r.estimate_verdict.startswith("not within: not shown")  # 4 episodes
    assert len(per_run) == 3
    eps.loc[(eps.sync_interval == 5) & (eps.seed == eps.seed.min()), "final_state_success"] = False
    flipped = section.speedup_table(_Res({**frames, "runs": runs, "episodes": eps}), p.steps)
    row = flipped[(flipped.path == "batched") & (flipped.sync_interval == 5)].iloc[0]
    assert row.final_state_error == pytest.approx(1 / p.episodes) and row.final_state_success == pytest.approx(1 - 1 / p.episodes)


def test_the_break_even_step_cost_prices_section_8s_runs():
    """C = S c + R: with c measured, R follows per run and c* = (R_N - R_1) / (S_1 - S_N) makes both cost the same;
    a crossing section 8 did not decide gives no number."""
    from hr.report.sections import simulators as section

    gains = pd.DataFrame([
        {"algo": "ppo", "sync_interval": 1, "model": "none", "median_simulator_steps_to_095": 60_000.0,
         "median_cpu_s_to_095": 50.0},
        {"algo": "ppo", "sync_interval": 10, "model": "position_velocity", "median_simulator_steps_to_095": 10_000.0,
         "median_cpu_s_to_095": 60.0},
        {"algo": "sac", "sync_interval": 1, "model": "none", "median_simulator_steps_to_095": np.nan,
         "median_cpu_s_to_095": np.nan},
        {"algo": "sac", "sync_interval": 5, "model": "position", "median_simulator_steps_to_095": 5.0,
         "median_cpu_s_to_095": 5.0}])
    table = section.break_even(gains, 0.5e-3).set_index("algo")
    ppo = table.loc["ppo"]
    star = ((60.0 - 10_000 * 0.5e-3) - (50.0 - 60_000 * 0.5e-3)) / 50_000  # (55 - 20) / 50,000 s
    assert ppo.break_even_step_ms == pytest.approx(star * 1e3) and ppo.break_even_over_measured == pytest.approx(star / 0.5e-3)
    assert not ppo.saves_cpu_now
    row = ppo.to_dict()  # at the break-even step both cost the same: the predicted ratio is 1
    assert section.predicted_ratio(row, star - 0.5e-3) == pytest.approx(1.0)
    assert section.predicted_ratio(row, 2 * star) < 1.0
    assert table.loc["sac"].note.startswith("not decided") and ppo.note.startswith("priced")
    unpriced = section.break_even(gains, float("nan")).set_index("algo").loc["ppo"]
    assert unpriced.note.startswith("not priced: section 8's runs did not record") and pd.isna(unpriced.get("cpu_s"))


def test_section_8s_step_cost_is_its_runs_simulator_cpu_over_their_steps_pooled():
    from hr.report.sections import hybrid_training

    summary = pd.DataFrame({"simulator_steps": [60_000.0, 12_000.0], "simulator_cpu_s": [60.0, 18.0]})
    assert hybrid_training.step_cost_s(summary) == pytest.approx(78.0 / 72_000)  # pooled, not the mean of 1 and 1.5 ms
    assert np.isnan(hybrid_training.step_cost_s(summary.assign(simulator_cpu_s=[60.0, np.nan])))
    assert np.isnan(hybrid_training.step_cost_s(summary.drop(columns="simulator_cpu_s")))


def test_a_slowed_layout_costs_its_extra_cpu_time_and_changes_nothing_else():
    import time

    from hr.envs import make_env
    from hr.stepper import REACH, BatchStepper, SlowedLayout

    runs = {}
    # a first plain run warms the process (its first steps cost more); then plain and slowed in turns, three of each,
    # compared by their cheapest (what a neighbour on the other core adds to one run is not the layout's)
    order = [("warm-up", REACH)] + [(n, lay) for _ in range(3) for n, lay in (("plain", REACH),
                                                                              ("slowed", SlowedLayout(REACH, 2e-3)))]
    for name, layout in order:
        env = make_env()
        obs = env.reset(seed=3)[0]
        stepper = BatchStepper([env], layout=layout)
        stepper.start(np.asarray(obs["observation"])[None])
        c0 = time.process_time()
        for _ in range(20):
            stepper.step(np.full((1, 3), 0.3, np.float32))
        spent = time.process_time() - c0
        runs[name] = (min(spent, runs.get(name, (np.inf,))[0]), env.unwrapped.robot.get_ee_position().copy(),
                      stepper.pv.copy())
    assert runs["slowed"][0] - runs["plain"][0] >= 20 * 2e-3 * 0.95
    assert np.array_equal(runs["slowed"][1], runs["plain"][1]) and np.array_equal(runs["slowed"][2], runs["plain"][2])


def test_pandapush_is_a_task_of_the_pybullet_adapter_and_fast_rollout_records_what_pybullet_had():
    """PandaPush-v3 through hr.tasks: fast_rollout at N = 1 holds, step by step, the end effector and the cube as
    PyBullet had them (read back from it), and judges the cube against the goal as the task's own is_success."""
    push = tasks.task("PandaPush-v3")
    assert (push.simulator, push.position_count, push.goal_of, push.can_teleport) == ("pybullet", 6, (3, 6), True)

    class Still:  # a world model that imagines nothing moving (never called at N = 1)
        inputs, markov = "position", False

        def delta(self, position, _velocity, action):
            return np.zeros((len(position), 6))

    seeds = [21, 22]
    envs, refs = [push.make(50) for _ in seeds], [push.make(50) for _ in seeds]
    rec = fast_rollout(envs, push.policy, Still(), 1, 50, seeds, task="PandaPush-v3")
    for b, (r, s) in enumerate(zip(refs, seeds)):
        o = r.reset(seed=s)[0]
        u = r.unwrapped
        for t in range(50):
            o, _, _, _, info = r.step(rec.actions[b, t].astype(np.float32))
            read = np.concatenate([u.robot.get_ee_position(), u.sim.get_base_position("object")])
            assert np.allclose(rec.simulator[b, t + 1], read, atol=1e-6)
        assert rec.member(b).summary()["final_state_success"] == bool(info["is_success"])
    assert any(rec.member(b).summary()["final_state_success"] for b in range(2))  # the scripted pusher pushed


def test_every_task_steps_side_by_side_and_the_direct_step_replays_env_step():
    rows = {r["task"]: r for r in cost_model.step_costs(["PandaPush-v3", "FetchPush-v4"], steps=10, rounds=1)}
    assert set(rows) == {"PandaPush-v3", "FetchPush-v4"}
    assert all(np.isfinite(v) and v > 0 for r in rows.values() for k, v in r.items() if k.endswith("_ms"))
    assert rows["FetchPush-v4"]["simulator"] == "mujoco" and rows["PandaPush-v3"]["simulator"] == "pybullet"


def test_the_training_environment_takes_fetchreach_and_steps_mujoco_as_the_environment_itself():
    """HybridVecEnv(task=FetchReach-v4): the learner acts with 3 values; at N = 1 every step is MuJoCo's own (read
    back against the environment stepped with the same actions), the replay keeps the gripper site's position,
    velocity and delta; at N = 5 an imagined step leaves MuJoCo's state alone."""
    from hr.hybrid_env import HybridVecEnv

    venv = HybridVecEnv(2, 1, task=FETCH, max_episode_steps=20)
    assert venv.action_space.shape == (3,) and venv.observation_space["observation"].shape == (10,)
    venv.seed(7)
    obs = venv.reset()
    refs = [FETCH.make(20) for _ in range(2)]
    ref_obs = [r.reset(seed=s)[0] for r, s in zip(refs, (7, 8))]
    assert np.array_equal(obs["observation"], np.stack([o["observation"] for o in ref_obs]))
    rng = np.random.default_rng(0)
    for _ in range(10):
        a = rng.uniform(-1, 1, (2, 3)).astype(np.float32)
        obs, _, _, infos = venv.step(a)
        for b, r in enumerate(refs):
            o = r.step(FETCH.env_action(a[b]))[0]
            assert np.array_equal(obs["observation"][b], o["observation"]) and infos[b]["is_real"]
            assert np.array_equal(venv.members.envs[b].unwrapped.data.qpos, r.unwrapped.data.qpos)
    frame = venv.members.replay.train_frame()
    assert len(frame) + len(venv.members.replay.held_frame()) == 20
    row, first = frame.iloc[0], ref_obs[0]["observation"]
    assert np.allclose([row.x, row.y, row.z], first[:3]) and np.allclose([row.vx, row.vy, row.vz], first[5:8])

    model = CompiledWorldModel(lambda x: GAIN * x[:, 3:6], inputs="position")
    five = HybridVecEnv(1, 5, model, task=FETCH, max_episode_steps=20)
    five.seed(3)
    five.reset()
    data = five.members.envs[0].unwrapped.data
    imagined = 0
    for _ in range(10):
        before = (data.qpos.copy(), data.time)
        _, _, _, infos = five.step(np.full((1, 3), 0.5, np.float32))
        if not infos[0]["is_real"]:
            imagined += 1
            assert np.array_equal(data.qpos, before[0]) and data.time == before[1]
    assert imagined == 8


def test_section_10_pays_up_to_the_fastest_configuration_shown_within_synced_and_imagined_apart():
    from hr.report.sections import simulators as section

    rows = [("A", "batched", "reset", 1, 1.0, "within"), ("A", "batched", "reset", 5, 4.8, "within"),
            ("A", "batched", "teleport", 5, 3.9, "within"), ("A", "batched", "reset", 20, 15.0, "not within: outside"),
            ("A", "batched", "reset", 50, 40.0, "within"), ("A", "paper-faithful", "reset", 20, 9.0, None),
            ("B", "batched", "reset", 1, 1.0, "within"), ("B", "batched", "reset", 5, 5.0, "not within: outside"),
            ("B", "batched", "reset", 50, 41.0, "not within: outside")]
    speed = pd.DataFrame(rows, columns=["task", "path", "sync_mode", "sync_interval", "speedup", "estimate_verdict"])
    speed = speed.assign(simulator="s", episodes=323, final_state_error_high=0.02, controller="scripted")
    trained = speed[speed.task == "A"].assign(controller="sac_her", speedup=lambda d: d.speedup / 2)  # the same task
    trained.loc[(trained.sync_interval == 5) & (trained.sync_mode == "reset"), "estimate_verdict"] = "not within: outside"
    both = section.pays_up_to(pd.concat([speed, trained], ignore_index=True), 50).set_index(["task", "controller"])
    assert list(both.index) == [("A", "scripted"), ("B", "scripted"), ("A", "sac_her")]  # one row per task and controller
    assert (both.loc[("A", "sac_her")].synced_speedup_within, both.loc[("A", "sac_her")].synced_sync_mode) == (1.95, "teleport")
    assert both.loc[("A", "scripted")].synced_speedup_within == 4.8
    pays = section.pays_up_to(speed, 50).set_index("task")
    a, b = pays.loc["A"], pays.loc["B"]
    assert (a.synced_speedup_within, a.synced_sync_interval, a.synced_sync_mode) == (4.8, 5, "reset")
    assert a.imagined_speedup_within == 40.0 and a.imagined_sync_interval == 50
    assert pd.isna(b.synced_speedup_within) and b.synced_speedup_within_text == "no 1 < N < T shown within 0.05"
    assert pd.isna(b.imagined_speedup_within) and b.imagined_speedup_within_text == "no N >= T shown within 0.05"
    wide = section.pays_up_to(speed, 100).set_index("task").loc["A"]
    assert wide.imagined_speedup_within_text == "no N of the grid reaches T" and wide.synced_speedup_within == 40.0


def test_section_10s_glance_rows_read_its_table(tmp_path):
    from hr.report import glance

    pays = pd.DataFrame([{"task": "FetchReach-v4", "simulator": "MuJoCo", "episodes": 323, "synced_speedup_within": 13.1,
                          "synced_speedup_within_text": "", "synced_sync_mode": "teleport", "synced_sync_interval": 20,
                          "synced_error_high": 0.018, "imagined_speedup_within": 41.4, "imagined_speedup_within_text": "",
                          "imagined_sync_mode": "reset", "imagined_sync_interval": 50, "imagined_error_high": 0.018}])
    pays.to_csv(tmp_path / "simulators_pays_up_to.csv", index=False)
    row = glance._simulators(tmp_path)[0]
    assert row["answer"] == "yes" and row["number"] == ("13.1x at N = 20, teleport (error up to 0.018); imagination "
                                                        "alone (N >= T) 41.4x")
    pays.assign(synced_speedup_within=np.nan, synced_speedup_within_text="no 1 < N < T shown within 0.05").to_csv(
        tmp_path / "simulators_pays_up_to.csv", index=False)
    row = glance._simulators(tmp_path)[0]
    assert row["answer"] == "no" and row["number"].startswith("no 1 < N < T shown within 0.05; imagination alone")
    pays.assign(controller="sac_her").to_csv(tmp_path / "simulators_pays_up_to.csv", index=False)
    assert glance._simulators(tmp_path)[0]["question"].startswith("On FetchReach-v4 (MuJoCo) with a trained SAC + HER "
                                                                  "controller, does hybrid rollout pay")



class _Art:
    """An artifact as section 10's selection reads one: its folder's checkpoints.csv."""

    def __init__(self, folder, success):
        folder.mkdir()
        self.path, self.manifest = folder, {}
        pd.DataFrame({"timesteps": [2000, 4000], "success_rate": [success[0], success[1]], "reward_mean": [-30.0, -20.0],
                      "episodes": [50, 50]}).to_csv(folder / "checkpoints.csv", index=False)

    def file(self, name):
        return self.path / name


def test_the_trained_controller_is_the_best_seed_and_below_the_gate_its_study_is_left_out(tmp_path):
    """Section 1's selection and gate on section 10's SAC with HER: the seed with the best checkpoint success is kept;
    it is studied only at or above evaluation.min_success (quick: 0.9), and a failure is said, not skipped silently."""
    from types import SimpleNamespace

    from hr.report.context import Context
    from hr.report.sections import simulators as section

    ctx = Context.create("quick")
    jobs = [SimpleNamespace(task="FetchReach-v4", seed=s) for s in (0, 1)]
    arts = [_Art(tmp_path / "a", (0.5, 0.88)), _Art(tmp_path / "b", (0.7, 0.96))]
    got = section.collect_trained(ctx, jobs, arts)
    assert got.kept == {"FetchReach-v4": arts[1]} and not got.failed
    assert got.gate.iloc[0].selected_seed == 1 and got.gate.iloc[0].checkpoint_success == 0.96
    study = section.trained_simulator_jobs(ctx, got)
    assert [(j.task, j.controller, j.model) for j in study] == [("FetchReach-v4", "sac_her", arts[1])]
    low = [_Art(tmp_path / "c", (0.5, 0.88)), _Art(tmp_path / "d", (0.7, 0.86))]
    failed = section.collect_trained(ctx, jobs, low)
    assert failed.kept == {} and section.trained_simulator_jobs(ctx, failed) == []
    assert failed.failed == {"sac_her-FetchReach-v4": "SAC_HER-FETCHREACH-V4 failed the gate: its best seed (0 of 2) "
                             "reached success 0.88 on the checkpoint episodes, below evaluation.min_success = 0.9"}
    # the profile's trainings: section 1's final training on FetchReach, the RL Zoo's recipe, one per seed
    train = section.trained_controller_jobs(ctx)
    assert [(j.task, j.seed, j.algo, j.timesteps) for j in train] == [("FetchReach-v4", 0, "sac", 20_000),
                                                                      ("FetchReach-v4", 1, "sac", 20_000)]
    assert train[0].hyper["her"] == {"n_sampled_goal": 4, "goal_selection_strategy": "future"}
    assert train[0].params["task"] == "FetchReach-v4" and train[0].checkpoint.eval_episodes == 50
