"""Contact (hr.push, hr.contact, report section 9): the scripted controller, the three model families,
and the hybrid loop on PandaPush."""

import dataclasses

import numpy as np
import pytest

from hr import contact
from hr.engine import CompiledWorldModel
from hr.push import make_push_env, scripted_push
from hr.world_model import WorldModel


def test_the_scripted_push_controller_solves_fresh_episodes():
    successes = []
    for seed in range(7000, 7020):  # seeds no other test or profile uses
        env = make_push_env(50)
        obs, _ = env.reset(seed=seed)
        done, info = False, {}
        while not done:
            obs, _, terminated, truncated, info = env.step(scripted_push(obs))
            done = terminated or truncated
        successes.append(info["is_success"])
        env.close()
    assert np.mean(successes) >= 0.9, successes


def test_n1_is_the_plain_simulator_on_push():
    t = contact.task("push")
    rec = contact.rollout(t, None, "mlp", 1, 30, [7100, 7101])
    for b, seed in enumerate((7100, 7101)):
        env = make_push_env(30)
        obs, _ = env.reset(seed=seed)
        for s in range(30):
            obs, *_ = env.step(scripted_push(obs))
            # the record reads PyBullet (float64), the observation is its float32 copy
            np.testing.assert_allclose(rec.simulator[b, s + 1], obs["observation"][[0, 1, 2, 6, 7, 8]], atol=1e-6)
    np.testing.assert_allclose(rec.observed, rec.simulator, atol=1e-6)
    assert rec.real.all()


@pytest.fixture(scope="module")
def push_data():
    return contact.collect(contact.task("push"), 4, 12, 0, 0.3)


@pytest.mark.parametrize("family", contact.FAMILIES)
def test_every_family_has_the_states_shape_and_compiles_exactly(push_data, family):
    model = contact.fit(family, push_data, 16, 2, 64, 1e-3, 0)
    x = contact.inputs(family, push_data)
    # positions (6), velocities (6, markov), the gripper relative to the cube (3), action (3)
    width = {"mlp": 12, "markov": 18, "gru": 12, "transformer": 12}[family]
    window = family in ("gru", "transformer")
    assert x.shape == ((4 * 12, contact.HISTORY, width) if window else (4 * 12, width))
    assert isinstance(model, WorldModel) and model.inputs == contact.FAMILY_INPUTS[family] and model.width == 6
    compiled = CompiledWorldModel(model)
    torch_out, numpy_out = contact.one_at_a_time(model)(x[:8]), compiled(x[:8])
    assert torch_out.shape == numpy_out.shape == (8, 6)  # arm and cube deltas
    # as close as torch: a model with an output scale is normalized explicitly (the cube's resting height
    # barely varies; folded into the first layer it would cancel, about 6e-7 m off on these data)
    assert compiled.normalize is not None
    np.testing.assert_allclose(numpy_out, torch_out, rtol=1e-5, atol=2e-8)
    rec = contact.rollout(contact.task("push"), compiled, family, 4, 12, [7200, 7201], mode="teleport")
    assert rec.real[:, ::4].all() and not rec.real[:, 1::4].any()
    assert len(rec.summaries(contact.task("push"))) == 2


def test_the_gru_window_repeats_the_first_state_before_the_start():
    pos = np.arange(2 * 4 * 3, dtype=float).reshape(2, 4, 3)
    act = np.ones((2, 3, 3))
    w = contact.windows(pos, act, k=3)
    assert w.shape == (2, 3, 3, 6)
    np.testing.assert_array_equal(w[0, 0, 0, :3], pos[0, 0])  # padding: the first position, zero action
    np.testing.assert_array_equal(w[0, 0, 0, 3:], 0.0)
    np.testing.assert_array_equal(w[1, 2, :, :3], pos[1, :3])  # the last window: steps 0, 1, 2
    np.testing.assert_array_equal(w[1, 2, -1, 3:], 1.0)


def test_bad_contact_input_is_refused_on_one_line(push_data):
    with pytest.raises(ValueError, match="task: unknown 'slide'; allowed: reach, push"):
        contact.task("slide")
    with pytest.raises(ValueError, match="family: unknown 'lstm'"):
        contact.inputs("lstm", push_data)
    with pytest.raises(ValueError, match="mode: unknown sync mode 'ik'"):
        contact.rollout(contact.task("reach"), None, "mlp", 1, 5, [0], mode="ik")
    with pytest.raises(ValueError, match="step: a world model is needed for N > 1"):
        contact.rollout(contact.task("reach"), None, "mlp", 5, 5, [0])
    with pytest.raises(ValueError, match="family: unknown 'lstm'"):
        contact.rollout(contact.task("reach"), None, "lstm", 1, 5, [0])
    for bad in (-0.01, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="contact_margin: must be"):
            contact.rollout(contact.task("push"), None, "mlp", 1, 5, [0], contact_margin=bad)
    with pytest.raises(ValueError, match="contact_interval: the contact schedule needs the scene"):
        contact.rollout(contact.task("push"), None, "mlp", 1, 5, [0], contact_interval=1)


def test_teleport_puts_arm_and_cube_where_the_model_imagined_them():
    """Read back from PyBullet: the arm's end effector at the imagined position (IK, within a millimetre) and
    the cube exactly there, at rest; an imagined cube inside the table is lifted onto it and one above it
    lowered onto it, and said so."""
    t = contact.task("push")
    env = make_push_env(10)
    obs, _ = env.reset(seed=7300)
    u = env.unwrapped
    start = contact.simulator_state(u, t)
    target = start + np.array([0.03, -0.02, 0.04, 0.05, 0.04, 0.0])
    rec = contact._teleport(u, t, target)
    after = contact.simulator_state(u, t)
    assert np.linalg.norm(after[:3] - target[:3]) < 1e-3 and rec["arm_error_m"] < 1e-3 and rec["fallback"] == ""
    np.testing.assert_allclose(after[3:5], target[3:5], atol=1e-9)
    assert after[5] == pytest.approx(0.02)
    assert np.allclose(u.sim.get_base_velocity("object"), 0.0)
    assert rec["cube_jump_m"] == pytest.approx(np.linalg.norm(after[3:] - start[3:])) and rec["cube_lifted_m"] == 0.0
    for height, key in ((-0.01, "cube_lifted_m"), (0.07, "cube_lowered_m")):
        moved = target.copy()
        moved[5] = height
        rec = contact._teleport(u, t, moved)
        assert contact.simulator_state(u, t)[5] == pytest.approx(0.02) and rec[key] == pytest.approx(abs(height - 0.02))
    env.close()


def _pybullet_state(u):
    """Everything PyBullet holds of PandaPush's bodies: the arm's joints and the cube's pose and velocities."""
    pc, sim = u.sim.physics_client, u.sim
    arm = sim._bodies_idx[u.robot.body_name]
    joints = [pc.getJointState(arm, j)[:2] for j in range(pc.getNumJoints(arm))]
    cube = sim._bodies_idx["object"]
    return np.concatenate([np.ravel(joints), *pc.getBasePositionAndOrientation(cube), *pc.getBaseVelocity(cube)])


def test_a_teleport_the_simulator_cannot_hold_falls_back_and_leaves_pybullet_as_it_was():
    """An imagined end effector out of the arm's reach (IK lands beyond the tolerance) or a cube the
    separation cannot free from the arm: nothing is written, read back from PyBullet, and the fallback is
    named; a cube a few millimetres inside the fingers is pushed out of them (no penetration left)."""
    t = contact.task("push")
    env = make_push_env(10)
    env.reset(seed=7310)
    u = env.unwrapped
    for _ in range(3):
        u.robot.set_action(np.array([0.5, 0.2, -0.3], np.float32))
        u.sim.step()
    before = _pybullet_state(u)
    start = contact.simulator_state(u, t)
    far = start + np.array([2.0, 0.0, 0.0, 0.05, 0.0, 0.0])
    rec = contact._teleport(u, t, far)
    assert rec["fallback"] == "arm beyond tolerance" and rec["arm_error_m"] > contact.PLACEMENT_TOLERANCE
    np.testing.assert_array_equal(_pybullet_state(u), before)
    # the cube imagined where the fingers are: separated, or (if it cannot be) a fallback, never left inside
    rec = contact._teleport(u, t, np.r_[start[:2], 0.03, start[:2], 0.02])
    pc, sim = u.sim.physics_client, u.sim
    deepest = min((c[8] for c in pc.getClosestPoints(sim._bodies_idx[u.robot.body_name], sim._bodies_idx["object"], 0.0)),
                  default=0.0)
    if rec["fallback"]:
        assert rec["fallback"] == "cube inside the arm"
    else:
        assert deepest >= -contact.PENETRATION and rec["cube_separated_m"] > 0
    with pytest.raises(ValueError, match="tolerance: must be"):
        contact.rollout(t, None, "mlp", 1, 5, [0], tolerance=0.0)
    env.close()


def test_a_reused_push_environment_repeats_a_fresh_ones_first_episode_bit_for_bit():
    """PyBullet read back every step (the arm's joints, the cube's pose and velocities): an episode after
    three pushing episodes in the same environment equals a fresh environment's first, with the same seed
    and actions (hr.push.FreshContacts renews the cube's contact state)."""
    def episode(env, seed):
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        states = []
        for _ in range(40):
            obs, *_ = env.step(np.clip(scripted_push(obs) + 0.3 * rng.standard_normal(3), -1, 1).astype(np.float32))
            states.append(_pybullet_state(env.unwrapped))
        return np.array(states)

    fresh_env = make_push_env(40)
    fresh = episode(fresh_env, 7001)
    fresh_env.close()
    used = make_push_env(40)
    for other in (7002, 7003, 7004):
        episode(used, other)
    again = episode(used, 7001)
    used.close()
    assert np.ptp(fresh[:, -6:-3], axis=0).max() > 0.01 or np.ptp(fresh[:, 0]) > 0  # something moved
    np.testing.assert_array_equal(again, fresh)


class _Sinking:
    """A world model that sinks the cube 1 cm per step and slides it 1 cm in y, wherever the arm is."""

    def __call__(self, x):
        out = np.zeros((len(x), 6))
        out[:, 4], out[:, 5] = 0.01, -0.01
        return out


def test_a_constrained_models_imagined_cube_stays_on_the_table_and_rests_untouched():
    """Read from the rollout's observed state and from PyBullet after every step: under the scene's rules a
    model that sinks and slides the cube leaves it on the table's surface, unmoved while the arm is far; the
    same model without the rules sinks it (so the check can fail)."""
    t = contact.task("push")
    data = contact.collect(t, 6, 30, 7600, 0.3)
    scene = contact.Scene.learn(data)
    seeds = [7610, 7611]
    rec = contact.rollout(t, _Sinking(), "mlp", 10, 12, seeds, "teleport", scene=scene)
    imagined = ~rec.real
    assert np.all(np.abs(rec.observed[:, 1:, 5] - scene.rest_height) <= contact.SURFACE_TOLERANCE)
    assert rec.off_surface(scene.rest_height).sum() == 0
    far = ~scene.near(rec.observed[:, :-1].reshape(-1, 6)).reshape(2, -1) & imagined
    moved = np.abs(rec.observed[:, 1:, 4] - rec.observed[:, :-1, 4]) > 0
    assert far.any() and not (moved & far).any()
    assert np.all(np.abs(rec.simulator[:, 1:, 5] - 0.02) < 0.005)  # PyBullet's cube on the table as well
    raw = contact.rollout(t, _Sinking(), "mlp", 10, 12, seeds, "teleport")
    assert raw.off_surface(0.02).sum() > 0


class _Flinging:
    """A world model that throws the cube 0.2 m along x and lifts it 5 cm every step (no arm motion)."""

    def __call__(self, x):
        out = np.zeros((len(x), 6))
        out[:, 3], out[:, 5] = 0.2, 0.05
        return out


def test_a_constrained_models_imagined_cube_never_leaves_the_table_top():
    """Under the scene's rules a model that flings the cube off the table and lifts it leaves every imagined
    cube over the table top at its resting height (read from the observed state), its centre held at the
    table's edge; without the rules the same model takes it beyond the edge (so the check can fail). The
    arm is placed by hand within touching distance so that the cube may move at all."""
    t = contact.task("push")
    data = contact.collect(t, 6, 30, 7600, 0.3)
    scene = contact.Scene.learn(data)
    x0, x1, y0, y1 = contact.TABLE_XY
    positions = np.array([[0.0, 0.0, 0.02, 0.0, 0.0, 0.02], [0.1, 0.1, 0.02, 0.1, 0.1, 0.02]])
    state = positions
    for _ in range(10):  # the cube's delta under the rules, from a state next to the arm, again and again
        delta = scene.apply(state, _Flinging()(state), np.ones(2, bool))
        state = state + delta
        assert np.all((state[:, 3] >= x0) & (state[:, 3] <= x1) & (state[:, 4] >= y0) & (state[:, 4] <= y1))
        assert np.all(state[:, 5] == scene.rest_height)
    assert np.all(state[:, 3] == x1)  # held at the edge, not stopped short of it
    assert not scene.off_surface(state[:, 5]).any()
    assert (positions + 10 * _Flinging()(positions))[:, 3].max() > x1  # the raw model would leave it
    rec = contact.rollout(t, _Flinging(), "mlp", 10, 12, [7612, 7613], "teleport", scene=scene)
    cube = rec.observed[:, 1:, 3:6]
    assert np.all((cube[..., 0] >= x0) & (cube[..., 0] <= x1) & (cube[..., 1] >= y0) & (cube[..., 1] <= y1))
    assert rec.off_surface(scene.rest_height).sum() == 0


def test_the_contact_schedule_steps_the_simulator_where_contact_is_predicted():
    """The stepper's contact trigger: with N = 10 and contact interval 2, a member is real every second step
    while its trigger fires and every tenth otherwise (the real steps read from the record)."""
    from hr.stepper import BatchStepper

    class Trigger(contact._Windowed):
        def in_contact(self, positions, actions):
            return np.array([self.t >= 20, False])

    t = contact.task("push")
    envs = t.environments(2, 40)
    obs = [e.reset(seed=s)[0]["observation"] for e, s in zip(envs, (7620, 7621))]
    full = np.stack(obs).astype(np.float64)
    model = Trigger(lambda x: np.zeros((len(x), 6)), "mlp", full[:, [0, 1, 2, 6, 7, 8]], t)
    stepper = BatchStepper(envs, [model], 10, mode="teleport", layout=contact.TaskLayout(t, 18), on_step=model.observe,
                           contact=model.in_contact, contact_interval=2)
    stepper.start(full)
    real = np.array([stepper.step(np.zeros((2, 3), np.float32))[0].copy() for _ in range(40)])
    assert list(np.flatnonzero(real[:, 1])) == [0, 10, 20, 30]
    assert list(np.flatnonzero(real[:, 0])) == [0, 10, 20, 22, 24, 26, 28, 30, 32, 34, 36, 38]
    with pytest.raises(ValueError, match="contact_interval: must be an integer from 1 to sync_interval"):
        BatchStepper(envs, [model], 3, contact=model.in_contact, contact_interval=4)
    t.release(envs)


class _Push:
    """A world model that pushes the imagined arm +1 cm in x per step and leaves the cube."""

    def __call__(self, x):
        out = np.zeros((len(x), 6))
        out[:, 0] = 0.01
        return out


def test_the_simulator_does_not_move_at_imagined_steps_read_from_pybullet():
    t = contact.task("push")
    rec = contact.rollout(t, _Push(), "mlp", 4, 9, [7400, 7401])
    for s in (1, 2, 3, 5, 6, 7):  # after the imagined steps 1-3 and 5-7 PyBullet still holds the last real state
        np.testing.assert_array_equal(rec.simulator[:, s + 1], rec.simulator[:, s])
    assert not np.array_equal(rec.simulator[:, 5], rec.simulator[:, 4])  # the real step at t = 4 moved it
    np.testing.assert_allclose(rec.observed[:, 2, 0] - rec.observed[:, 1, 0], 0.01)  # the model's imagined step
    tele = contact.rollout(t, _Push(), "mlp", 4, 9, [7400, 7401], mode="teleport")
    assert len(tele.placements) == 4 and all(p["arm_error_m"] < 0.01 for p in tele.placements)
    assert {p["step"] for p in tele.placements} == {4, 8}


def test_the_batched_engine_leaves_pybullet_alone_at_imagined_steps():
    from conftest import random_world_model, scaled_model
    from hr import engine, sync
    from hr.envs import make_env

    policy = engine.CompiledPolicy.from_sb3(scaled_model("ppo", 30.0, 1.0), "ppo")
    envs = [make_env(10) for _ in range(2)]
    rec = sync.fast_rollout(envs, policy, engine.CompiledWorldModel(random_world_model()), 6, 4, [7500, 7501])
    for b, e in enumerate(envs):  # one real step (t = 0), then three imagined ones: the arm is where t = 0 left it
        np.testing.assert_allclose(e.unwrapped.robot.get_ee_position(), rec.simulator[b, 1], atol=1e-6)
        assert not np.allclose(rec.observed[b, 4], rec.simulator[b, 1])


def _table(rows):
    import pandas as pd

    out = []
    for mode, n, verdict, err, own, speed in rows:
        out.append({"env": "PandaPush-v3", "model": "gru", "sync_mode": mode, "schedule": "fixed", "sync_interval": n,
                    "estimate_verdict": verdict,
                    "final_state_error": err, "pure_simulator_final_state_success": 0.9,
                    "simulator_own_final_state_success": own, "speedup": speed, "teleports": 0,
                    "arm_error_mm_max": float("nan"), "placements_beyond_tolerance": 0, "cubes_lifted": 0})
    return pd.DataFrame(out)


def test_keeps_up_to_and_the_answer_read_the_estimate_not_the_simulators_own_success():
    from hr.report.sections import contact as section

    table = _table([("reset", 1, "within", 0.0, 0.9, 1.0), ("reset", 2, "within", 0.02, 0.4, 1.8),
                    ("reset", 5, "not within: not shown within the margin ([0.01, 0.08] on 60 episodes)", 0.03, 0.02, 3.5),
                    ("reset", 10, "within", 0.0, 0.0, 6.0),
                    ("teleport", 1, "within", 0.0, 0.9, 1.0), ("teleport", 2, "not within: outside the margin", 0.3, 0.95, 1.5)])
    keeps = section.keeps_up_to(table).set_index("sync_mode")
    # reset: the estimate holds at N = 2 although the simulator's own success collapsed; N = 10 does not count
    # once N = 5 is not shown within the margin; teleport: the simulator's own success stays high but the estimate is off at N = 2
    assert keeps.loc["reset", "keeps_up_to_n"] == 2 and keeps.loc["reset", "stopped_by"].startswith("N = 5: not within: not shown")
    assert keeps.loc["reset", "largest_error_up_to_there"] == 0.02 and keeps.loc["reset", "speedup_there"] == 1.8
    assert keeps.loc["teleport", "keeps_up_to_n"] == 1
    assert keeps.loc["teleport", "stopped_by"] == "N = 2: not within: outside the margin"
    assert section.verdict(0.0, 0.04, 300) == "within"
    assert section.verdict(0.06, 0.2, 300) == "not within: outside the margin"
    assert section.verdict(0.0, 0.06, 60) == "not within: not shown within the margin ([0.000, 0.060] on 60 episodes)"
    assert section.verdict(0.05, 0.05, 60) == "within"  # at the margin itself: shown within


def test_section_9s_sample_note_states_the_rule_and_prices_the_count_the_margin_needs():
    from hr.report.context import Context
    from hr.report.sections import contact as section
    from hr.report.sections.fidelity import decided_up_to, sample_size

    n = sample_size(section.TOLERANCE)
    quick = Context.create("quick")
    text = section.sample_note(quick)
    assert quick.cfg.contact.episodes < n["for_width"] and "equivalence test" in text
    assert f"`-p contact.episodes={n['for_width']}`" in text
    share = decided_up_to(quick.cfg.contact.episodes)  # at 60 episodes one disagreement already reaches above 0.05
    assert (f"at most {share:.1%} of the episodes disagree" if share > 0 else "no episode disagrees") in text
    now = sum(j.cost for j in section.contact_jobs(quick)) / 3600
    wide = Context.create("quick", {"contact.episodes": n["for_width"]})
    need = sum(j.cost for j in section.contact_jobs(wide)) / 3600
    assert f"{need:.2f} core-hours then, against {now:.2f} now" in text and need > 2 * now
    assert section.sample_note(wide).startswith("**Sample size.** Decided as section 5") and "narrower" in section.sample_note(wide)
    few = section.sample_note(Context.create("quick", {"contact.episodes": 20}))
    assert "no configuration can be shown within it" in few


def test_section_9s_speedup_is_the_median_over_runs_of_cpu_seconds_per_episode(monkeypatch):
    from hr.report.sections import contact as section

    cost = {1: [4.0, 5.0, 100.0], 5: [1.0, 1.0, 2.0]}  # per run; one slow run at N = 1 must not move the median

    def fake(t, step, family, n, horizon, seeds, mode="reset", faithful=False, **_):
        k = len(calls.setdefault((n, faithful), []))
        calls[(n, faithful)].append(1)
        sec = cost[n][k % 3] * len(seeds)
        b = len(seeds)
        return contact.ContactRecord(np.zeros((b, horizon + 1, 6)), np.zeros((b, horizon + 1, 6)),
                                     np.ones((b, horizon), bool), np.ones((b, 3)), sec, sec, [])

    calls = {}
    monkeypatch.setattr(contact, "rollout", fake)
    from hr.report.context import Context

    study = section.contact_jobs(Context.create("smoke"))[0].params
    p = dataclasses.replace(study, batch=2, steps=3, faithful_episodes=3, sync_modes=("reset",), sync_intervals=(1, 5),
                            models=("gru",))
    df, eps = section._benchmark(contact.task("push"), {"gru": object()}, {"gru": object()}, list(range(6)), p, None)
    row = df[(df.path == "compiled") & (df.sync_interval == 5)].iloc[0]
    assert row.runs == 3 and row.speedup == pytest.approx(5.0 / 1.0)
    assert len(eps) == 12 and set(eps.sync_interval) == {1, 5}


@pytest.mark.parametrize("name", ["reach", "push"])
def test_kept_environments_give_what_fresh_ones_give(name):
    """Section 9 keeps its environments (PandaPush's through hr.push.FreshContacts); the kept ones, used by
    other episodes first, give the same trajectories, bit for bit, as fresh ones (the simulator's state read
    back from PyBullet every step)."""
    import dataclasses

    reach = contact.task(name)
    assert reach.reusable
    seeds = [700, 701, 702]
    fresh = contact.rollout(dataclasses.replace(reach, reusable=False), None, "mlp", 1, 30, seeds)
    contact.rollout(reach, None, "mlp", 1, 30, [9, 8, 7], "teleport")  # the kept ones serve other episodes first
    kept_envs = reach.environments(len(seeds), 30)
    kept = contact.rollout(reach, None, "mlp", 1, 30, seeds)
    assert reach.environments(len(seeds), 30) == kept_envs  # the same objects: not made again
    np.testing.assert_array_equal(kept.simulator, fresh.simulator)
    np.testing.assert_array_equal(kept.observed, fresh.observed)
    assert fresh.simulator[:, -1].std() > 0  # the episodes differ: the comparison is not of one state


def test_the_choice_takes_the_fastest_configuration_the_decision_sample_could_show_within():
    """Chosen on the selection episodes: the fastest configuration whose interval would lie within 0.05 at the
    decision's count, were its one-way disagreements to hold; a faster one with too many disagreements is not
    taken, and with none that could pass the nearest is."""
    import pandas as pd

    from hr.report.sections import contact as section

    rows = [("gru", "teleport", "fixed", 10, 6.0, 6, 1), ("markov", "teleport", "fixed", 5, 3.4, 1, 1),
            ("gru", "teleport", "contact M = 3", 20, 3.1, 0, 0), ("mlp", "reset", "fixed", 2, 1.8, 0, 0)]
    table = pd.DataFrame([{"env": "PandaPush-v3", "model": m, "sync_mode": mode, "schedule": sch, "sync_interval": n,
                           "speedup": sp, "hybrid_only_successes": b, "simulator_only_successes": c, "episodes": 100,
                           "final_state_error": abs(b - c) / 100} for m, mode, sch, n, sp, b, c in rows])
    chosen = section.choose(table, 323)
    assert (chosen.model, chosen.sync_interval) == ("markov", 5)
    assert section.projected_high(6, 1, 100, 323) > section.TOLERANCE >= section.projected_high(1, 1, 100, 323)
    worse = table.assign(hybrid_only_successes=[9, 8, 7, 6], simulator_only_successes=0)
    assert section.choose(worse, 323).model == "mlp"  # none could pass: the nearest (fewest disagreements)


def test_the_candidates_are_the_nearest_to_passing_at_the_bar_first():
    """The configurations measured again for the choice: those at 3x or more, fewest projected disagreements
    first; slower ones only fill the list."""
    import pandas as pd

    from hr.report.sections import contact as section

    rows = [("gru", "teleport", "fixed", 10, 6.0, 6, 1), ("markov", "teleport", "fixed", 5, 3.4, 1, 1),
            ("gru", "teleport", "contact M = 3", 20, 3.1, 0, 0), ("mlp", "reset", "fixed", 2, 1.8, 0, 0),
            ("mlp", "teleport", "fixed", 1, 1.0, 0, 0)]
    table = pd.DataFrame([{"env": "PandaPush-v3", "model": m, "sync_mode": mode, "schedule": sch, "sync_interval": n,
                           "speedup": sp, "hybrid_only_successes": b, "simulator_only_successes": c, "episodes": 100,
                           "final_state_error": abs(b - c) / 100} for m, mode, sch, n, sp, b, c in rows])
    got = section.candidates(table, 4, 323)
    assert [(r.model, r.sync_interval) for r in got.itertuples()] == [("gru", 20), ("markov", 5), ("gru", 10), ("mlp", 2)]
    assert [(r.model, r.sync_interval) for r in section.candidates(table, 2, 323).itertuples()] == [("gru", 20), ("markov", 5)]


def test_the_decision_is_sized_from_the_margin_for_80_percent_power():
    """n = ((1.96 + 0.84) sd / (0.05 - |difference|))^2 from the choice's disagreements (15 hybrid-only and 21
    simulator-only of 323: 884 episodes), never below the floor, the cap where the difference leaves no room."""
    from hr.report.sections import contact as section

    assert section.decision_size(15, 21, 323, 323, 5000) == 884
    assert section.decision_size(15, 21, 323, 323, 600) == 600
    assert section.decision_size(1, 1, 323, 323, 5000) == 323
    assert section.decision_size(40, 10, 323, 323, 5000) == 5000  # 0.093 apart: outside the margin already
    assert section.decision_size(20, 10, 323, 323, 5000) > section.decision_size(15, 10, 323, 323, 5000)


def test_a_decision_job_of_another_size_or_configuration_is_another_artifact(tmp_path):
    """The key holds the job's own episode count (not the study's selection count of the same name), its
    configuration and its controller."""
    import dataclasses

    from hr.report.sections import contact as section
    from hr.report.store import Store

    study = section.ContactStudy(("gru",), 4, 2, 0.3, 20, 16, 2, 32, 1e-3, 5, (1, 5), ("teleport",), (3,), 0.03, 0.01,
                                 100, 2, 4, 3, 0, 1, 2)
    up = type("A", (), {"key": "up"})()
    job = section.DecisionJob(Store(tmp_path), "decide", study, up, 323, 0, ("pure simulator", "hybrid"),
                              ("gru", "teleport", "fixed", 5), 0)
    keys = {job.spec.key}
    for other in (dataclasses.replace(job, episodes=884), dataclasses.replace(job, config=("gru", "teleport", "fixed", 10)),
                  dataclasses.replace(job, controller=1)):
        keys.add(other.spec.key)
    assert len(keys) == 4


def test_the_controller_choice_claim_reads_the_ranks():
    import pandas as pd

    from hr.report.sections import contact as section

    choice = pd.DataFrame({"controller": list("abcde"), "simulator_final_state_success": [0.9, 0.7, 0.5, 0.4, 0.3],
                           "hybrid_final_state_success": [0.88, 0.72, 0.45, 0.41, 0.2],
                           "error": [0.02, 0.02, 0.05, 0.01, 0.1], "error_high": [0.04] * 4 + [0.15]})
    claim = section.choice_claim(choice)
    assert claim["spearman_rho"] == 1.0 and claim["same_best"] and claim["claim"].startswith("holds")
    assert claim["largest_error"] == 0.1 and claim["largest_error_controller"] == "e"
    swapped = choice.assign(hybrid_final_state_success=[0.6, 0.72, 0.45, 0.41, 0.2])
    assert section.choice_claim(swapped)["claim"] == "does not hold"


def test_run_seed_moves_section_9s_model_fits_and_nothing_else(monkeypatch):
    """``run.seed`` is the training seed: section 9's world models train on ``seed + run.seed``; their data and
    every episode stay where ``evaluation.seed`` puts them, and the job is another artifact."""
    from hr.report.context import Context
    from hr.report.sections import contact as section

    base, moved = (section.contact_jobs(Context.create("smoke", {"run.seed": s}))[0] for s in (0, 3))
    assert (base.params.train_seed, moved.params.train_seed) == (0, 3)
    assert dataclasses.replace(moved.params, train_seed=0) == base.params
    assert base.spec.key != moved.spec.key
    fits = []

    class Stop(Exception):
        pass

    def fit(family, data, hidden, epochs, batch_size, learning_rate, seed):
        fits.append(seed)
        raise Stop

    monkeypatch.setattr(contact, "fit", fit)
    p = dataclasses.replace(moved.params, controller_episodes=1, dataset_episodes=2, validation_episodes=1, steps=3)
    with pytest.raises(Stop):
        section.study(moved.task, p)
    assert fits == [p.seed + 3]
