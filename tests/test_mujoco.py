"""The MuJoCo adapter (gymnasium-robotics FetchReach-v4, FetchPush-v4) on the one batched stepper, read from MuJoCo's
own state; fast_rollout's task= and environment checks."""

import dataclasses

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from hr import fetch, tasks
from hr.engine import CompiledWorldModel
from hr.stepper import BatchStepper
from hr.sync import fast_rollout

FETCH = tasks.task("FetchReach-v4")
PUSH = tasks.task("FetchPush-v4")
GAIN = 0.029  # m per unit action: FetchReach's mean displacement (least squares on noisy scripted episodes)


def _position_model():
    return CompiledWorldModel(lambda x: GAIN * x[:, 3:6], inputs="position")


def _act(policy, pv, goal):
    return np.clip(policy.mean(pv, policy.goal_bias(goal)), -1.0, 1.0).astype(np.float32)


def test_an_unknown_task_is_refused_with_one_line():
    with pytest.raises(ValueError, match=r"^task: unknown 'FetchTeleport-v9'; allowed: PandaReach-v3, PandaPush-v3, "
                                         r"PandaReachJoints-v3, FetchReach-v4, FetchPush-v4$"):
        tasks.task("FetchTeleport-v9")
    with pytest.raises(ValueError, match="^task: unknown"):
        fast_rollout([], FETCH.policy, _position_model(), 1, 5, [], task="reach")


def test_the_fetch_layout_refuses_other_environments():
    from hr.envs import make_env

    with pytest.raises(ValueError, match="^envs: the Fetch task needs"):
        BatchStepper([make_env()], layout=FETCH.layout)


def test_the_batched_loop_at_n_1_equals_stepping_the_environment():
    seeds = [3, 11]
    envs = [FETCH.make() for _ in seeds]
    refs = [FETCH.make() for _ in seeds]
    starts = [e.reset(seed=s)[0] for e, s in zip(envs, seeds)]
    stepper = BatchStepper(envs, layout=FETCH.layout)  # no world model: every step real
    stepper.start(np.stack([o["observation"] for o in starts]))
    goal = np.stack([o["desired_goal"] for o in starts])
    obs = [r.reset(seed=s)[0] for r, s in zip(refs, seeds)]
    for _ in range(30):
        action = _act(FETCH.policy, stepper.pv, goal)
        stepper.step(action)
        obs = [r.step(FETCH.env_action(a))[0] for r, a in zip(refs, action)]
        for b, (e, r) in enumerate(zip(envs, refs)):
            assert np.array_equal(stepper.sim_pv[b], obs[b]["observation"])  # bit for bit
            assert np.array_equal(e.unwrapped.data.qpos, r.unwrapped.data.qpos)
            assert np.array_equal(e.unwrapped.data.qvel, r.unwrapped.data.qvel)
            assert e.unwrapped.data.time == r.unwrapped.data.time
    # fast_rollout at N = 1 on fresh resets: the environment's own trajectory
    rec = fast_rollout(envs, FETCH.policy, _position_model(), 1, 50, seeds, task="FetchReach-v4")
    for b, (r, s) in enumerate(zip(refs, seeds)):
        o = r.reset(seed=s)[0]
        for t in range(50):
            o = r.step(FETCH.env_action(FETCH.policy.predict(o).astype(np.float32)))[0]
            assert np.array_equal(rec.simulator[b, t + 1], o["achieved_goal"])
            assert np.array_equal(rec.observed[b, t + 1], o["achieved_goal"])
    assert rec.real.all()


def test_an_imagined_step_leaves_mujoco_untouched():
    env = FETCH.make()
    o = env.reset(seed=5)[0]
    stepper = BatchStepper([env], [_position_model()], sync_interval=5, layout=FETCH.layout)
    stepper.start(o["observation"][None])
    goal = o["desired_goal"][None]
    imagined = 0
    for _ in range(20):
        before = fetch.read_state(env)
        real, _ = stepper.step(_act(FETCH.policy, stepper.pv, goal))
        after = fetch.read_state(env)
        if not real[0]:
            imagined += 1
            assert after["time"] == before["time"]
            for f in fetch.STATE_FIELDS:
                assert np.array_equal(after[f], before[f]), f
        else:
            assert after["time"] > before["time"]
    assert imagined == 16


class _Watched(fetch.FetchLayout):
    """FetchReach's layout, keeping what each teleport was asked and what MuJoCo holds right after it."""

    def __init__(self):
        super().__init__(10)
        self.seen = []

    def teleport(self, env, robot, data, positions, velocities=None):
        q_before = data.qpos.copy()
        placed = super().teleport(env, robot, data, positions, velocities)
        arm = fetch._arm(env.unwrapped)
        jacp = np.zeros((3, env.unwrapped.model.nv))
        mujoco.mj_jacSite(env.unwrapped.model, data, jacp, None, arm.site)
        self.seen.append(dict(placed, imagined=positions[:3].copy(), velocity=velocities.copy(),
                              site=data.site_xpos[arm.site].copy(), site_velocity=jacp @ data.qvel * env.unwrapped.dt,
                              q_before=q_before, q=data.qpos.copy(), written=arm.scratch.qpos[arm.qpos].copy(),
                              arm=arm.qpos, mocap=data.mocap_pos[arm.mocap].copy(),
                              body=data.xpos[arm.body].copy()))
        return placed


def test_teleport_places_what_the_model_imagined():
    layout = _Watched()
    envs = [FETCH.make() for _ in range(3)]
    starts = [e.reset(seed=20 + b)[0] for b, e in enumerate(envs)]
    stepper = BatchStepper(envs, [_position_model()], sync_interval=5, mode="teleport", layout=layout)
    stepper.start(np.stack([o["observation"] for o in starts]))
    goal = np.stack([o["desired_goal"] for o in starts])
    for _ in range(40):
        stepper.step(_act(FETCH.policy, stepper.pv, goal))
    assert len(layout.seen) == 3 * 7
    for s in layout.seen:
        assert np.linalg.norm(s["site"] - s["imagined"]) <= 1e-8  # the gripper site where the model imagined it
        assert s["arm_error_m"] <= 1e-8
        assert np.linalg.norm(s["site_velocity"] - s["velocity"]) <= 1e-6  # m per step, as Fetch observes it
        assert np.array_equal(s["q"][s["arm"]], s["written"])  # the joints exactly where written
        others = np.setdiff1d(np.arange(len(s["q"])), s["arm"])
        assert np.array_equal(s["q"][others], s["q_before"][others])  # the rest of the robot untouched
        assert np.array_equal(s["mocap"], s["body"])  # the weld's target on the gripper
    assert stepper.placement_error == [s["arm_error_m"] for s in layout.seen]


def test_a_written_state_continues_as_the_read_one_did():
    env = FETCH.make()
    o = env.reset(seed=7)[0]
    for _ in range(10):
        o = env.step(FETCH.controller(o))[0]
    state = FETCH.read_state(env)
    actions = [np.array([0.3, -0.8, 0.5, 0.0], np.float32)] * 5
    first = [env.step(a)[0]["observation"] for a in actions]
    FETCH.write_state(env, state)
    again = [env.step(a)[0]["observation"] for a in actions]
    assert all(np.array_equal(a, b) for a, b in zip(first, again))


def test_the_scripted_controller_reaches_the_goal():
    env = FETCH.make()
    success = []
    for seed in range(50):
        o = env.reset(seed=1000 + seed)[0]
        for _ in range(50):
            o = env.step(FETCH.controller(o))[0]
        success.append(bool(FETCH.success(o["achieved_goal"], o["desired_goal"])))
    assert np.mean(success) >= 0.95  # measured: 50 of 50


# --- FetchPush: the gripper and the object -----------------------------------------------------------------


class _PushModel:
    """A world model of FetchPush's 6 positions, duck-typed as the stepper calls one: the gripper moves by
    :data:`GAIN` per unit action, the object by a tenth of that (so an imagined object leaves the real one)."""

    inputs, markov = "position", False

    def delta(self, position, _velocity, action):
        a = np.asarray(action, np.float64)
        return np.concatenate([GAIN * a, 0.1 * GAIN * a], axis=1)


def _object(env) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The object's site position, its free joint's quaternion and velocity (6), as MuJoCo holds them."""
    u = env.unwrapped
    j = mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_JOINT, fetch.OBJECT_JOINT)
    s = mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_SITE, fetch.OBJECT_SITE)
    q, v = u.model.jnt_qposadr[j], u.model.jnt_dofadr[j]
    return u.data.site_xpos[s].copy(), u.data.qpos[q + 3:q + 7].copy(), u.data.qvel[v:v + 6].copy()


def test_fetch_push_layout_is_the_gripper_and_the_object():
    env = PUSH.make()
    o = env.reset(seed=2)[0]["observation"]
    layout = PUSH.layout
    assert (layout.width, PUSH.position_count, PUSH.action_width, PUSH.threshold) == (25, 6, 4, 0.05)
    u = env.unwrapped
    site = u.data.site_xpos[mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_SITE, fetch.GRIP_SITE)]
    assert np.array_equal(o[layout.positions], np.concatenate([site, _object(env)[0]]))
    assert list(layout.velocities) == [20, 21, 22, 14, 15, 16]
    assert PUSH.can_teleport and FETCH.can_teleport and tasks.task("PandaReach-v3").can_teleport
    with pytest.raises(ValueError, match=r"^width: a Fetch observation has 10 \(FetchReach\) or 25 \(FetchPush\) values, got 7$"):
        fetch.FetchLayout(7)


def test_fetch_push_batched_loop_at_n_1_equals_stepping_the_environment():
    seeds = [4, 13]
    envs = [PUSH.make() for _ in seeds]
    refs = [PUSH.make() for _ in seeds]
    starts = [e.reset(seed=s)[0] for e, s in zip(envs, seeds)]
    obs = [r.reset(seed=s)[0] for r, s in zip(refs, seeds)]
    stepper = BatchStepper(envs, layout=PUSH.layout)  # no world model: every step real
    stepper.start(np.stack([o["observation"] for o in starts]))
    goal = np.stack([o["desired_goal"] for o in starts])
    first = [_object(r)[0] for r in refs]
    for _ in range(50):
        action = _act(PUSH.policy, stepper.pv, goal)
        stepper.step(action)
        obs = [r.step(PUSH.env_action(a))[0] for r, a in zip(refs, action)]
        for b, (e, r) in enumerate(zip(envs, refs)):
            assert np.array_equal(stepper.sim_pv[b], obs[b]["observation"])  # bit for bit
            for f in fetch.STATE_FIELDS:
                assert np.array_equal(getattr(e.unwrapped.data, f), getattr(r.unwrapped.data, f)), f
            assert e.unwrapped.data.time == r.unwrapped.data.time
    for b, r in enumerate(refs):  # the pushes happened: the object moved, to the goal
        assert np.linalg.norm(_object(r)[0] - first[b]) > 0.05
        assert PUSH.success(obs[b]["achieved_goal"], obs[b]["desired_goal"])
        assert np.array_equal(stepper.state[b], obs[b]["observation"][:6])


def test_fetch_push_imagined_step_leaves_mujoco_untouched():
    env = PUSH.make()
    o = env.reset(seed=6)[0]
    stepper = BatchStepper([env], [_PushModel()], sync_interval=5, layout=PUSH.layout)
    stepper.start(o["observation"][None])
    goal = o["desired_goal"][None]
    imagined = 0
    for _ in range(30):
        before = fetch.read_state(env)
        real, _ = stepper.step(_act(PUSH.policy, stepper.pv, goal))
        after = fetch.read_state(env)
        if not real[0]:
            imagined += 1
            assert after["time"] == before["time"]
            for f in fetch.STATE_FIELDS:
                assert np.array_equal(after[f], before[f]), f
        else:
            assert after["time"] > before["time"]
    assert imagined == 24


class _WatchedPush(fetch.FetchLayout):
    """FetchPush's layout, keeping what each teleport was asked and what MuJoCo holds right after it."""

    def __init__(self):
        super().__init__(fetch.PUSH_WIDTH)
        self.seen = []

    def teleport(self, env, robot, data, positions, velocities=None):
        quat_before = _object(env)[1]
        placed = super().teleport(env, robot, data, positions, velocities)
        arm = fetch._arm(env.unwrapped)
        obj, quat, qvel = _object(env)
        self.seen.append(dict(placed, imagined=positions[:6].copy(), site=data.site_xpos[arm.site].copy(), object=obj,
                              quat=quat, quat_before=quat_before, object_qvel=qvel,
                              mocap=data.mocap_pos[arm.mocap].copy(), body=data.xpos[arm.body].copy()))
        return placed


def test_fetch_push_teleport_places_the_gripper_and_the_object():
    layout = _WatchedPush()
    envs = [PUSH.make() for _ in range(3)]
    starts = [e.reset(seed=30 + b)[0] for b, e in enumerate(envs)]
    stepper = BatchStepper(envs, [_PushModel()], sync_interval=5, mode="teleport", layout=layout)
    stepper.start(np.stack([o["observation"] for o in starts]))
    goal = np.stack([o["desired_goal"] for o in starts])
    for _ in range(40):
        stepper.step(_act(PUSH.policy, stepper.pv, goal))
    assert len(layout.seen) == 3 * 7
    for s in layout.seen:
        assert np.array_equal(s["object"], s["imagined"][3:])  # the object exactly where the model imagined it
        assert np.array_equal(s["quat"], s["quat_before"])  # its orientation kept
        assert not s["object_qvel"].any()  # at rest
        off = np.linalg.norm(s["site"] - s["imagined"][:3])
        assert off == s["arm_error_m"]  # what the placement records is what MuJoCo holds
        if s["iterations"] < fetch.PLACEMENT_ITERATIONS:  # the arm reaches it: the gripper site within 1e-8 m
            assert off <= 1e-8
        else:  # beyond the arm's reach with the gripper's orientation kept: the closest point found
            assert off <= 5e-3
        assert np.array_equal(s["mocap"], s["body"])  # the weld's target on the gripper
    beyond = [s["arm_error_m"] for s in layout.seen if s["iterations"] == fetch.PLACEMENT_ITERATIONS]
    assert len(beyond) == 1 and 2e-3 < beyond[0] < 3e-3  # measured: one of 21, 2.5 mm (member 1, step 10)
    assert sum(s["object_moved_m"] > 0 for s in layout.seen) >= 15  # the imagined object was not where MuJoCo had it
    assert stepper.placement_error == [s["arm_error_m"] for s in layout.seen]


def test_the_fetch_push_scripted_controller_pushes_the_object_to_the_goal():
    env = PUSH.make()
    success = []
    for seed in range(50):
        o = env.reset(seed=1000 + seed)[0]
        for _ in range(50):
            a = PUSH.controller(o)
            assert np.array_equal(a, PUSH.env_action(PUSH.policy.predict(o).astype(np.float32)))
            o, _, _, _, info = env.step(a)
        success.append(bool(PUSH.success(o["achieved_goal"], o["desired_goal"])))
        assert success[-1] == bool(info["is_success"])  # the task's own criterion
    assert np.mean(success) >= 0.95  # measured: 50 of 50 (and 300 of 300 on seeds 0-299)


# --- fast_rollout's task= and environment checks: one line, before any work ----------------------------------


class _Counted(gym.Wrapper):
    """An environment that counts its resets and steps (none may happen before a refusal)."""

    def __init__(self, env):
        super().__init__(env)
        self.calls = 0

    def reset(self, **kwargs):
        self.calls += 1
        return self.env.reset(**kwargs)

    def step(self, action):
        self.calls += 1
        return self.env.step(action)


def _refused(envs, message, **kwargs):
    with pytest.raises(ValueError, match=message) as info:
        fast_rollout(envs, FETCH.policy, _position_model(), 5, 10, list(range(len(envs))), **kwargs)
    assert "\n" not in str(info.value)
    assert all(e.calls == 0 for e in envs)


def test_fetch_environments_without_task_are_refused():
    _refused([_Counted(FETCH.make())], r"^task: None takes panda-gym PandaReach environments \(hr.make_env\); environment 0 "
             r"is FetchReach-v4: give task= one of PandaReach-v3, PandaPush-v3, PandaReachJoints-v3, FetchReach-v4, FetchPush-v4$")
    _refused([_Counted(PUSH.make())], r"^task: None .* environment 0 is FetchPush-v4: give task= one of")


def test_fetch_push_through_fast_rollout_records_the_gripper_and_the_object_mujoco_had():
    """fast_rollout takes FetchPush: at N = 1 its record holds, step by step, the gripper site and the object as
    MuJoCo had them, and its summaries judge the object against the goal as the task's own is_success; at N = 5 the
    simulator's positions stand still between real steps (imagined steps leave MuJoCo alone)."""
    seeds = [4, 13]
    envs, refs = [PUSH.make() for _ in seeds], [PUSH.make() for _ in seeds]
    rec = fast_rollout(envs, PUSH.policy, _PushModel(), 1, 50, seeds,
                       task="FetchPush-v4")
    assert rec.observed.shape == (2, 51, 6) and rec.goal_of == (3, 6)
    for b, (r, s) in enumerate(zip(refs, seeds)):
        o = r.reset(seed=s)[0]
        for t in range(50):
            o, _, _, _, info = r.step(PUSH.env_action(rec.actions[b, t].astype(np.float32)))
            assert np.array_equal(rec.simulator[b, t + 1], o["observation"][:6])
        assert rec.member(b).summary()["final_state_success"] == bool(info["is_success"])
        assert np.array_equal(rec.member(b).observed[-1], o["achieved_goal"])
    five = fast_rollout(envs, PUSH.policy, _PushModel(), 5, 20, seeds,
                        task="FetchPush-v4")
    for t in range(20):
        if t % 5:
            assert np.array_equal(five.simulator[:, t + 1], five.simulator[:, t])
    assert not np.array_equal(five.observed[:, 4], five.simulator[:, 4])  # the model moved what the controller saw


def test_environments_of_another_task_are_refused():
    _refused([_Counted(PUSH.make())], r"^envs: task FetchReach-v4 observes 10 values; environment 0 \(FetchPush-v4\) "
             r"observes \(25,\)$", task="FetchReach-v4")


class _NoTeleport(fetch.FetchLayout):
    teleport = None


def test_teleport_sync_with_a_task_that_cannot_teleport_is_refused():
    frozen = dataclasses.replace(FETCH, name="FetchReach-frozen", layout=_NoTeleport(10))
    assert not frozen.can_teleport
    _refused([_Counted(FETCH.make())], r"^task: FetchReach-frozen cannot teleport \(its layout has no teleport\), so mode "
             r"'teleport' is refused; use mode='reset'$", task=frozen, mode="teleport")
    rec = fast_rollout([FETCH.make()], FETCH.policy, _position_model(), 5, 10, [0], task=frozen)  # reset sync runs
    assert rec.real.sum() == 2


def test_an_environment_that_is_not_goal_conditioned_is_refused():
    for task in (None, "FetchReach-v4"):
        _refused([_Counted(gym.make("CartPole-v1"))], r"^envs: hybrid rollout needs goal-conditioned environments \(an "
                 r"observation dictionary of observation, achieved_goal, desired_goal\); environment 0 \(CartPole-v1\) "
                 r"observes a Box$", task=task)
    _refused([_Counted(FETCH.make()), _Counted(gym.make("CartPole-v1"))], r"^envs: .*; environment 1 \(CartPole-v1\)",
             task="FetchReach-v4")


@pytest.fixture(scope="module")
def fetch_sac():
    """An SB3 SAC of our own on FetchReach (HER replay, as the RL Zoo trains it), briefly trained: 4 actions, the 4th
    a gripper FetchReach holds shut."""
    from stable_baselines3 import SAC, HerReplayBuffer

    model = SAC("MultiInputPolicy", FETCH.make(), seed=0, device="cpu", learning_starts=100, batch_size=64,
                replay_buffer_class=HerReplayBuffer, policy_kwargs={"net_arch": [32, 32]})
    model.learn(300)
    return model


def test_an_sb3_policy_of_our_own_at_n_1_is_plain_gymnasium_stepping_on_both_loops(fetch_sac):
    """The SAC's N = 1 rollouts through hr.fast_rollout and hr.hybrid_rollout are gymnasium's own episode with
    model.predict's 4 actions (the gripper's included), read back from MuJoCo: the same gripper positions at every
    step and the same joint state at the end."""
    from hr import hybrid_rollout

    seeds = [4, 9]
    envs = [FETCH.make(50) for _ in seeds]
    rec = fast_rollout(envs, fetch_sac, _position_model(), 1, 50, seeds, task="FetchReach-v4")
    ref_env = FETCH.make(50)
    for b, s in enumerate(seeds):
        o = ref_env.reset(seed=s)[0]
        path = [o["achieved_goal"]]
        for _ in range(50):
            action = fetch_sac.predict(o, deterministic=True)[0]
            assert action.shape == (4,)
            o = ref_env.step(action)[0]
            path.append(o["achieved_goal"])
        np.testing.assert_array_equal(rec.simulator[b], np.array(path))
        np.testing.assert_array_equal(rec.observed[b], np.array(path))
        np.testing.assert_array_equal(envs[b].unwrapped.data.qpos, ref_env.unwrapped.data.qpos)
        paper = hybrid_rollout(FETCH.make(50), fetch_sac, _position_model(), 1, 50, s, task="FetchReach-v4")
        np.testing.assert_array_equal(paper.simulator, np.array(path))
    assert np.linalg.norm(path[-1] - path[0]) > 0.01  # the arm moves: not vacuous


def test_an_sb3_policys_imagined_steps_follow_the_model_and_leave_mujoco_untouched(fetch_sac):
    """At N = 5 the SAC acts on the imagined gripper position, the model moves it, and MuJoCo stays where its last
    real step left it; the batched loop and the reference loop agree on the imagined path."""
    from hr import hybrid_rollout

    env = FETCH.make(20)
    rec = fast_rollout([env], fetch_sac, _position_model(), 5, 20, [6], task="FetchReach-v4")
    assert rec.real_mask[0].tolist() == [t % 5 == 0 for t in range(20)]
    last_real = fetch.read_state(env)
    np.testing.assert_array_equal(rec.simulator[0, -1], rec.simulator[0, 16])  # steps 16-19 imagined
    np.testing.assert_allclose(rec.observed[0, 17:] - rec.observed[0, 16:-1], GAIN * rec.actions[0, 16:], atol=1e-6)
    np.testing.assert_array_equal(env.unwrapped.data.site_xpos[fetch._arm(env.unwrapped).site], rec.simulator[0, -1])
    assert last_real["time"] == pytest.approx(env.unwrapped.data.time)
    paper = hybrid_rollout(FETCH.make(20), fetch_sac, _position_model(), 5, 20, 6, task="FetchReach-v4")
    np.testing.assert_allclose(paper.observed, rec.observed[0], atol=1e-5)
    assert np.abs(rec.observed[0, -1] - rec.simulator[0, -1]).max() > 1e-4  # imagined and simulated differ


def test_an_sb3_policy_with_actions_the_task_does_not_take_is_refused(fetch_sac):
    from stable_baselines3 import SAC

    from hr import hybrid_rollout
    from hr.envs import make_env

    with pytest.raises(ValueError, match=r"^policy: needs 3 actions \(end-effector displacement\), the actor gives 4$"):
        fast_rollout([make_env(10)], fetch_sac, _position_model(), 1, 10, [0])  # no task: PandaReach's compiled policy
    with pytest.raises(ValueError, match=r"^policy: the actor gives 4 actions; PandaReach-v3 takes the end effector's 3$"):
        hybrid_rollout(make_env(10), fetch_sac, _position_model(), 1, 10, 0)
    assert tasks.task("FetchReach-v4").blocked_gripper and not tasks.task("PandaReach-v3").blocked_gripper
    wide = SAC("MultiInputPolicy", FETCH.make(), seed=0, device="cpu")
    wide.action_space = gym.spaces.Box(-1.0, 1.0, (5,))
    with pytest.raises(ValueError, match=r"^policy: the actor gives 5 actions; FetchReach-v4 takes the end effector's 3 "
                                         r"\(or its environment's 4 with the gripper blocked\)$"):
        hybrid_rollout(FETCH.make(10), wide, _position_model(), 1, 10, 0, task="FetchReach-v4")


def test_sac_with_her_trains_and_checkpoints_on_fetch_reach():
    """hr.controllers.train on a MuJoCo task: SAC with hindsight relabelling (the RL Zoo's FetchReach recipe, a tiny
    budget), trained on FetchReach's environment and evaluated on its pure simulator at every checkpoint."""
    from stable_baselines3 import HerReplayBuffer

    from hr.controllers import train
    from hr.controllers.training import sb3_kwargs

    hyper = {"learning_rate": 1e-3, "gamma": 0.95, "batch_size": 64, "learning_starts": 100, "buffer_size": 5000,
             "her": {"n_sampled_goal": 4, "goal_selection_strategy": "future"}, "net_arch": [32, 32], "n_critics": 1}
    out = train("sac", hyper, 400, 0, eval_freq=200, eval_episodes=3, eval_seed=20_000, task="FetchReach-v4")
    assert isinstance(out.model.replay_buffer, HerReplayBuffer) and out.model.action_space.shape == (4,)
    assert out.model.observation_space["observation"].shape == (10,)  # FetchReach's, not PandaReach's 6
    assert list(out.checkpoints.timesteps) == [200, 400] and (out.checkpoints.episodes == 3).all()
    # the kept checkpoint's episodes, replayed on MuJoCo with the policy train returns: the same numbers
    from hr.controllers.evaluation import run_episodes, summarize

    kept = out.checkpoints[out.checkpoints.kept].iloc[-1]
    again = summarize(run_episodes(out.model, "deterministic", 3, 20_000, 50, FETCH.make(50)))
    assert again["final_distance_mean"] == pytest.approx(kept.final_distance_mean, rel=1e-9)
    assert again["success_rate"] == kept.success_rate
    assert sb3_kwargs("sac", {"net_arch": [8], "gamma": 0.9}) == {"gamma": 0.9, "policy_kwargs": {"net_arch": [8]}}
    with pytest.raises(ValueError, match=r"^her: hindsight relabelling needs an off-policy learner \(sac\), got 'ppo'$"):
        sb3_kwargs("ppo", {"her": {}})
    with pytest.raises(ValueError, match=r"^her: unknown setting\(s\) k; allowed: n_sampled_goal, goal_selection_strategy$"):
        sb3_kwargs("sac", {"her": {"k": 4}})
    with pytest.raises(ValueError, match=r"^task: FetchReach-v4 trains in one environment on the simulator alone"):
        train("sac", hyper, 10, 0, n_envs=2, task="FetchReach-v4")
