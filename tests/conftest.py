"""Shared fixtures: one reference smoke run of the whole driver, reused by the driver, resilience and
browser tests."""

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from hr import paths

# Columns and rows that measure time on this machine; everything else must repeat exactly for a seed.
TIMING = re.compile(r"wall|_ms|^ms_|runtime|speedup|welch|implied|simulator_over|per_s")
# Tables whose rows are chosen by measured speedups (which configuration is fastest or dominates), or
# count verdicts that include speedups.
TIMED_TABLES = {"fidelity_goal", "fidelity_dominating", "scorecard_counts"}


def run_all(root: Path, *args: str, env: dict | None = None, timeout: float = 900, profile: str = "smoke"
            ) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(paths.REPO_ROOT / "run_all.py"), "--profile", profile,
                           "--output-root", str(root), *args], capture_output=True, text=True, timeout=timeout,
                          env=env if env is not None else clean_env())


def clean_env() -> dict:
    return {k: v for k, v in os.environ.items() if not k.startswith("HR_")}


def tables(root: Path) -> dict[str, pd.DataFrame]:
    """Every table of a run with its timing columns and rows left out."""
    out = {}
    for p in sorted((root / "data" / "smoke" / "tables").glob("*.csv")):
        if p.stem in TIMED_TABLES:
            continue
        df = pd.read_csv(p)
        df = df[[c for c in df.columns if not TIMING.search(c)]]
        text = df.select_dtypes(include="object")
        if len(text.columns):
            df = df[~text.apply(lambda col: col.astype(str).str.contains(TIMING)).any(axis=1)]
        out[p.stem] = df.reset_index(drop=True)
    return out


@pytest.fixture(scope="session")
def smoke_reference(tmp_path_factory):
    root = tmp_path_factory.mktemp("reference")
    t0 = time.perf_counter()
    r = run_all(root)
    assert r.returncode == 0, r.stderr[-4000:]
    return root, r, time.perf_counter() - t0
