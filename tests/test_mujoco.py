"""The MuJoCo adapter (gymnasium-robotics FetchReach-v4) on the one batched stepper, read from MuJoCo's own state."""

import mujoco
import numpy as np
import pytest

from hr import fetch, tasks
from hr.engine import CompiledWorldModel
from hr.stepper import BatchStepper
from hr.sync import fast_rollout

FETCH = tasks.task("FetchReach-v4")
GAIN = 0.029  # m per unit action: FetchReach's mean displacement (least squares on noisy scripted episodes)


def _position_model():
    return CompiledWorldModel(lambda x: GAIN * x[:, 3:6], inputs="position")


def _act(policy, pv, goal):
    return np.clip(policy.mean(pv, policy.goal_bias(goal)), -1.0, 1.0).astype(np.float32)


def test_an_unknown_task_is_refused_with_one_line():
    with pytest.raises(ValueError, match=r"^task: unknown 'FetchTeleport-v9'; allowed: PandaReach-v3, FetchReach-v4$"):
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
