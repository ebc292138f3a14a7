"""Shared fixtures: one reference smoke run of the whole driver, reused by the driver, resilience and
browser tests."""

import os
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from hr import paths
from hr.compare import TIMED_TABLES, untimed  # one place for the timing rules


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
    return root, r, time.perf_counter() - t0
