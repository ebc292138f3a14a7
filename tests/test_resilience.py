"""Kill and resume, two runs at once, determinism: the store survives and the tables repeat."""

import os
import signal
import subprocess
import sys
import time

import pandas as pd

from conftest import clean_env, run_all, tables
from hr.report import paths
from hr.report.store import verify


def _assert_same_tables(a, b):
    ta, tb = tables(a), tables(b)
    assert set(ta) == set(tb)
    for name in ta:
        pd.testing.assert_frame_equal(ta[name], tb[name], check_exact=False, rtol=1e-9, obj=name)


def _all_artifacts_intact(root):
    folders = [m.parent for m in (root / "data" / "smoke").glob("*/*/manifest.json")]
    assert folders and all(verify(f) is None for f in folders)
    return folders


def test_two_runs_with_the_same_seeds_give_identical_tables(smoke_reference, tmp_path):
    reference, _, _ = smoke_reference
    r = run_all(tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    _assert_same_tables(reference, tmp_path)


def test_a_run_killed_mid_stage_resumes_without_redoing_finished_work(smoke_reference, tmp_path):
    reference, _, _ = smoke_reference
    cmd = [sys.executable, str(paths.REPO_ROOT / "run_all.py"), "--profile", "smoke", "--output-root", str(tmp_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=clean_env(),
                            start_new_session=True)
    deadline = time.time() + 300
    sweeps = tmp_path / "data" / "smoke" / "sweeps"
    while time.time() < deadline and len(list(sweeps.glob("*/manifest.json"))) < 2:  # mid-way through training
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)  # the driver, the kernel and the workers, without warning
    proc.wait()
    finished = {m.parent.name: m.stat().st_mtime for m in (tmp_path / "data" / "smoke").glob("*/*/manifest.json")}
    assert finished, "the run was killed before any artifact was finished"
    r = run_all(tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    folders = _all_artifacts_intact(tmp_path)
    assert not [p for p in (tmp_path / "data" / "smoke").glob("*/.tmp-*")]  # no partial artifact left
    for name, mtime in finished.items():  # finished work was loaded, not redone
        matches = [f for f in folders if f.name == name]
        assert matches and (matches[0] / "manifest.json").stat().st_mtime == mtime
    _assert_same_tables(reference, tmp_path)


def test_two_runs_at_once_on_one_store(smoke_reference, tmp_path):
    reference, _, _ = smoke_reference
    cmd = [sys.executable, str(paths.REPO_ROOT / "run_all.py"), "--profile", "smoke", "--output-root", str(tmp_path),
           "-p", "run.workers=1"]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=clean_env())
             for _ in range(2)]
    outs = [p.communicate(timeout=900) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-2000:] for o in outs]
    folders = _all_artifacts_intact(tmp_path)
    assert len({f.name for f in folders}) == len(folders)  # each artifact built once, no duplicates
    _assert_same_tables(reference, tmp_path)
