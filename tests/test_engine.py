"""The fast engine (hr.engine): compiled networks equal the originals, batched rollouts equal single
ones, and both follow the reference engine's semantics."""

import math

import numpy as np
import pytest
import torch as th

from conftest import HYPER, random_world_model, scaled_model  # noqa: F401 - shared helpers
from hr import cost_model, engine, rollout, sync
from hr.controllers.evaluation import policy_fn
from hr.controllers.grpo import score_candidates
from hr.controllers.training import make_model
from hr.envs import make_env


@pytest.fixture(scope="module", params=["ppo", "sac", "grpo"])
def controller(request):
    """A steep policy: large weights in every layer, so float32 rounding shows."""
    return request.param, scaled_model(request.param, 100.0, 2.0)


@pytest.fixture(scope="module", params=["ppo", "sac", "grpo"])
def smooth_controller(request):
    """A smoother policy, closer to a trained one, for whole trajectories."""
    return request.param, scaled_model(request.param, 30.0, 1.0)


def observations(n: int, seed: int = 0) -> list[dict]:
    """States the arm visits (random actions from resets) and random ones around the workspace."""
    rng = np.random.default_rng(seed)
    env = make_env(50)
    out = []
    for i in range(n // 20):
        obs, _ = env.reset(seed=seed + i)
        for _ in range(10):
            out.append(obs)
            obs, *_ = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
    while len(out) < n:
        p = rng.uniform(-0.5, 0.5, 3).astype(np.float32)
        out.append({"observation": np.concatenate([p, rng.normal(0, 0.3, 3).astype(np.float32)]),
                    "achieved_goal": p, "desired_goal": rng.uniform(-0.3, 0.3, 3).astype(np.float32)})
    return out


U32 = 2.0 ** -24  # float32's unit roundoff


def _gamma(n: int) -> float:
    """Higham's gamma_n = n u / (1 - n u): the relative error bound of an n-term float32 dot product, in any
    summation order (so whatever order MKL, OpenBLAS or numpy choose on a given CPU)."""
    return n * U32 / (1 - n * U32)


def actor_layers(model, algo: str) -> tuple[list, bool]:
    """The actor as [(W (out, in), b, activation)] in float64, and whether a tanh squashes its output."""
    if algo == "sac":
        body, head, squash = model.actor.latent_pi, model.actor.mu, True
    else:
        body, head, squash = model.policy.mlp_extractor.policy_net, model.policy.action_net, False
    mods = list(body) + [head]
    layers = []
    for i, m in enumerate(mods):
        if isinstance(m, th.nn.Linear):
            nxt = mods[i + 1] if i + 1 < len(mods) else None
            act = "tanh" if isinstance(nxt, th.nn.Tanh) else "relu" if isinstance(nxt, th.nn.ReLU) else "none"
            layers.append((m.weight.detach().double().numpy(), m.bias.detach().double().numpy(), act))
    return layers, squash


def float64_actions_and_bound(model, algo: str, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The deterministic actions of the same float32 weights evaluated in float64, and a bound on how far
    any float32 evaluation of them can be from it, element by element.

    Per layer z = W x + b: float32 adds at most gamma_{n+3} (|W| |x| + |b|) (n products and sums, the bias,
    and one more for hr's folding of the position weights, observation and achieved goal, into one), and an
    error e in x reaches z as |W| e. tanh and ReLU are 1-Lipschitz; a float32 tanh adds at most 4 ulp of its
    value (numpy's and torch's are within 1-2); on [z - e, z + e] its slope is at most
    1 - tanh(|z| - e)^2. Clipping to [-1, 1] is 1-Lipschitz, and exact where the whole interval is clipped. This is the classical
    forward error bound: it holds on every CPU, which one machine's measured rounding does not."""
    layers, squash = actor_layers(model, algo)
    h, err = x.astype(np.float64), np.zeros_like(x, dtype=np.float64)
    for w, b, act in layers:
        z = h @ w.T + b
        e = _gamma(w.shape[1] + 3) * ((np.abs(h) + err) @ np.abs(w).T + np.abs(b)) + err @ np.abs(w).T
        if act == "tanh":
            h, err = np.tanh(z), _tanh_lipschitz(z, e) * e + 4 * U32 * np.abs(np.tanh(z))
        elif act == "relu":
            h, err = np.maximum(z, 0), e
        else:
            h, err = z, e
    if squash:  # then SB3 maps [-1, 1] to the action space in float32: a few more roundings of values <= 2
        h, err = np.tanh(h), _tanh_lipschitz(h, err) * err + 4 * U32 * np.abs(np.tanh(h)) + 8 * U32
    err = np.where(np.abs(h) - err >= 1, 0.0, err)  # clipped on both sides of the interval: exactly +-1
    return np.clip(h, -1, 1), err


def _tanh_lipschitz(z: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The largest slope of tanh on [z - e, z + e]: 1 - tanh(max(|z| - e, 0))^2."""
    return 1 - np.tanh(np.maximum(np.abs(z) - e, 0)) ** 2


def actor_inputs(model, algo: str, batch: dict) -> np.ndarray:
    """The observation as the actor's features extractor concatenates it (SB3's key order)."""
    extractor = model.actor.features_extractor if algo == "sac" else model.policy.pi_features_extractor
    return np.concatenate([np.asarray(batch[k], np.float32).reshape(len(batch[k]), -1)
                           for k in extractor.extractors.keys()], axis=1)


def test_compiled_policy_equals_sb3_predict(controller):
    """The compiled actor and SB3's float32 ``predict`` each lie within the float32 forward error bound of
    the float64 evaluation of the same network, so within twice that bound of each other, on any CPU."""
    algo, model = controller
    compiled = engine.CompiledPolicy.from_sb3(model, algo, grouped=False)
    obs = observations(600)
    batch = {k: np.stack([o[k] for o in obs]) for k in obs[0]}
    exact, bound = float64_actions_and_bound(model, algo, actor_inputs(model, algo, batch))
    ours = compiled.predict(batch)
    sb3_batch = model.predict(batch, deterministic=True)[0]
    sb3_single = np.stack([model.predict(o, deterministic=True)[0] for o in obs])
    single_ours = np.stack([compiled.predict(o)[0] for o in obs])
    for name, got in (("compiled", ours), ("compiled batch-1", single_ours), ("sb3", sb3_batch),
                      ("sb3 batch-1", sb3_single)):
        excess = np.abs(got - exact) - bound
        assert excess.max() <= 0, f"{name}: {excess.max():.3g} beyond the float32 bound"
    assert (np.abs(ours - sb3_batch) <= 2 * bound).all() and (np.abs(single_ours - sb3_single) <= 2 * bound).all()
    # tight enough to mean something: worst-case bounds are loose only where large terms cancel (|W||x| >> |Wx|
    # in these deliberately steep networks); almost everywhere they are far below 0.1% of the action range
    assert (bound < 1e-3).mean() > 0.9, (bound < 1e-3).mean()
    assert np.ptp(ours) > 0.5  # the actions really vary over these observations


@pytest.mark.parametrize("penalty", [0.0, 0.01, 0.5])
def test_grouped_selection_equals_eq5_topk(penalty):
    rng = np.random.default_rng(1)
    k, b, top_k = 16, 5, 3
    mean = rng.uniform(-1, 1, (b, 3)).astype(np.float32)
    position = rng.uniform(-0.3, 0.3, (b, 3)).astype(np.float32)
    goal = rng.uniform(-0.3, 0.3, (b, 3)).astype(np.float32)
    offsets = (0.7 * rng.standard_normal((k, b, 3))).astype(np.float32)
    pick = rng.integers(top_k, size=b)
    sel = engine.GroupedSelection(np.ones(3, np.float32), k, top_k, 0.05, penalty)
    chosen = sel.select(mean, position, goal, offsets, pick)
    candidates = th.from_numpy(mean[None] + offsets)
    scores = score_candidates(th.from_numpy(position), th.from_numpy(goal), candidates.clamp(-1, 1), 0.05, penalty)
    best = th.topk(scores, top_k, dim=0).indices  # as hr.controllers.grpo.select_top_k, with the same picks
    expected = candidates[best[th.from_numpy(pick), th.arange(b)], th.arange(b)].numpy()
    np.testing.assert_allclose(chosen, expected, atol=1e-7)
    one = sel.select(mean[:1], position[:1], goal[:1], offsets[:, :1], pick[:1])  # the batch-1 fast path
    np.testing.assert_allclose(one, expected[:1], atol=1e-7)


@pytest.mark.parametrize("inputs", ["position", "position_velocity"])
def test_compiled_world_model_equals_training_model(inputs):
    model = random_world_model(inputs)
    fast = engine.CompiledWorldModel(model)
    rng = np.random.default_rng(2)
    s, v, a = (rng.uniform(-0.5, 0.5, (400, 3)) for _ in range(3))
    velocity = v if inputs == "position_velocity" else None
    expected = model.predict_delta(s, a, velocity)
    np.testing.assert_allclose(fast.predict_delta(s, a, velocity), expected, atol=1e-6)
    for i in range(5):  # batch 1, as the single-rollout path calls it
        np.testing.assert_allclose(fast.predict_delta(s[i:i + 1], a[i:i + 1], None if velocity is None else v[i:i + 1]),
                                   expected[i:i + 1], atol=1e-6)
    assert np.abs(expected).max() > 1e-3  # not a trivially zero model


def test_fast_rollout_follows_the_reference_engine(smooth_controller):
    algo, model = smooth_controller
    torch_model = random_world_model()
    compiled = engine.CompiledPolicy.from_sb3(model, algo)
    fast_model = engine.CompiledWorldModel(torch_model)
    envs = [make_env(40) for _ in range(3)]
    for n in (1, 4, 40):
        single = [sync.fast_rollout(envs[:1], compiled, fast_model, n, 40, [s]).member(0) for s in (7, 8, 9)]
        batch = sync.fast_rollout(envs, compiled, fast_model, n, 40, [7, 8, 9])
        for b, rec in enumerate(single):  # every member of a batch is the single rollout of its seed
            np.testing.assert_allclose(batch.member(b).observed, rec.observed, atol=1e-3)
            np.testing.assert_array_equal(batch.member(b).real, rec.real)
        if algo != "grpo":  # deterministic: the reference engine's trajectory, to float rounding
            # Actions agree to ~1e-7 (float32 rounding of SB3 against numpy); panda-gym's iterative IK can
            # grow such differences over 40 closed-loop steps; 1 mm is 1/50 of the success radius.
            ref = rollout.hybrid_rollout(make_env(40), policy_fn(model, algo), torch_model, n, 40, seed=8)
            np.testing.assert_allclose(single[1].actions, ref.actions, atol=1e-3)
            np.testing.assert_allclose(single[1].observed, ref.observed, atol=1e-3)
            np.testing.assert_allclose(single[1].simulator, ref.simulator, atol=1e-3)
            assert np.linalg.norm(ref.observed[-1] - ref.observed[0]) > 0.01  # the arm really moves
            np.testing.assert_array_equal(single[1].rewards, ref.rewards)
        goal = make_env(40).reset(seed=8)[0]["desired_goal"]
        np.testing.assert_allclose(single[1].goal, goal)  # the goal never changes


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_the_batched_loop_with_sb3s_own_network_at_b1_is_the_paper_path_bit_for_bit(algo):
    # at N = 1 what the fast paths differ by is the policy's arithmetic alone: the stepper reads the simulator's
    # state exactly (at N > 1 the imagined states are also the compiled model's, not torch's)
    model, torch_model = scaled_model(algo, 30.0, 1.0), random_world_model()
    ref = rollout.hybrid_rollout(make_env(40), policy_fn(model, algo), torch_model, 1, 40, seed=8)
    rec = sync.fast_rollout([make_env(40)], engine.SB3BatchPolicy(model), engine.CompiledWorldModel(torch_model),
                            1, 40, [8]).member(0)
    assert np.linalg.norm(ref.simulator[-1] - ref.simulator[0]) > 0.01  # the arm really moves
    for part in ("actions", "observed", "simulator", "rewards"):
        np.testing.assert_array_equal(getattr(rec, part), getattr(ref, part), err_msg=part)
    compiled = sync.fast_rollout([make_env(40)], engine.CompiledPolicy.from_sb3(model, algo),
                                 engine.CompiledWorldModel(torch_model), 1, 40, [8], arithmetic="compiled").member(0)
    assert not np.array_equal(compiled.actions, ref.actions)  # the compiled actor rounds otherwise: a real check
    with pytest.raises(ValueError, match="grouped selection"):
        engine.SB3BatchPolicy(scaled_model("grpo", 30.0, 1.0))


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_where_every_step_is_real_the_batched_loop_is_the_paper_path_bit_for_bit_by_default(algo):
    # arithmetic "auto": at N = 1 (and frame skip) a compiled deterministic controller runs SB3's own network one row
    # at a time, so every member of a batch of 3 is the paper loop's rollout of its seed, read back from the simulator
    model, torch_model = scaled_model(algo, 30.0, 1.0), random_world_model()
    compiled, fast_model = engine.CompiledPolicy.from_sb3(model, algo), engine.CompiledWorldModel(torch_model)
    envs, seeds = [make_env(40) for _ in range(3)], [7, 8, 9]
    batch = sync.fast_rollout(envs, compiled, fast_model, 1, 40, seeds)
    for b, s in enumerate(seeds):
        ref = rollout.hybrid_rollout(make_env(40), policy_fn(model, algo), torch_model, 1, 40, seed=s)
        for part in ("actions", "observed", "simulator", "rewards"):
            np.testing.assert_array_equal(getattr(batch.member(b), part), getattr(ref, part), err_msg=f"{part} {s}")
        robot = envs[b].unwrapped.robot  # the simulator itself ends where the paper loop's record does
        np.testing.assert_array_equal(np.asarray(robot.get_ee_position(), np.float32), ref.simulator[-1].astype(np.float32))
    assert np.linalg.norm(ref.simulator[-1] - ref.simulator[0]) > 0.01  # the arm really moves
    skip = sync.fast_rollout(envs, compiled, fast_model, 1, 23, seeds, frame_skip=5)
    for b, s in enumerate(seeds):
        assert skip.member(b).coarse_summary(5) == rollout.frame_skip_rollout(make_env(23), policy_fn(model, algo), 5,
                                                                              23, seed=s)
    old = sync.fast_rollout(envs, compiled, fast_model, 1, 40, seeds, arithmetic="compiled")
    assert not np.array_equal(old.actions, batch.actions)  # the compiled arithmetic rounds otherwise: a real check
    for n in (4, 40):  # where the world model imagines, "auto" is the compiled policy, bit for bit
        auto = sync.fast_rollout(envs, compiled, fast_model, n, 40, seeds)
        np.testing.assert_array_equal(auto.actions, sync.fast_rollout(envs, compiled, fast_model, n, 40, seeds,
                                                                      arithmetic="compiled").actions)


def test_the_policy_arithmetic_is_checked_before_any_step():
    model = make_model("ppo", HYPER["ppo"], seed=0)
    env = make_env(10)
    calls = []
    env.unwrapped.sim.step = lambda: calls.append(1)
    fast_model = engine.CompiledWorldModel(random_world_model())
    with pytest.raises(ValueError, match=r"^arithmetic: unknown 'float64'; allowed: auto, compiled, sb3$"):
        sync.fast_rollout([env], engine.CompiledPolicy.from_sb3(model, "ppo"), fast_model, 1, 10, [0],
                          arithmetic="float64")
    grpo = engine.CompiledPolicy.from_sb3(scaled_model("grpo", 30.0, 1.0), "grpo")
    with pytest.raises(ValueError, match=r"^arithmetic: 'sb3' needs a policy compiled from a deterministic SB3"):
        sync.fast_rollout([env], grpo, fast_model, 1, 10, [0], arithmetic="sb3")
    assert calls == []
    assert engine.arithmetic(grpo, "auto", True) is grpo  # GRPO's grouped draws stay compiled everywhere


@pytest.mark.parametrize("horizon, n", [(20, 1), (20, 3), (20, 20), (17, 5)])
def test_fast_rollout_steps_the_simulator_ceil_t_over_n_times(horizon, n):
    model = make_model("ppo", HYPER["ppo"], seed=0)
    envs = [make_env(horizon) for _ in range(2)]
    counts = [0, 0]
    for i, e in enumerate(envs):
        sim = e.unwrapped.sim
        original = sim.step

        def counting(original=original, i=i):
            counts[i] += 1
            original()

        sim.step = counting
    rec = sync.fast_rollout(envs, engine.CompiledPolicy.from_sb3(model, "ppo"),
                              engine.CompiledWorldModel(random_world_model()), n, horizon, [0, 1])
    assert counts == [math.ceil(horizon / n)] * 2 == [int(rec.real.sum())] * 2


@pytest.mark.parametrize("kwargs, message", [({"sync_interval": 0}, "sync_interval: must be an integer >= 1"),
                                             ({"sync_interval": 2.5}, "sync_interval: must be an integer >= 1"),
                                             ({"horizon": 0}, "horizon: must be an integer >= 1"),
                                             ({"seeds": [0, 1]}, "seeds: need one seed per environment")])
def test_fast_rollout_refuses_bad_input(kwargs, message):
    model = make_model("ppo", HYPER["ppo"], seed=0)
    args = {"sync_interval": 2, "horizon": 10, "seeds": [0], **kwargs}
    with pytest.raises(ValueError, match=message) as e:
        sync.fast_rollout([make_env(10)], engine.CompiledPolicy.from_sb3(model, "ppo"),
                            engine.CompiledWorldModel(random_world_model()), **args)
    assert "\n" not in str(e.value)


def test_implied_speedup_is_n_when_only_the_simulator_costs():
    costs = {"policy_ms": 0.0, "world_model_ms": 0.0, "simulator_ms": 1.0}
    assert cost_model.implied_speedup(costs, 500, 1) == 1.0
    assert cost_model.implied_speedup(costs, 500, 100) == pytest.approx(100.0)
    costs = {"policy_ms": 0.01, "world_model_ms": 0.01, "simulator_ms": 1.0}
    assert cost_model.implied_speedup(costs, 500, 100) == pytest.approx(1.01 / (0.01 + 0.01 + 0.99 * 0.01))


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_the_batched_coarse_timestep_with_sb3s_own_network_is_the_paper_path_bit_for_bit(algo):
    # frame skip k on the batched loop (section 3's Table 2 and frame-skip rows) against hr.rollout.frame_skip_rollout,
    # which the runtime figures time: at B = 1 with SB3's own network nothing may differ (T = 23: a last block of 3)
    model, torch_model = scaled_model(algo, 30.0, 1.0), random_world_model()
    fast_model = engine.CompiledWorldModel(torch_model)
    for k in (1, 5, 10):
        ref = rollout.frame_skip_rollout(make_env(23), policy_fn(model, algo), k, 23, seed=8)
        rec = sync.fast_rollout([make_env(23)], engine.SB3BatchPolicy(model), fast_model, 1, 23, [8], frame_skip=k)
        assert rec.member(0).coarse_summary(k) == ref, k
        held = rec.actions[0]
        for lo in range(0, 23, k):  # one decision per block, held for its steps
            np.testing.assert_array_equal(held[lo:lo + k], np.repeat(held[lo:lo + 1], len(held[lo:lo + k]), axis=0))
        if k > 1:
            assert not np.array_equal(held[0], held[k])  # a new decision at every block's start
    assert ref["policy_calls"] == 3 and ref["length"] == 23
    # the other metric of the baseline: any-time success on every simulator step, not only where the policy looks
    assert {"any_time_success", "any_time_success_every_step"} <= set(ref)


def test_the_batched_coarse_timestep_batches_like_single_rollouts(smooth_controller):
    # every member of a batch is the single rollout of its seed, GRPO's draws included (decision j: draws j)
    algo, model = smooth_controller
    compiled, fast_model = engine.CompiledPolicy.from_sb3(model, algo), engine.CompiledWorldModel(random_world_model())
    envs = [make_env(30) for _ in range(3)]
    batch = sync.fast_rollout(envs, compiled, fast_model, 1, 30, [7, 8, 9], frame_skip=4)
    for b, s in enumerate((7, 8, 9)):
        single = sync.fast_rollout(envs[:1], compiled, fast_model, 1, 30, [s], frame_skip=4).member(0)
        np.testing.assert_allclose(batch.member(b).actions[:4], single.actions[:4], atol=1e-6)  # the first decision
        # float32 rounding of B rows against 1 grows along the trajectory, more with actions held (SAC: 3 mm at T = 30)
        np.testing.assert_allclose(batch.member(b).observed, single.observed, atol=1e-2)
        np.testing.assert_array_equal(batch.member(b).real, np.ones(30, bool))  # every step on the simulator
    if algo == "grpo":  # the second decision draws the rollout's second candidates, not its fifth
        pv, goal, bias, noise, picks = engine.batch_start(compiled, engine.reset_batch(envs[:1], [8]), [8], 30)
        single = sync.fast_rollout(envs[:1], compiled, fast_model, 1, 30, [8], frame_skip=4).member(0)
        env = make_env(30)  # the state the decision at step 4 sees: the first block replayed on the simulator
        obs, _ = env.reset(seed=8)
        for t in range(4):
            obs, *_ = env.step(single.actions[t])
        pv = np.asarray(obs["observation"])[None].astype(pv.dtype)
        np.testing.assert_allclose(single.actions[4], engine.act(compiled, pv, bias, goal, noise, picks, 1)[0], atol=1e-6)
        assert not np.allclose(single.actions[4], engine.act(compiled, pv, bias, goal, noise, picks, 4)[0], atol=1e-3)


def test_the_coarse_timestep_needs_every_step_on_the_simulator():
    model = make_model("ppo", HYPER["ppo"], seed=0)
    fast_model = engine.CompiledWorldModel(random_world_model())
    with pytest.raises(ValueError, match=r"^frame_skip: 5 steps the simulator every step .* got sync_interval 2$"):
        sync.fast_rollout([make_env(10)], engine.CompiledPolicy.from_sb3(model, "ppo"), fast_model, 2, 10, [0],
                          frame_skip=5)
    with pytest.raises(ValueError, match=r"^frame_skip: must be an integer >= 1, got 0$"):
        sync.fast_rollout([make_env(10)], engine.CompiledPolicy.from_sb3(model, "ppo"), fast_model, 1, 10, [0],
                          frame_skip=0)
