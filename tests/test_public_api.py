"""The public API: the README's example runs as written, and SB3 actors of other shapes and world models
that are not hr.WorldModel run through the fast path, matching SB3's predict and the reference loop."""

import json
import os
import re

import numpy as np
import pytest
import torch
from gymnasium.wrappers import FlattenObservation
from stable_baselines3 import A2C, PPO, SAC

import hr
from hr.report import paths


def test_the_readme_example_runs(capsys):
    text = (paths.REPO_ROOT / "README.md").read_text()
    section = text[text.index("## Use hr in your own work"):text.index("## Scale-out")]
    code = "\n".join(re.findall(r"```python\n(.*?)```", section, re.S))  # the blocks in order, one program
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out.strip().splitlines()
    assert "any_time_success" in out[0] and re.fullmatch(r"\[(True|False)(, (True|False)){3}\]", out[1])
    assert re.fullmatch(r"\[(True|False)(, (True|False)){3}\]", out[2])  # FetchReach on MuJoCo, teleport sync


def test_public_names_resolve():
    for name in hr.__all__:
        assert getattr(hr, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        hr.nope  # noqa: B018


def _obs_batch(n=16, seed=0):
    env = hr.make_env(20)
    obs = [env.reset(seed=seed + i)[0] for i in range(n)]
    return {k: np.stack([o[k] for o in obs]) for k in obs[0]}


@pytest.mark.parametrize("algo, kwargs", [
    (PPO, {"net_arch": [16, 8, 24], "activation_fn": torch.nn.LeakyReLU}),
    (PPO, {"net_arch": {"pi": [40], "vf": [8]}, "activation_fn": torch.nn.ReLU, "share_features_extractor": False}),
    (A2C, {"net_arch": [12], "activation_fn": torch.nn.ELU}),
    (SAC, {"net_arch": [48, 16], "activation_fn": torch.nn.Tanh}),
])
def test_other_actor_shapes_compile_and_match_predict(algo, kwargs):
    env = hr.make_env(20)
    extra = {"learning_starts": 10, "buffer_size": 1000} if algo is SAC else {"n_steps": 32}
    model = algo("MultiInputPolicy", env, seed=0, policy_kwargs=kwargs, verbose=0, **extra)
    model.learn(64)
    compiled = hr.CompiledPolicy.from_sb3(model)
    obs = _obs_batch()
    expected = model.predict(obs, deterministic=True)[0]
    np.testing.assert_allclose(compiled.predict(obs), expected, atol=2e-5)


def test_a_flat_observation_policy_compiles():
    env = FlattenObservation(hr.make_env(20))
    model = PPO("MlpPolicy", env, n_steps=32, seed=0, verbose=0, policy_kwargs={"net_arch": [20]})
    model.learn(32)
    compiled = hr.CompiledPolicy.from_sb3(model)
    obs = _obs_batch()
    flat = np.concatenate([obs["achieved_goal"], obs["desired_goal"], obs["observation"]], axis=1)
    np.testing.assert_allclose(compiled.predict(obs), model.predict(flat, deterministic=True)[0], atol=2e-5)


def test_what_cannot_be_compiled_is_refused_on_one_line():
    from stable_baselines3 import TD3

    env = hr.make_env(20)
    for model, fragment in [
        (TD3("MultiInputPolicy", env, seed=0, buffer_size=100), "cannot compile a TD3"),
        (PPO("MultiInputPolicy", env, n_steps=32, seed=0, policy_kwargs={"activation_fn": torch.nn.GELU}),
         "cannot compile a GELU layer"),
    ]:
        with pytest.raises(ValueError, match=fragment) as e:
            hr.CompiledPolicy.from_sb3(model)
        assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="algo: 'sac' given, but the model is a PPO"):
        hr.CompiledPolicy.from_sb3(PPO("MultiInputPolicy", env, n_steps=32, seed=0), "sac")
    with pytest.raises(ValueError, match="world model: its first layer reads 7 values"):
        hr.CompiledWorldModel(torch.nn.Sequential(torch.nn.Linear(7, 3)))


def test_a_foreign_world_model_runs_fast_and_matches_the_reference_loop():
    torch.manual_seed(3)
    net = torch.nn.Sequential(torch.nn.Linear(6, 32), torch.nn.ELU(), torch.nn.Linear(32, 16), torch.nn.LeakyReLU(0.1),
                              torch.nn.Linear(16, 3))
    with torch.no_grad():
        net[-1].weight.mul_(0.01)
        net[-1].bias.zero_()
    compiled_model = hr.CompiledWorldModel(net)
    x = np.random.default_rng(0).normal(size=(5, 6)).astype(np.float32)
    with torch.no_grad():
        np.testing.assert_allclose(compiled_model.predict_delta(x[:, :3], x[:, 3:]), net(torch.from_numpy(x)).numpy(),
                                   rtol=1e-4, atol=1e-6)
    env = hr.make_env(40)
    sb3 = SAC("MultiInputPolicy", env, seed=1, learning_starts=10, buffer_size=1000, verbose=0,
              policy_kwargs={"net_arch": [24, 24]})
    sb3.learn(40)
    compiled = hr.CompiledPolicy.from_sb3(sb3)
    state = torch.random.get_rng_state()
    reference = [hr.hybrid_rollout(hr.make_env(40), lambda o: sb3.predict(o, deterministic=True)[0], compiled_model,
                                   sync_interval=5, horizon=40, seed=s) for s in (7, 8)]
    assert torch.equal(torch.random.get_rng_state(), state)  # the caller's generator is left alone
    batch = hr.fast_rollout([hr.make_env(40) for _ in range(2)], compiled, compiled_model, 5, 40, seeds=[7, 8])
    for b, ref in enumerate(reference):
        np.testing.assert_allclose(batch.member(b).observed, ref.observed, atol=2e-4)
        np.testing.assert_allclose(batch.member(b).simulator, ref.simulator, atol=2e-4)


def test_the_reference_loop_checks_the_time_limit():
    with pytest.raises(ValueError, match=r"env: its time limit is 10 steps, the rollout needs 20; make it with hr.make_env\(20\)"):
        hr.hybrid_rollout(hr.make_env(10), lambda o: np.zeros(3), hr.CompiledWorldModel(lambda x: 0 * x[:, :3]),
                          sync_interval=1, horizon=20, seed=0)


def test_the_sb3_one_liner_trains_on_the_hybrid_environment_with_its_model_refreshed():
    venv = hr.HybridVecEnv(4, sync_interval=5)
    PPO("MultiInputPolicy", venv, n_steps=64, batch_size=64, seed=0, verbose=0).learn(
        1024, callback=hr.ModelRefresh(warmup=200, refresh_every=400, fit={"epochs": 2, "hidden": (32, 32)}))
    m = venv.members
    assert isinstance(m.model, hr.CompiledWorldModel)  # fitted from the replay, handed to the environment
    assert m.simulator_steps + m.imagined_steps == 1024  # 4 members, 256 steps each
    assert m.replay.count == m.simulator_steps and m.imagined_steps > 0.7 * (1024 - 200)  # 4 of 5 imagined after 200
    with pytest.raises(ValueError, match="^venv: ModelRefresh needs an hr.HybridVecEnv"):
        PPO("MultiInputPolicy", hr.make_env(20), n_steps=32, seed=0).learn(32, callback=hr.ModelRefresh())


def test_importing_hr_changes_nothing_in_the_process():
    # every public name resolved: the library's modules are all imported, and none sets a variable or threads
    import subprocess
    import sys

    code = ("import json, os, torch\n"
            "before = dict(os.environ); threads = torch.get_num_threads()\n"
            "import hr\n"
            "for name in hr.__all__:\n"
            "    getattr(hr, name)\n"
            "print(json.dumps({'changed': sorted(k for k in set(before) | set(os.environ) if before.get(k) != os.environ.get(k)),"
            " 'threads': [threads, torch.get_num_threads()]}))\n")
    env = {k: v for k, v in os.environ.items() if k not in ("MKL_CBWR", "ATEN_CPU_CAPABILITY", "HR_NUMERICS")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["changed"] == [] and r["threads"][0] == r["threads"][1], r


def test_one_policy_type_goes_to_every_loop():
    # an SB3 model as it is, on both paths: the reference loop acts as SB3's deterministic predict, the batched
    # loop compiles it; hr's GRPO runs with grouped selection on both; a callable is refused by the batched loop
    from hr.controllers import make_model

    env = hr.make_env(30)
    sb3 = PPO("MultiInputPolicy", env, n_steps=32, batch_size=32, seed=2, verbose=0, policy_kwargs={"net_arch": [16]})
    sb3.learn(32)
    model = hr.CompiledWorldModel(lambda x: 0.02 * x[:, 3:6], inputs="position")
    given = hr.hybrid_rollout(hr.make_env(30), sb3, model, sync_interval=4, horizon=30, seed=5)
    wrapped = hr.hybrid_rollout(hr.make_env(30), lambda o: sb3.predict(o, deterministic=True)[0], model,
                                sync_interval=4, horizon=30, seed=5)
    np.testing.assert_array_equal(given.observed, wrapped.observed)
    fast = hr.fast_rollout([hr.make_env(30)], sb3, model, 4, 30, seeds=[5])
    np.testing.assert_allclose(fast.member(0).observed, given.observed, atol=2e-4)
    same = hr.fast_rollout([hr.make_env(30)], hr.CompiledPolicy.from_sb3(sb3), model, 4, 30, seeds=[5])
    np.testing.assert_array_equal(fast.observed, same.observed)
    grpo = make_model("grpo", {"n_steps": 32, "batch_size": 32}, seed=0)
    assert hr.hybrid_rollout(hr.make_env(30), grpo, model, sync_interval=4, horizon=30, seed=5).real.sum() == 8
    assert hr.fast_rollout([hr.make_env(30)], grpo, model, 4, 30, seeds=[5]).real.sum() == 8
    with pytest.raises(ValueError, match="^policy: the batched loop needs an SB3 model or an hr.CompiledPolicy"):
        hr.fast_rollout([hr.make_env(30)], lambda o: np.zeros(3), model, 4, 30, seeds=[5])
    with pytest.raises(ValueError, match="^policy: a compiled GRPO with grouped selection runs on the batched loop"):
        hr.hybrid_rollout(hr.make_env(30), hr.CompiledPolicy.from_sb3(grpo), model, sync_interval=4, horizon=30, seed=5)
