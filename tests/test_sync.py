"""Drift-aware synchronization (hr.sync): schedules, sync modes, ensembles."""

import numpy as np
import pytest

from conftest import random_world_model, scaled_model
from hr import engine, sync
from hr.envs import make_env


@pytest.fixture(scope="module")
def parts():
    model = scaled_model("ppo", 30.0, 1.0)
    policy = engine.CompiledPolicy.from_sb3(model, "ppo")
    ensemble = [engine.CompiledWorldModel(random_world_model(seed=s)) for s in range(3)]
    return policy, ensemble


def envs(n, horizon=30):
    return [make_env(horizon) for _ in range(n)]


@pytest.mark.parametrize("n", [1, 3, 30])
def test_fixed_schedule_is_the_fast_engine(parts, n):
    policy, ensemble = parts
    e = envs(2)
    ours = sync.fast_rollout(e, policy, ensemble[:1], n, 30, [4, 5])
    ref = sync.fast_rollout(e, policy, ensemble[0], n, 30, [4, 5])
    np.testing.assert_array_equal(ours.observed, ref.observed)
    np.testing.assert_array_equal(ours.real_mask, np.broadcast_to(ref.real, (2, 30)))


def test_tau_zero_is_n1_and_tau_infinite_is_fixed_n_max(parts):
    policy, ensemble = parts
    e = envs(2)
    zero = sync.fast_rollout(e, policy, ensemble, 10, 30, [1, 2], tau=0.0)
    n1 = sync.fast_rollout(e, policy, ensemble, 1, 30, [1, 2])
    assert zero.real_mask.all()
    np.testing.assert_array_equal(zero.observed, n1.observed)
    inf = sync.fast_rollout(e, policy, ensemble, 10, 30, [1, 2], tau=float("inf"))
    fixed = sync.fast_rollout(e, policy, ensemble, 10, 30, [1, 2])
    np.testing.assert_array_equal(inf.observed, fixed.observed)
    np.testing.assert_array_equal(inf.real_mask[0], np.arange(30) % 10 == 0)


def test_adaptive_sync_steps_the_simulator_when_disagreement_accumulates(parts):
    policy, ensemble = parts
    rec = sync.fast_rollout(envs(2), policy, ensemble, 30, 30, [1, 2], tau=0.1)
    assert 1 < rec.real_mask.sum(axis=1).min() and rec.real_mask.sum(axis=1).max() < 30
    for b in range(2):  # between two real steps, the accumulated disagreement stayed within tau
        acc = 0.0
        for t in range(1, 30):
            if rec.real_mask[b, t]:
                assert acc + rec.disagreement[b, t] > 0.1
                acc = 0.0
            else:
                acc += rec.disagreement[b, t]
                assert acc <= 0.1


def test_identical_members_disagree_by_zero(parts):
    policy, ensemble = parts
    rec = sync.fast_rollout(envs(2), policy, [ensemble[0]] * 4, 30, 30, [1, 2], tau=0.0)
    assert np.all(rec.disagreement == 0)
    assert rec.real_mask[:, 1:].sum() == 0  # nothing accumulates, so only N_max would sync


def gentle_world_model():
    """Small predicted moves, so every imagined position stays within the arm's reach."""
    import torch

    model = random_world_model(seed=9)
    with torch.no_grad():
        model.net[-1].weight.mul_(0.05)
        model.net[-1].bias.mul_(0.05)
    return engine.CompiledWorldModel(model)


def test_teleport_places_the_end_effector_within_the_ik_tolerance(parts):
    policy, _ = parts
    rec = sync.fast_rollout(envs(2), policy, [gentle_world_model()], 5, 30, [1, 2], mode="teleport")
    assert len(rec.placement_error) == 2 * 5  # a teleport at every real step after an imagined one
    assert max(rec.placement_error) < 2e-3  # tuned IK lands within 2 mm (section 5 reports the measured errors)
    env = make_env(10)
    env.reset(seed=0)
    robot, sim = env.unwrapped.robot, env.unwrapped.sim
    target = robot.get_ee_position() + np.array([0.05, -0.04, 0.03])
    tuned = sync.place(robot, sim, target)
    env.reset(seed=0)
    default = sync.place(robot, sim, target, iterations=20, threshold=1e-4)
    assert tuned < 1e-3 and tuned <= default


def test_markov_model_gets_the_finite_difference_velocity(parts):
    policy, _ = parts
    markov = engine.CompiledWorldModel(random_world_model("position_velocity"))
    e = envs(1)
    rec = sync.fast_rollout(e, policy, [markov], 30, 30, [3])
    dt = e[0].unwrapped.sim.dt
    assert dt == pytest.approx(0.04)
    assert np.abs(np.diff(rec.observed[0, 1:], axis=0)).max() > 0  # it moves on imagined steps


@pytest.mark.parametrize("kwargs, message", [({"tau": -1.0}, "tau: must be a number >= 0"),
                                             ({"mode": "jump"}, "mode: unknown sync mode 'jump'"),
                                             ({"sync_interval": 0}, "sync_interval: must be an integer >= 1")])
def test_bad_sync_input_is_refused(parts, kwargs, message):
    policy, ensemble = parts
    args = {"sync_interval": 5, **kwargs}
    with pytest.raises(ValueError, match=message):
        sync.fast_rollout(envs(1), policy, ensemble, horizon=10, seeds=[0], **args)


def test_batched_drift_is_the_reference_drift():
    """sync.open_loop_drift is rollout.drift batched: the same trials (seed + i), the same numbers to float
    rounding (the compiled policy and model against SB3 predict and torch)."""
    from hr import rollout
    from hr.controllers.evaluation import policy_fn

    sb3 = scaled_model("ppo", 30.0, 1.0)
    model = random_world_model(seed=1)
    ref = rollout.drift(policy_fn(sb3, "ppo"), model, trials=3, horizon=20, seed=11)
    ours = sync.open_loop_drift(envs(3, 20), engine.CompiledPolicy.from_sb3(sb3), engine.CompiledWorldModel(model),
                                20, [11, 12, 13])
    assert ours.shape == ref.shape == (3, 20) and ref[:, -1].min() > 1e-3  # the model drifts: not vacuous
    np.testing.assert_allclose(ours, ref, rtol=1e-4, atol=1e-5)


def test_the_stepper_keeps_each_members_schedule_and_observes_the_simulator_after_a_real_step():
    from hr.stepper import BatchStepper

    envs = [make_env(50) for _ in range(3)]
    replayed = []
    stepper = BatchStepper(envs, [engine.CompiledWorldModel(random_world_model("position_velocity"))], 3,
                           on_real=lambda b, before, action, after: replayed.append((b, before, after)))
    obs = [e.reset(seed=40 + i)[0]["observation"] for i, e in enumerate(envs)]
    stepper.start(np.stack(obs))
    action = np.full((3, 3), 0.5, np.float32)
    masks = [stepper.step(action)[0].copy()]
    stepper.start(envs[2].reset(seed=99)[0]["observation"][None], [2])  # member 2 starts again, one step later
    for _ in range(6):
        masks.append(stepper.step(action)[0].copy())
    masks = np.array(masks)
    np.testing.assert_array_equal(masks[:, 0], [k % 3 == 0 for k in range(7)])  # its own step k mod N
    np.testing.assert_array_equal(masks[:, 1], masks[:, 0])
    np.testing.assert_array_equal(masks[1:, 2], [k % 3 == 0 for k in range(6)])  # counted from its new start
    assert stepper.simulator_steps == masks.sum() and stepper.imagined_steps == (~masks).sum()
    for b in (0, 1):  # the last step was real for members 0 and 1: they observe what PyBullet says now
        robot = envs[b].unwrapped.robot
        np.testing.assert_array_equal(stepper.pv[b], robot.get_obs().astype(np.float32))
        np.testing.assert_array_equal(stepper.sim_pv[b], stepper.pv[b])
    # member 2 imagined its last step: the Markov model's finite-difference velocity, the simulator untouched
    robot = envs[2].unwrapped.robot
    assert not np.allclose(stepper.pv[2, :3], robot.get_ee_position())
    np.testing.assert_array_equal(stepper.sim_pv[2], robot.get_obs().astype(np.float32))
    assert len(replayed) == masks.sum() and all(np.isfinite(a).all() for _, _, a in replayed)
    # the replay's 'before' of a member's real step is its previous real step's 'after'
    member0 = [(before, after) for b, before, after in replayed if b == 0]
    np.testing.assert_array_equal(member0[1][0], member0[0][1])
