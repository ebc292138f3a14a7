import subprocess
import sys
import time

import pytest

from hr.report import paths, profiles
from hr.report.profiles import ProfileError


def test_every_profile_loads_and_differs_where_documented():
    smoke, quick, paper = (profiles.load(n) for n in profiles.PROFILE_NAMES)
    assert smoke.ppo.final_timesteps < quick.ppo.final_timesteps < paper.ppo.final_timesteps


def test_paper_profile_is_the_papers_protocol():
    p = profiles.load("paper")
    assert p.ppo.sweep_timesteps == p.sac.sweep_timesteps == 200_000
    assert p.ppo.final_timesteps == p.sac.final_timesteps == 500_000
    assert p.grpo.final_timesteps == 100_000
    assert p.evaluation.episodes == 300
    assert p.ppo.sweep_learning_rates == p.sac.sweep_learning_rates == (1e-4, 3e-4, 1e-3)
    assert p.ppo.sweep_gammas == p.sac.sweep_gammas == (0.95, 0.98, 0.99)
    assert p.ppo.sweep_n_steps == (1024, 2048, 4096)
    assert p.sac.sweep_batch_sizes == (128, 256, 512)
    assert (p.ppo.learning_rate, p.ppo.gamma, p.ppo.n_steps) == (3e-4, 0.98, 1024)
    assert (p.sac.learning_rate, p.sac.gamma, p.sac.batch_size) == (1e-3, 0.98, 256)
    g = p.grpo
    assert (g.group_size, g.top_k, g.gamma, g.gae_lambda, g.ent_coef, g.clip_range, g.vf_coef) == (
        16, 3, 0.98, 0.95, 0.01, 0.2, 0.5)
    assert (g.eval_freq, g.eval_episodes, g.step_scale) == (10_000, 25, 0.05)


def test_quick_profile_budgets_reach_the_measured_convergence_points():
    q = profiles.load("quick")
    assert q.ppo.final_timesteps >= 60_000 and q.sac.final_timesteps >= 12_000
    assert q.evaluation.episodes == 300


def test_overrides_parse_strings_and_values():
    p = profiles.load("smoke", {"ppo.learning_rate": "1e-4", "ppo.sweep_gammas": "[0.9, 0.99]",
                                "sac.final_timesteps": "1e3", "run.controllers": "ppo,sac"})
    assert p.ppo.learning_rate == 1e-4
    assert p.ppo.sweep_gammas == (0.9, 0.99)
    assert p.sac.final_timesteps == 1000
    assert p.run.controllers == ("ppo", "sac")
    assert profiles.load("smoke", {"ppo.gamma": 0.9}).ppo.gamma == 0.9


def test_describe_round_trips_through_overrides():
    p = profiles.load("quick")
    lines = p.describe().splitlines()
    assert lines[0] == "profile = quick"
    pairs = dict(profiles.parse_assignment(line) for line in lines[1:])
    assert profiles.load("smoke", pairs).as_dict() == p.as_dict()


@pytest.mark.parametrize("overrides, fragment", [
    ({"no_such_parameter": 1}, "no_such_parameter: unknown parameter"),
    ({"final_timesteps": 1}, "did you mean"),
    ({"ppo.final_timesteps": -5}, "ppo.final_timesteps: must be > 0"),
    ({"sac.final_timesteps": 0}, "sac.final_timesteps: must be > 0"),
    ({"ppo.final_timesteps": "abc"}, "ppo.final_timesteps: expected int"),
    ({"ppo.final_timesteps": 1.5}, "ppo.final_timesteps: expected int"),
    ({"ppo.learning_rate": "fast"}, "ppo.learning_rate: expected float"),
    ({"ppo.sweep_gammas": "[]"}, "ppo.sweep_gammas: must not be empty"),
    ({"ppo.sweep_gammas": "[0.9, 1.5]"}, "ppo.sweep_gammas: every entry must be in (0, 1]"),
    ({"run.controllers": "ppo,dqn"}, "run.controllers: unknown 'dqn'; allowed: ppo, sac, grpo"),
    ({"grpo.top_k": 20}, "grpo.top_k: must be <= grpo.group_size"),
])
def test_bad_values_are_refused_with_one_line_naming_the_parameter(overrides, fragment):
    with pytest.raises(ProfileError) as e:
        profiles.load("smoke", overrides)
    assert fragment in str(e.value)
    assert "\n" not in str(e.value)


def test_unknown_profile():
    with pytest.raises(ProfileError, match=r"^profile: unknown profile 'nosuch'; allowed: smoke, quick, paper$"):
        profiles.load("nosuch")


@pytest.mark.parametrize("args, fragment", [
    (["--profile", "nosuch"], "unknown profile 'nosuch'"),
    (["-p", "no_such_parameter=1"], "no_such_parameter: unknown parameter"),
    (["-p", "ppo.final_timesteps=-1"], "ppo.final_timesteps: must be > 0"),
    (["--only", "99_nothing"], "--only"),
])
def test_run_all_refuses_bad_input_fast_and_touches_nothing(tmp_path, args, fragment):
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, str(paths.REPO_ROOT / "run_all.py"), "--output-root", str(tmp_path), *args],
                       capture_output=True, text=True, timeout=60)
    assert time.perf_counter() - t0 < 30
    assert r.returncode == 2
    assert fragment in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []  # nothing created, nothing cached touched


def test_show_profile_prints_every_parameter():
    r = subprocess.run([sys.executable, str(paths.REPO_ROOT / "run_all.py"), "--show-profile", "paper"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0
    names = [line.split(" = ")[0] for line in r.stdout.strip().splitlines()]
    assert names[1:] == [k for k, _ in profiles.load("paper").items()]
    assert "ppo.final_timesteps = 500000" in r.stdout
