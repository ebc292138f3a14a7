"""Shared fixtures: one reference smoke run of the whole driver, reused by the driver, resilience and
browser tests."""

import os
import subprocess
import sys
import time
from pathlib import Path

from hr import numerics

numerics.use()  # the report's numerical setting, as its driver, kernels and workers have it: before torch loads

import pandas as pd  # noqa: E402
import pytest  # noqa: E402
import torch as th  # noqa: E402

from hr import world_model as wm  # noqa: E402
from hr.controllers import make_model  # noqa: E402
from hr.report import paths  # noqa: E402
from hr.report.compare import TIMED_TABLES, untimed  # noqa: E402 (one place for the timing rules)


def run_all(root: Path, *args: str, env: dict | None = None, timeout: float = 900, profile: str = "smoke"
            ) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(paths.REPO_ROOT / "run_all.py"), "--profile", profile,
                           "--output-root", str(root), *args], capture_output=True, text=True, timeout=timeout,
                          env=env if env is not None else clean_env())


def clean_env() -> dict:
    return {k: v for k, v in os.environ.items() if not k.startswith("HR_")}


def tables(root: Path) -> dict[str, pd.DataFrame]:
    """Every table of a run with its timing columns and rows left out."""
    return {p.stem: untimed(pd.read_csv(p)) for p in sorted((root / "data" / "smoke" / "tables").glob("*.csv"))
            if p.stem not in TIMED_TABLES}


@pytest.fixture(scope="session")
def smoke_reference(tmp_path_factory):
    root = tmp_path_factory.mktemp("reference")
    t0 = time.perf_counter()
    r = run_all(root)
    assert r.returncode == 0, r.stderr[-4000:]
    wall = time.perf_counter() - t0
    costs = root / "data" / "smoke" / "tables" / "run_costs.csv"  # kept: later tests run again into this root
    (root / "first_run_costs.csv").write_bytes(costs.read_bytes())
    return root, r, wall


# --- helpers shared by the engine and sync tests ---------------------------------------------------------

HYPER = {"ppo": {"n_steps": 64, "batch_size": 32}, "sac": {"buffer_size": 1000, "learning_starts": 10},
         "grpo": {"n_steps": 64, "batch_size": 32, "action_penalty": 0.01}}


def scaled_model(algo: str, action_scale: float, hidden_scale: float):
    """An untrained SB3 model whose weights are scaled up so that its actions span the action range (SB3
    starts the action layer at gain 0.01)."""
    th.manual_seed(0)
    model = make_model(algo, HYPER[algo], seed=0)
    with th.no_grad():
        for name, p in model.policy.named_parameters():
            p.mul_(action_scale if name.startswith(("action_net", "actor.mu")) else hidden_scale)
    return model


def random_world_model(inputs: str = "position", seed: int = 0) -> wm.WorldModel:
    th.manual_seed(seed)
    model = wm.WorldModel((64, 64), inputs=inputs)
    with th.no_grad():
        model.input_mean.uniform_(-0.2, 0.2)
        model.input_std.uniform_(0.1, 0.5)
        for p in model.net.parameters():
            p.mul_(0.3)
    return model.eval()
