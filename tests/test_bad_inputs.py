"""The bad-input catalogue: each a one-line error naming the problem, raised before expensive work, and
nothing already built is lost. (Profile values: tests/test_profiles.py; world-model files and NaN
datasets: tests/test_world_model.py; N, T and frame skip in the engine: tests/test_hybrid.py.)"""

import os
import zipfile

import pytest

from conftest import run_all
from hr.controllers import load_model, make_model
from hr.report import paths


@pytest.mark.parametrize("param, fragment", [
    ("hybrid.sync_intervals=[0, 5]", "hybrid.sync_intervals: every entry must be > 0"),
    ("hybrid.sync_intervals=[5, 10]", "hybrid.sync_intervals: must contain 1"),
    ("hybrid.success_horizons=[-100]", "hybrid.success_horizons: every entry must be > 0"),
    ("hybrid.frame_skips=[0, 1]", "hybrid.frame_skips: every entry must be > 0"),
    ("hybrid.timing_runs=two", "hybrid.timing_runs: expected int"),
    ("run.controllers=[ppo, ddpg]", "run.controllers: unknown 'ddpg'"),
    ("datasets.stop_on_success=maybe", "datasets.stop_on_success: expected bool"),
])
def test_bad_parameters_on_the_command_line(tmp_path, param, fragment):
    r = run_all(tmp_path, "-p", param, timeout=60)
    assert r.returncode == 2 and fragment in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_notebook_alone_with_a_missing_upstream_in_cache_only_mode(tmp_path):
    import papermill

    env_before = dict(os.environ)
    os.environ.update({"HR_CACHE_ONLY": "1", "HR_OUTPUT_ROOT": str(tmp_path), "HR_PROFILE": "smoke"})
    try:
        with pytest.raises(papermill.PapermillExecutionError) as e:
            papermill.execute_notebook(str(paths.NOTEBOOKS_DIR / "02_world_models.ipynb"), str(tmp_path / "out.ipynb"),
                                       kernel_manager_class="hr.report.kernel.CurrentEnvKernelManager",
                                       cwd=str(paths.NOTEBOOKS_DIR), progress_bar=False)
    finally:
        os.environ.clear()
        os.environ.update(env_before)
    assert e.value.ename == "ArtifactMissing"
    assert "controllers/" in e.value.evalue and "not in the cache" in e.value.evalue
    assert "\n" not in e.value.evalue
    assert not list((tmp_path / "data").glob("smoke/*/*/manifest.json"))


def test_a_corrupted_controller_zip_is_a_clear_error(tmp_path):
    path = tmp_path / "model.zip"
    make_model("ppo", {"n_steps": 64, "batch_size": 32}, seed=0).save(path)
    load_model("ppo", path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # truncated
    with pytest.raises(ValueError, match=r"controller file .*model\.zip: cannot be loaded as ppo") as e:
        load_model("ppo", path)
    assert "\n" not in str(e.value)
    junk = tmp_path / "junk.zip"
    with zipfile.ZipFile(junk, "w") as z:
        z.writestr("data", "not a model")
    with pytest.raises(ValueError, match="cannot be loaded as sac"):
        load_model("sac", junk)


def test_a_corrupted_cached_controller_is_rebuilt_not_loaded(smoke_reference, tmp_path):
    """Damage a cached controller zip in a copy of the reference store: the next run detects it by its
    sha256 and rebuilds that controller; everything else is loaded."""
    import shutil

    reference, _, _ = smoke_reference
    root = tmp_path / "copy"
    shutil.copytree(reference, root)
    victim = next((root / "data" / "smoke" / "controllers").glob("ppo-final-*"))
    (victim / "model.zip").write_bytes(b"garbage")
    others = {m: m.stat().st_mtime for m in (root / "data" / "smoke").glob("sweeps/*/manifest.json")}
    r = run_all(root, "--only", "01")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "rebuilding controllers/ppo-final" in r.stderr and "truncated" in r.stderr
    assert load_model("ppo", victim / "model.zip") is not None
    assert all(m.stat().st_mtime == t for m, t in others.items())


def test_a_bad_simulator_step_for_the_plan_is_refused_before_any_work(tmp_path):
    from conftest import clean_env

    r = run_all(tmp_path, env={**clean_env(), "HR_SIMULATOR_STEP_S": "-1"}, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "HR_SIMULATOR_STEP_S: a positive number of seconds, got '-1'" in r.stderr
    assert not any(tmp_path.iterdir())


def test_a_bad_compute_probe_for_the_plan_is_refused_before_any_work(tmp_path):
    from conftest import clean_env

    r = run_all(tmp_path, env={**clean_env(), "HR_COMPUTE_UNIT_S": "nan"}, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "HR_COMPUTE_UNIT_S: a positive number of seconds, got 'nan'" in r.stderr
    assert not any(tmp_path.iterdir())
