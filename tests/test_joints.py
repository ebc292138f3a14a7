"""PandaReach under joint control (hr.joints, PandaReachJoints-v3: 7 actions, 10 positions) on the one batched stepper,
the reference loop and the world-model family, read back from PyBullet's own state."""

import numpy as np
import pytest

from hr import datasets, joints, tasks
from hr import world_model as wm
from hr.engine import CompiledWorldModel
from hr.rollout import hybrid_rollout
from hr.stepper import BatchStepper
from hr.sync import fast_rollout

JOINTS = tasks.task("PandaReachJoints-v3")


@pytest.fixture(scope="module")
def model():
    """A small world model of the joint task, fit on a few scripted episodes."""
    df = datasets.collect(JOINTS.policy.predict, 4, 20, 0, stop_on_success=False, task=JOINTS)
    m, _ = wm.fit(df, hidden=(16, 16), epochs=2, seed=0, validation_fraction=None, normalize_outputs=True, task=JOINTS)
    return m


def _pybullet(env):
    """What PyBullet holds, read from it: the 7 arm joints' angles and velocities, the end effector's link position
    (as PyBullet keeps it: asking for forward kinematics here would rewrite what the next observation reads)."""
    u = env.unwrapped
    pc, body = u.sim.physics_client, u.sim._bodies_idx[u.robot.body_name]
    states = np.array([pc.getJointState(body, j)[:2] for j in range(7)])
    ee = np.array(pc.getLinkState(body, u.robot.ee_link)[0])
    return states[:, 0], states[:, 1], ee


def _act(pv, bias):
    return np.clip(JOINTS.policy.mean(pv, bias), -1.0, 1.0).astype(np.float32)


def test_the_task_is_seven_actions_and_ten_positions_and_its_observation_holds_pybullets_joints():
    assert (JOINTS.actions, JOINTS.action_width, JOINTS.position_count, JOINTS.goal_of) == (7, 7, 10, (0, 3))
    assert JOINTS.can_teleport and JOINTS.simulator == "pybullet"
    env = JOINTS.make(20)
    assert env.action_space.shape == (7,) and env.observation_space["observation"].shape == (20,)
    obs = env.reset(seed=3)[0]
    for _ in range(5):
        obs = env.step(JOINTS.controller(obs))[0]
    q, v, ee = _pybullet(env)
    o = obs["observation"]
    assert o.dtype == np.float32
    assert np.array_equal(o[6:13], q.astype(np.float32)) and np.array_equal(o[13:20], v.astype(np.float32))
    assert np.array_equal(o[:3], ee.astype(np.float32)) and np.array_equal(obs["achieved_goal"], o[:3])
    assert np.abs(v).max() > 0  # the arm moves: velocities read, not zeros


def test_the_batched_loop_at_n_1_equals_stepping_the_environment():
    seeds = [3, 11]
    envs = [JOINTS.make(30) for _ in seeds]
    refs = [JOINTS.make(30) for _ in seeds]
    starts = [e.reset(seed=s)[0] for e, s in zip(envs, seeds)]
    stepper = BatchStepper(envs, layout=JOINTS.layout)  # no world model: every step real
    stepper.start(np.stack([o["observation"] for o in starts]))
    goal = np.stack([o["desired_goal"] for o in starts])
    bias = JOINTS.policy.goal_bias(goal)
    obs = [r.reset(seed=s)[0] for r, s in zip(refs, seeds)]
    for _ in range(30):
        action = _act(stepper.pv, bias)
        assert np.array_equal(action, np.stack([JOINTS.controller(o) for o in obs]))  # the scripted controller's
        stepper.step(action)
        obs = [r.step(a)[0] for r, a in zip(refs, action)]
        for b, (e, r) in enumerate(zip(envs, refs)):
            assert np.array_equal(stepper.sim_pv[b], obs[b]["observation"])  # bit for bit
            for mine, theirs in zip(_pybullet(e), _pybullet(r)):
                assert np.array_equal(mine, theirs)


def test_fast_rollout_at_n_1_is_the_environments_episode_and_the_reference_loop_is_the_fast_one(model):
    compiled = CompiledWorldModel(model)
    env, ref = JOINTS.make(25), JOINTS.make(25)
    rec = fast_rollout([env], JOINTS.policy, compiled, 1, 25, [8], task=JOINTS)
    assert rec.actions.shape == (1, 25, 7) and rec.observed.shape == (1, 26, 10)
    obs = ref.reset(seed=8)[0]
    rows = [obs["observation"]]
    for _ in range(25):
        obs = ref.step(JOINTS.controller(obs))[0]
        rows.append(obs["observation"])
    assert np.array_equal(rec.simulator[0], np.array(rows)[:, list(joints.POSITIONS)].astype(np.float64))
    for mine, theirs in zip(_pybullet(env), _pybullet(ref)):
        assert np.array_equal(mine, theirs)
    for n in (1, 5, 25):  # the readable reference loop, bit for bit, on the same compiled model
        fast = fast_rollout([env], JOINTS.policy, compiled, n, 25, [8], task=JOINTS).member(0)
        slow = hybrid_rollout(ref, JOINTS.policy, compiled, n, 25, 8, task=JOINTS)
        assert np.array_equal(fast.observed, slow.observed) and np.array_equal(fast.actions, slow.actions), n
        assert np.array_equal(fast.simulator, slow.simulator) and np.array_equal(fast.real, slow.real), n
        assert fast.summary() == slow.summary()


def test_an_imagined_step_moves_the_state_by_the_model_and_leaves_pybullet_untouched(model):
    compiled = CompiledWorldModel(model)
    env = JOINTS.make(20)
    o = env.reset(seed=5)[0]
    stepper = BatchStepper([env], [compiled], sync_interval=5, layout=JOINTS.layout)
    stepper.start(o["observation"][None])
    bias = JOINTS.policy.goal_bias(o["desired_goal"][None])
    imagined = 0
    for _ in range(20):
        before, state = _pybullet(env), stepper.state.copy()
        pv = stepper.pv.copy()
        action = _act(stepper.pv, bias)
        real, _ = stepper.step(action)
        after = _pybullet(env)
        if not real[0]:
            imagined += 1
            for a, b in zip(before, after):
                assert np.array_equal(a, b)
            delta = compiled.delta(pv[:, list(joints.POSITIONS)], pv[:, list(joints.VELOCITIES)], action)
            assert np.array_equal(stepper.state, state + delta)  # the end effector and the joints, from the model
        else:
            assert not np.array_equal(before[0], after[0])  # a real step moves the arm
    assert imagined == 16


class _Watched(joints.JointLayout):
    """The joint layout, keeping what each teleport was asked and what PyBullet holds right after it."""

    def __init__(self):
        self.seen = []

    def teleport(self, env, robot, sim, positions, velocities=None):
        placed = super().teleport(env, robot, sim, positions, velocities)
        q, v, ee = _pybullet(env)
        self.seen.append(dict(placed, imagined=np.array(positions, np.float64), velocity=np.array(velocities, np.float64),
                              q=q, v=v, ee=ee))
        return placed


def test_teleport_writes_the_imagined_joints_and_their_velocities_exactly(model):
    layout = _Watched()
    envs = [JOINTS.make(30) for _ in range(2)]
    starts = [e.reset(seed=20 + b)[0] for b, e in enumerate(envs)]
    model = CompiledWorldModel(model)
    assert model.markov is False  # the velocities written are then the last real ones (as MuJoCo's teleport writes them)
    stepper = BatchStepper(envs, [model], sync_interval=5, mode="teleport", layout=layout)
    stepper.start(np.stack([o["observation"] for o in starts]))
    bias = JOINTS.policy.goal_bias(np.stack([o["desired_goal"] for o in starts]))
    for _ in range(30):
        stepper.step(_act(stepper.pv, bias))
    assert len(layout.seen) == 2 * 5
    for s in layout.seen:
        assert np.array_equal(s["q"], s["imagined"][3:])  # the joints exactly where the model imagined them
        assert np.array_equal(s["v"], s["velocity"][3:])
        assert abs(s["arm_error_m"] - np.linalg.norm(s["ee"] - s["imagined"][:3])) < 1e-9  # the end effector's distance
    assert stepper.placement_error == [s["arm_error_m"] for s in layout.seen]
    assert max(stepper.placement_error) > 0  # the model's end effector and its joints disagree a little


def test_a_joint_world_model_reads_seven_actions_and_keeps_them_when_saved(model, tmp_path):
    assert (model.width, model.actions, model.net[0].in_features) == (10, 7, 17)
    wm.save(model, tmp_path / "m.pt")
    back = wm.load(tmp_path / "m.pt")
    assert back.actions == 7
    state, action = np.zeros((4, 10), np.float32) + 0.3, np.full((4, 7), 0.5, np.float32)
    assert np.array_equal(back.predict_delta(state, action), model.predict_delta(state, action))
    compiled = CompiledWorldModel(back)
    assert np.abs(compiled.predict_delta(state, action) - model.predict_delta(state, action)).max() < 1e-6
    with pytest.raises(ValueError, match=r"^state, action: need matching \(\.\.\., 10\) arrays \(positions\) and "
                                         r"\(\.\.\., 7\) \(action\), got \(4, 10\) and \(4, 3\)$"):
        model.predict_delta(state, action[:, :3])
    with pytest.raises(ValueError, match=r"^state, action: need matching \(10,\) or \(B, 10\) and \(7,\) or \(B, 7\)"):
        compiled.predict_delta(state, action[:, :3])
    cols = datasets.columns(JOINTS)
    assert cols.state == ["x", "y", "z", "q1", "q2", "q3", "q4", "q5", "q6", "q7"] and cols.action[-1] == "a_q7"


def test_the_scripted_controller_reaches_the_goal_at_full_speed_and_less_often_slowed():
    env = JOINTS.make(50)
    slow = JOINTS.policy.slowed(0.05)
    reached, slowly = [], []
    for seed in range(10):
        for act, out in ((JOINTS.controller, reached), (slow.predict, slowly)):
            obs = env.reset(seed=seed)[0]
            for _ in range(50):
                obs, _, _, _, info = env.step(act(obs))
            out.append(info["is_success"])
    assert np.mean(reached) >= 0.9 and np.mean(slowly) < np.mean(reached)


def test_the_training_environment_and_a_wrong_action_width_are_refused_with_one_line():
    from hr.hybrid_env import HybridVecEnv

    with pytest.raises(ValueError, match=r"^task: the training environment takes a reach task of the end effector "
                                         r"alone .*; PandaReachJoints-v3 has 10 positions and 7 action values$"):
        HybridVecEnv(1, task=JOINTS)
    with pytest.raises(ValueError, match=r"^policy: PandaReachJoints-v3 takes 7 action values, got 3$"):
        hybrid_rollout(JOINTS.make(5), lambda obs: np.zeros(3, np.float32), None, 1, 5, 0, task=JOINTS)
    with pytest.raises(ValueError, match=r"^policy: PandaReachJoints-v3 takes 7 action values, got 3$"):
        datasets.collect(lambda obs: np.zeros(3), 1, 5, 0, stop_on_success=False, task=JOINTS)
    with pytest.raises(ValueError, match=r"^task: needs a reach task .*PandaPush-v3's goal is positions 3-5"):
        tasks.task("PandaPush-v3").check_reach()
    with pytest.raises(ValueError, match=r"^task: None takes PandaReach environments \(hr.make_env: 6 observation values\); "
                                         r"environment 0 \(PandaReachJoints-v3\) observes \(20,\): give task= one of"):
        fast_rollout([JOINTS.make(5)], JOINTS.policy, None, 1, 5, [0])
