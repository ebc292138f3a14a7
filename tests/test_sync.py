"""Drift-aware synchronization (hr.sync): schedules, sync modes, ensembles."""

import numpy as np
import pytest

from conftest import random_world_model, scaled_model
from hr import engine, rollout, sync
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
    """At every imagined step after the first, the Markov model is fed the velocity delta / dt of the delta it
    predicted one step before (float32, exactly as the stepper divides it), and the position it moved to."""
    policy, _ = parts
    markov = engine.CompiledWorldModel(random_world_model("position_velocity"))
    calls, outs = [], []

    def recording(x):
        calls.append(x.copy())
        outs.append(markov(x).copy())
        return outs[-1]

    e = envs(1)
    rec = sync.fast_rollout(e, policy, [engine.CompiledWorldModel(recording, inputs="position_velocity")], 30, 30, [3])
    dt = e[0].unwrapped.sim.dt
    assert dt == pytest.approx(0.04)
    assert len(calls) == 29 and not rec.real_mask[0, 1:].any()  # step 0 real, steps 1..29 imagined
    for k in range(1, len(calls)):
        np.testing.assert_array_equal(calls[k][:, 3:6], outs[k - 1] / dt, err_msg=f"velocity fed at call {k}")
        np.testing.assert_array_equal(calls[k][:, :3], rec.observed[0, k + 1:k + 2].astype(np.float32))
        # and the delta it moved by is the observed state's step: (s(t+1) - s(t)) / dt is that velocity
        np.testing.assert_allclose(calls[k][0, 3:6], np.diff(rec.observed[0, k:k + 2], axis=0)[0] / dt, rtol=1e-5)
    assert np.abs(np.diff([c[0, 3:6] for c in calls], axis=0)).max() > 1e-3  # the velocity changes: not vacuous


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


def test_the_stepper_gives_imagined_members_the_velocity_delta_over_dt():
    """BatchStepper's two imagined paths, read back from the stepper: every member imagining (the timed hot path)
    and some members real while the others imagine (members started apart). An imagined member's velocity is the
    Markov model's delta / dt exactly, its position the previous one plus that delta; a real member's the simulator's."""
    from hr.stepper import BatchStepper

    model = engine.CompiledWorldModel(random_world_model("position_velocity", seed=4))
    es = [make_env(20) for _ in range(2)]
    stepper = BatchStepper(es, [model], 3)
    stepper.start(np.stack([e.reset(seed=20 + i)[0]["observation"] for i, e in enumerate(es)]))
    action = np.array([[0.4, -0.3, 0.2], [-0.2, 0.5, -0.1]], np.float32)
    dt = stepper.dt
    assert stepper.step(action)[0].all()  # t = 0: real
    for _ in range(2):  # t = 1, 2: every member imagines
        before = stepper.pv.copy()
        delta = model.delta(before[:, :3], before[:, 3:], action).copy()
        real, _ = stepper.step(action)
        assert not real.any()
        np.testing.assert_array_equal(stepper.velocity, delta / dt)
        np.testing.assert_array_equal(stepper.position, (before[:, :3].astype(np.float64) + delta).astype(np.float32))
        assert np.abs(stepper.velocity - before[:, 3:]).max() > 1e-3  # it moved off the last velocity: not vacuous
    stepper.start(es[1].reset(seed=30)[0]["observation"][None], [1])  # member 1 starts again: the two run apart
    masks = [stepper.step(action)[0].copy() for _ in range(4)]  # ages (3, 0) to (6, 3): real, imagined x2, real
    np.testing.assert_array_equal(masks, [[True, True], [False, False], [False, False], [True, True]])
    stepper.start(es[0].reset(seed=31)[0]["observation"][None], [0])  # member 0 anew: real next, member 1 imagines
    before, state = stepper.pv.copy(), stepper.state.copy()
    delta = model.delta(before[1:, :3], before[1:, 3:], action[1:]).copy()
    real, _ = stepper.step(action)
    np.testing.assert_array_equal(real, [True, False])
    np.testing.assert_array_equal(stepper.velocity[1], (delta / dt)[0])
    np.testing.assert_array_equal(stepper.state[1], state[1] + delta[0])
    np.testing.assert_array_equal(stepper.position[1], stepper.state[1].astype(np.float32))
    assert np.abs(stepper.velocity[1] - before[1, 3:]).max() > 1e-3
    np.testing.assert_array_equal(stepper.pv[0], es[0].unwrapped.robot.get_obs().astype(np.float32))


def reference_loop(env, policy, models, n, horizon, seed, tau=None, mode="reset"):
    """One rollout, step by step, as the stepper's module docstring says it is (the readable loop for what
    :func:`hr.rollout.hybrid_rollout` does not do: the Markov model's velocity, the adaptive schedule, teleport).

    Step t is real when t mod N == 0 (fixed), or with ``tau`` when t == 0, N - 1 imagined steps have passed or the
    disagreement accumulated since the last real step would exceed tau; a real step first places the arm at the
    imagined position when teleporting after imagined steps, then steps the environment (``env.step``), whose
    observation becomes the current one; an imagined step adds the ensemble's mean delta and, for a Markov model,
    the controller and the model then see the velocity delta / dt (else the last real velocity)."""
    from hr.policies import as_callable
    from hr.records import HybridRecord

    act = as_callable(policy)
    obs, _ = env.reset(seed=seed)
    robot, sim = env.unwrapped.robot, env.unwrapped.sim
    goal = np.asarray(obs["desired_goal"], np.float64)
    last_real, state = obs, np.asarray(obs["observation"][:3], np.float64)
    since, accumulated = 0, 0.0
    real, rewards = np.zeros(horizon, bool), np.empty(horizon)
    observed, simulator, actions = np.empty((horizon + 1, 3)), np.empty((horizon + 1, 3)), np.empty((horizon, 3))
    observed[0] = simulator[0] = state
    for t in range(horizon):
        action = np.clip(act(obs), -1.0, 1.0)
        o = obs["observation"][None]
        preds = np.stack([m.predict_delta(o[:, :3], action[None], o[:, 3:6]) for m in models])  # (E, 1, 3)
        delta = preds.mean(axis=0)[0]
        spread = float(np.linalg.norm(preds.std(axis=0), axis=1)[0]) if len(models) > 1 else 0.0
        if tau is None:
            real[t] = t % n == 0
        else:
            real[t] = t == 0 or since >= n - 1 or accumulated + spread > tau
        if real[t]:
            if mode == "teleport" and since > 0:
                sync.place(robot, sim, state)
            obs, reward, *_ = env.step(action)
            last_real, state = obs, np.asarray(obs["observation"][:3], np.float64)
            since, accumulated = 0, 0.0
        else:
            state = state + delta
            obs = rollout.synthetic_observation(last_real, state)
            if models[0].markov:
                obs["observation"][3:6] = delta / env.unwrapped.sim.dt
            reward = rollout.sparse_reward(np.linalg.norm(state - goal))
            since, accumulated = since + 1, accumulated + spread
        observed[t + 1], simulator[t + 1] = state, last_real["observation"][:3]
        actions[t], rewards[t] = action, reward
    return HybridRecord(real, observed, simulator, actions, rewards, goal)


def gentle_models(inputs, seeds):
    """World models whose predicted moves are small (every imagined position within the arm's reach)."""
    import torch

    out = []
    for s in seeds:
        model = random_world_model(inputs, seed=s)
        with torch.no_grad():
            model.net[-1].weight.mul_(0.3)
            model.net[-1].bias.mul_(0.3)
        out.append(engine.CompiledWorldModel(model))
    return out


def test_the_reference_loop_here_is_hybrid_rollout_where_that_one_runs(parts):
    """The paper's model, fixed schedule, reset sync (all hr.hybrid_rollout does): the loop above is the library's
    reference loop bit for bit, and so is the fast path at B = 1 (the compiled policy and model on both sides)."""
    policy, _ = parts
    model = gentle_models("position", [1])
    for n in (5, 30):
        ref = rollout.hybrid_rollout(make_env(30), policy, model[0], n, 30, seed=3)
        ours = reference_loop(make_env(30), policy, model, n, 30, 3)
        fast = sync.fast_rollout([make_env(30)], policy, model, n, 30, [3]).member(0)
        assert ~ref.real.all() and np.linalg.norm(ref.observed[-1] - ref.observed[0]) > 0.01
        for part in ("real", "actions", "observed", "simulator", "rewards"):
            np.testing.assert_array_equal(getattr(ours, part), getattr(ref, part), err_msg=f"{part} N={n}")
            np.testing.assert_array_equal(getattr(fast, part), getattr(ref, part), err_msg=f"{part} N={n}")
        assert fast.summary() == ours.summary() == ref.summary()
    markov = gentle_models("position_velocity", [1])[0]  # the reference loop has no velocity to give a Markov model
    with pytest.raises(ValueError, match="velocity: this world model needs the end-effector velocity"):
        rollout.hybrid_rollout(make_env(30), policy, markov, 5, 30, seed=3)


@pytest.mark.parametrize("schedule", ["fixed", "adaptive"])
@pytest.mark.parametrize("mode", ["reset", "teleport"])
def test_the_markov_fast_path_is_the_reference_loop_bit_for_bit_at_b1(parts, schedule, mode):
    """fast_rollout with a position_velocity world model at B = 1 equals the loop above bit for bit (positions,
    simulator, actions, schedule, rewards, summary): fixed N = 2 and 5 (one model) and adaptive (an ensemble of 3, N_max
    10, tau), reset and teleport sync. hr.hybrid_rollout itself refuses a Markov model (previous test), has no
    adaptive schedule and no teleport, so the loop above stands in for it there."""
    policy, _ = parts
    if schedule == "fixed":  # N = 2: a teleport after a single imagined step
        models, runs, tau = gentle_models("position_velocity", [1]), [(2, 3), (5, 3), (5, 4)], None
    else:
        models, runs, tau = gentle_models("position_velocity", [1, 2, 3]), [(10, 3), (10, 4)], 0.03
    for n, seed in runs:
        ref = reference_loop(make_env(30), policy, models, n, 30, seed, tau=tau, mode=mode)
        fast = sync.fast_rollout([make_env(30)], policy, models, n, 30, [seed], tau=tau, mode=mode)
        rec = fast.member(0)
        assert 1 < ref.real.sum() < 30 and np.linalg.norm(ref.observed[-1] - ref.observed[0]) > 0.01  # not vacuous
        if schedule == "adaptive":  # tau decides some real steps, not only N_max
            assert not np.array_equal(ref.real, np.arange(30) % n == 0)
        if mode == "teleport":
            assert len(fast.placement_error) == ref.real[1:].sum()
        for part in ("real", "actions", "observed", "simulator", "rewards"):
            np.testing.assert_array_equal(getattr(rec, part), getattr(ref, part), err_msg=f"{part} N={n} seed {seed}")
        assert rec.summary() == ref.summary()


# --- what mutation testing of hr.sync found untested (docs/mutation.md) ------------------------------------------


def test_a_markov_models_open_loop_drift_feeds_it_its_own_finite_difference_velocity():
    """open_loop_drift with a Markov model: from the second step on, the velocity it is fed is its previous delta
    over panda-gym's dt (float32, exactly), the position its own imagined path; the last drift is the distance from
    where PyBullet's end effector is after the rollout (read back from the simulator) to the imagined state."""
    from hr.controllers.evaluation import policy_fn  # noqa: F401  (the SB3 stack, loaded as the other tests do)

    markov = engine.CompiledWorldModel(random_world_model("position_velocity", seed=2))
    calls, outs = [], []

    def recording(x):
        calls.append(np.array(x, copy=True))
        outs.append(markov(x).copy())
        return outs[-1]

    policy = engine.CompiledPolicy.from_sb3(scaled_model("ppo", 30.0, 1.0), "ppo")
    e = envs(1, 12)
    start = e[0].reset(seed=21)[0]["observation"][:3].astype(np.float64)
    out = sync.open_loop_drift(e, policy, engine.CompiledWorldModel(recording, inputs="position_velocity"), 12, [21])
    dt = e[0].unwrapped.sim.dt
    assert out.shape == (1, 12) and len(calls) == 12
    for k in range(1, 12):
        np.testing.assert_array_equal(calls[k][:, 3:6], outs[k - 1] / dt, err_msg=f"velocity fed at step {k}")
    imagined = start + np.cumsum(np.concatenate(outs).astype(np.float64), axis=0)
    np.testing.assert_allclose(calls[-1][0, :3], imagined[-2], rtol=1e-6, atol=1e-7)
    sim_ee = np.asarray(e[0].unwrapped.robot.get_ee_position(), np.float64)
    assert out[0, -1] == pytest.approx(np.linalg.norm(sim_ee - imagined[-1]), rel=1e-6)
    assert np.abs(np.diff([c[0, 3:6] for c in calls[1:]], axis=0)).max() > 1e-3  # the velocity changes: not vacuous


def test_a_grouped_controllers_batched_drift_is_each_seeds_own():
    """GRPO's draws come from each trial's seed (the batched engine's stream, not the reference loop's): a member of
    a batch drifts as the single rollout of its seed, and another seed draws otherwise."""
    sb3 = scaled_model("grpo", 30.0, 1.0)
    policy, model = engine.CompiledPolicy.from_sb3(sb3, "grpo"), engine.CompiledWorldModel(random_world_model(seed=3))
    batch = sync.open_loop_drift(envs(2, 15), policy, model, 15, [31, 32])
    single = sync.open_loop_drift(envs(1, 15), policy, model, 15, [32])
    np.testing.assert_allclose(batch[1], single[0], rtol=1e-6, atol=1e-7)
    assert batch[:, -1].min() > 1e-3 and np.abs(batch[0] - batch[1]).max() > 1e-3


def test_open_loop_drift_names_the_step_and_the_quantity_that_went_non_finite():
    import torch as th

    from hr.guards import NonFiniteError

    policy = engine.CompiledPolicy.from_sb3(scaled_model("ppo", 30.0, 1.0), "ppo")
    calls = []

    def nan_at_3(x):
        calls.append(1)
        out = np.full((len(x), 3), 1e-3, np.float32)
        return out * np.nan if len(calls) == 4 else out

    with pytest.raises(NonFiniteError, match=r"^step 3: drift \(world-model state or simulator\) is not finite \(nan\); "
                                             r"the rollout stops here$"):
        sync.open_loop_drift(envs(1, 10), policy, engine.CompiledWorldModel(nan_at_3, inputs="position"), 10, [0])
    broken = scaled_model("ppo", 30.0, 1.0)
    with th.no_grad():
        next(broken.policy.action_net.parameters()).fill_(float("nan"))
    with pytest.raises(NonFiniteError, match=r"^step 0: action is not finite \(nan\); the rollout stops here$"):
        sync.open_loop_drift(envs(1, 10), engine.CompiledPolicy.from_sb3(broken, "ppo"),
                             engine.CompiledWorldModel(random_world_model()), 10, [0])
    with pytest.raises(ValueError, match="^horizon: must be an integer >= 1"):
        sync.open_loop_drift(envs(1, 10), policy, engine.CompiledWorldModel(random_world_model()), 0, [0])


def test_an_ensemble_is_refused_when_empty_or_of_mixed_inputs(parts):
    policy, ensemble = parts
    with pytest.raises(ValueError, match="^models: need at least one world model$"):
        sync.fast_rollout(envs(1), policy, [], 5, 10, [0])
    mixed = [ensemble[0], engine.CompiledWorldModel(random_world_model("position_velocity"))]
    with pytest.raises(ValueError, match="^models: every ensemble member needs the same inputs$"):
        sync.fast_rollout(envs(1), policy, mixed, 5, 10, [0])


class _Fake:
    """An environment as rollout_layout reads one: its observation space, spec and unwrapped object."""

    def __init__(self, space=None, spec=None, **unwrapped):
        if space is not None:
            self.observation_space = space
        self.spec = spec
        self.unwrapped = type("Inner", (), unwrapped)() if unwrapped else self


class _NoSpec:
    def __init__(self, space):
        self.observation_space, self.unwrapped = space, self


def _goal_space(width=6):
    from gymnasium import spaces

    box = spaces.Box(-1.0, 1.0, (width,))
    return spaces.Dict({"observation": box, "achieved_goal": spaces.Box(-1.0, 1.0, (3,)),
                        "desired_goal": spaces.Box(-1.0, 1.0, (3,))})


def test_an_environment_that_is_not_goal_conditioned_is_refused_with_its_name_and_what_it_observes():
    from types import SimpleNamespace

    from gymnasium import spaces

    box = spaces.Box(-1.0, 1.0, (4,))
    head = r"^envs: hybrid rollout needs goal-conditioned environments \(an observation dictionary of observation, " \
           r"achieved_goal, desired_goal\); environment 0 "
    cases = [(_Fake(box, SimpleNamespace(id="Box-v0")), r"\(Box-v0\) observes a Box$"),
             (_Fake(box), r"\(_Fake\) observes a Box$"),  # no spec: the environment's class
             (_Fake(box, SimpleNamespace(id=None)), r"\(_Fake\) observes a Box$"),  # a spec without an id
             (_Fake(box, object()), r"\(_Fake\) observes a Box$"),
             (_NoSpec(box), r"\(_NoSpec\) observes a Box$"),  # not a gymnasium.Env: no spec attribute at all
             (_Fake(), r"\(_Fake\) observes no observation space$"),
             (_Fake(spaces.Dict({"observation": box, "goal": box})), r"\(_Fake\) observes a Dict of goal, observation$")]
    for env, tail in cases:
        with pytest.raises(ValueError, match=head + tail):
            sync.rollout_layout(None, [env])


def test_without_a_task_only_panda_gym_environments_are_taken():
    """task=None takes environments with both panda-gym's robot and sim; one of them alone is refused."""
    for parts_ in ({"robot": 1}, {"sim": 1}):
        with pytest.raises(ValueError, match=r"^task: None takes panda-gym PandaReach environments \(hr.make_env\); "
                                             r"environment 0 is Inner: give task= one of PandaReach-v3"):
            sync.rollout_layout(None, [_Fake(_goal_space(), **parts_)])
    assert sync.rollout_layout(None, [_Fake(_goal_space(), robot=1, sim=1)]) is sync.REACH


def test_a_teleport_records_its_placement_error_and_cost_and_the_record_its_real_steps_as_booleans(parts):
    policy, ensemble = parts
    rec = sync.fast_rollout(envs(2, 12), policy, ensemble[0], 4, 12, [0, 1], mode="teleport")
    teleports = int(rec.real_mask[:, 1:].sum())  # every real step after the first places the arm
    assert rec.real_mask.dtype == np.bool_ and rec.real_mask.shape == (2, 12)
    assert len(rec.placement_error) == len(rec.placement_ms) == teleports == 4
    assert all(ms > 0 for ms in rec.placement_ms) and all(np.isfinite(err) and err >= 0 for err in rec.placement_error)


def test_frame_skip_holds_each_action_for_k_steps_and_refuses_hybrid_schedules(parts):
    policy, ensemble = parts
    rec = sync.fast_rollout(envs(1, 12), policy, ensemble[0], 1, 12, [5], frame_skip=2)
    a = rec.actions[0]
    np.testing.assert_array_equal(a[1::2], a[0::2])  # decided at even steps, held at the odd ones
    assert np.abs(np.diff(a[0::2], axis=0)).max() > 1e-4 and rec.real_mask.all()  # it decides anew: not vacuous
    with pytest.raises(ValueError, match=r"^frame_skip: 2 steps the simulator every step \(the coarse-timestep "
                                         r"baseline\), so it needs sync_interval 1 and no tau, got sync_interval 5$"):
        sync.fast_rollout(envs(1), policy, ensemble[0], 5, 10, [0], frame_skip=2)
    with pytest.raises(ValueError, match=r"got sync_interval 1, tau 0.1$"):
        sync.fast_rollout(envs(1), policy, ensemble, 1, 10, [0], frame_skip=3, tau=0.1)


def test_actions_are_clipped_to_the_unit_box_on_both_sides(parts):
    """A proportional reach with a 0.1 mm step saturates: the actions handed to the simulator are exactly -1 and 1
    at the bounds."""
    from hr.tasks import ScriptedReach

    _, ensemble = parts
    rec = sync.fast_rollout(envs(4, 10), ScriptedReach(1e-4), ensemble[0], 2, 10, [0, 1, 2, 3])
    assert rec.actions.min() == -1.0 and rec.actions.max() == 1.0
    assert ((rec.actions == -1.0).any() and (rec.actions == 1.0).any())


def test_an_unrecorded_rollout_returns_nothing_but_still_refuses_a_non_finite_final_state(parts):
    from hr.guards import NonFiniteError

    policy, ensemble = parts
    assert sync.fast_rollout(envs(1, 8), policy, ensemble[0], 2, 8, [0], record=False) is None
    nan = engine.CompiledWorldModel(lambda x: np.full((len(x), 3), np.nan, np.float32), inputs="position")
    with pytest.raises(NonFiniteError, match=r"^step 7: the final observed state is not finite \(nan\); the rollout "
                                             r"stops here$"):
        sync.fast_rollout(envs(1, 8), policy, nan, 20, 8, [0], record=False)
    with pytest.raises(ValueError, match=r"^starts: need one observation per environment \(2\), got 1$"):
        sync.fast_rollout(envs(2, 8), policy, ensemble[0], 2, 8, [0, 1], starts=[envs(1)[0].reset(seed=0)[0]])
