"""One executor interface: the local pool (default) and Ray give the same results for the same seeds."""

import importlib.util
from pathlib import Path

import pandas as pd
import pytest

from conftest import clean_env, run_all, tables
from hr.executor import check_executor, map_trials


def _square(x):
    return x * x


def test_local_pool_keeps_job_order_and_uses_the_cache_shortcut():
    assert map_trials(_square, list(range(7)), workers=2) == [x * x for x in range(7)]
    seen = []
    out = map_trials(_square, [1, 2, 3], workers=2, cached=lambda j: seen.append(j) or (j * 100 if j != 2 else None))
    assert out == [100, 4, 300] and seen == [1, 2, 3]


def test_unknown_or_missing_executor_is_refused():
    with pytest.raises(ValueError, match="--executor: unknown 'dask'; allowed: local, ray"):
        check_executor("dask")
    r = run_all(Path("/nonexistent-never-created"), "--executor", "dask", timeout=60)
    assert r.returncode == 2 and "--executor: unknown 'dask'" in r.stderr


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is not installed (pip install -e .[ray])")
def test_ray_sweep_gives_the_same_tables_as_the_local_pool(smoke_reference, tmp_path):
    reference, _, _ = smoke_reference
    env = {**clean_env(), "RAY_ENABLE_UV_RUN_RUNTIME_ENV": "0"}
    r = run_all(tmp_path, "--executor", "ray", "--only", "01", env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    ours, ref = tables(tmp_path), tables(reference)
    for name in ("ppo_sweep", "sac_sweep", "controller_evaluation", "grpo_penalty_probe"):
        pd.testing.assert_frame_equal(ours[name], ref[name], obj=name)
