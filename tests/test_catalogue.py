"""The fault and bad-input catalogue, one test (or parametrized set) per class of defect: nothing lost,
nothing silently wrong. Each bad input is refused in seconds with one line (exit 2 at the command line),
a damaged cache is rebuilt, no artifact is lost, no NaN is accepted, and a successful run prints no
traceback. (More of the same kind: tests/test_bad_inputs.py, tests/test_profiles.py.)"""

import json
import os
import signal
import subprocess
import sys
import time
import uuid

import numpy as np
import pandas as pd
import pytest

from conftest import clean_env, run_all
from hr import guards, rollout
from hr import world_model as wm
from hr.envs import make_env
from hr.guards import NonFiniteError
from hr.report import cli, housekeeping, paths, profiles, reference, scorecard
from hr.report.store import ArtifactMissing, Store, verify


def _one_line_exit_2(r):
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Traceback" not in r.stderr and r.stderr.startswith("run_all.py: error: ")


# --- 1. data loss ---------------------------------------------------------------------------------------


def _builder(calls, content="x", fail=False):
    def build(folder):
        calls.append(folder)
        if fail:
            raise RuntimeError("the rebuild failed")
        (folder / "payload.txt").write_text(content)

    return build


def test_force_keeps_the_old_artifact_until_its_rebuild_is_ready(tmp_path):
    calls = []
    old = Store(tmp_path).get("stage", "thing", {"n": 1}, _builder(calls, "old"))
    forced = Store(tmp_path, force_since=time.time() + 1)
    with pytest.raises(RuntimeError, match="the rebuild failed"):
        forced.get("stage", "thing", {"n": 1}, _builder(calls, fail=True))
    assert (old.path / "payload.txt").read_text() == "old" and verify(old.path) is None  # not lost
    new = forced.get("stage", "thing", {"n": 1}, _builder(calls, "new"))
    assert new.path == old.path and (new.path / "payload.txt").read_text() == "new"
    assert not [p for p in old.path.parent.iterdir() if p.name.startswith(".")]  # nothing set aside is left


def test_cache_only_never_removes_a_damaged_artifact(tmp_path):
    a = Store(tmp_path).get("stage", "thing", {"n": 1}, _builder([]))
    (a.path / "payload.txt").write_text("damaged!")
    with pytest.raises(ArtifactMissing, match=r"unusable at .* does not match|unusable at .*truncated"):
        Store(tmp_path, cache_only=True).get("stage", "thing", {"n": 1}, _builder([]))
    assert (a.path / "payload.txt").read_text() == "damaged!"  # left for inspection, not deleted
    (a.path / "payload.txt").write_text("x")  # intact again, but older than --force
    with pytest.raises(ArtifactMissing, match="older than --force"):
        Store(tmp_path, force_since=time.time() + 1, cache_only=True).get("stage", "thing", {"n": 1}, _builder([]))
    assert a.path.exists()


def test_cache_only_with_force_is_refused_before_anything_is_touched(smoke_reference, tmp_path):
    reference_root, _, _ = smoke_reference
    manifests = sorted((reference_root / "data" / "smoke").glob("*/*/manifest.json"))
    before = {m: m.stat().st_mtime for m in manifests}
    r = run_all(reference_root, "--force", "--only", "06", env={**clean_env(), "HR_CACHE_ONLY": "1"}, timeout=60)
    _one_line_exit_2(r)
    assert "--force: not with HR_CACHE_ONLY" in r.stderr
    assert {m: m.stat().st_mtime for m in manifests} == before and all(m.exists() for m in manifests)


# --- 2. non-finite numbers ------------------------------------------------------------------------------


@pytest.mark.parametrize("overrides, fragment", [
    ({"world_model.learning_rate": "1e999"}, "world_model.learning_rate: must be a finite number, got inf"),
    ({"world_model.learning_rate": float("nan")}, "world_model.learning_rate: must be a finite number, got nan"),
    ({"fidelity.taus": [0.01, float("inf")]}, "fidelity.taus: must be a finite number, got inf"),
    ({"world_model.epochs": "1e400"}, "world_model.epochs: expected int"),
    ({"world_model.epochs": 10**30}, "world_model.epochs: 1000000000000000000000000000000 is out of range"),
    ({"run.seed": 2**32}, "run.seed: must be a seed in [0, 2147483647]"),
    ({"ppo.final_seeds": [0, 2**40]}, "ppo.final_seeds: every entry must be a seed"),
    ({"evaluation.seed": 4_294_000_000}, "evaluation.seed: must be in [0, 10000000]"),
    ({"hybrid.sync_intervals": "[1,,5]"}, "hybrid.sync_intervals: empty entry in the list"),
])
def test_non_finite_and_out_of_range_settings_are_refused(overrides, fragment):
    with pytest.raises(profiles.ProfileError) as e:
        profiles.load("smoke", overrides)
    assert fragment in str(e.value) and "\n" not in str(e.value)


class _NanModel:
    """A world model whose prediction turns NaN at its ``at``-th call."""

    def __init__(self, at=1):
        self.calls, self.at = 0, at

    def predict_delta(self, state, action, velocity=None):
        self.calls += 1
        return np.full(3, np.nan) if self.calls >= self.at else np.zeros(3)


def _toward_goal(obs):
    return np.clip(10 * (obs["desired_goal"] - obs["achieved_goal"]), -1, 1)


def test_a_nan_prediction_stops_the_rollout_naming_step_and_quantity():
    env = make_env(20)
    with pytest.raises(NonFiniteError, match=r"^step 2: world-model state is not finite \(nan\)") as e:
        rollout.hybrid_rollout(env, _toward_goal, _NanModel(at=2), 5, 20, seed=0)
    assert "\n" not in str(e.value)
    with pytest.raises(NonFiniteError, match="world-model state is not finite"):
        rollout.drift(_toward_goal, _NanModel(at=1), trials=1, horizon=5, seed=0)
    with pytest.raises(NonFiniteError, match="goal distance is not finite"):
        rollout.sparse_reward(float("nan"))  # panda-gym scores a NaN distance 0.0, the best reward


def test_the_simulator_refuses_nan_and_a_poisoned_one_is_not_reused():
    env = make_env(10)
    env.reset(seed=0)
    with pytest.raises(NonFiniteError, match=r"^step 0: action is not finite"):
        env.step(np.array([np.nan, 0.0, 0.0], dtype=np.float32))
    obs, _ = env.reset(seed=0)  # refused before PyBullet saw it: still usable
    assert np.isfinite(obs["observation"]).all()
    env.step(np.zeros(3, dtype=np.float32))
    guards.poison(env, "step 3: the simulator's observation is not finite")
    with pytest.raises(NonFiniteError, match="cannot be reset back to a valid state"):
        env.reset(seed=0)


def test_the_fast_engine_refuses_a_nan_world_model():
    import torch as th

    from hr import engine, sync
    from hr.controllers import make_model

    model = wm.WorldModel((8,))
    with th.no_grad():
        model.net[-1].bias.fill_(float("nan"))
    compiled = engine.CompiledWorldModel(model)
    policy = engine.CompiledPolicy.from_sb3(make_model("ppo", {"n_steps": 64, "batch_size": 32}, seed=0), "ppo")
    envs = [make_env(30) for _ in range(2)]
    with pytest.raises(NonFiniteError, match=r"^step \d+: (the observed state|action)"):
        sync.fast_rollout(envs, policy, compiled, 5, 12, seeds=[0, 1])
    sync.fast_rollout(envs, policy, engine.CompiledWorldModel(wm.WorldModel((8,))), 5, 12, seeds=[0, 1])


def test_a_diverging_world_model_is_never_returned():
    from hr import datasets

    df = datasets.collect(_toward_goal, episodes=3, max_steps=10, seed=0, stop_on_success=False)
    with pytest.raises(NonFiniteError, match=r"world_model.fit: the training loss at epoch \d+ .* not finite"):
        wm.fit(df, hidden=(16,), epochs=5, batch_size=8, learning_rate=1e30, validation_fraction=0.3, seed=0)


# --- 3. the reference file ----------------------------------------------------------------------------


REF_TEXT = paths.PAPER_REFERENCE.read_text()


@pytest.mark.parametrize("edit, fragment", [
    (lambda t: t.replace("success_rate: 1.00, reward_mean: -1.680", "success_rate: high, reward_mean: -1.680", 1),
     r"controller_evaluation row 1: success_rate must be a finite number, got 'high'"),
    (lambda t: t.replace("keys: [controller, mode]", "keys: [controller, mode", 1), r"not valid YAML"),
    (lambda t: t.replace("{parameter: ppo.gamma, value: 0.98}", "{parameter: ppo.gama, value: 0.98}", 1),
     r"'ppo.gama' is not a profile parameter"),
    (lambda t: t.replace("depends_on: [datasets.episodes]", "depends_on: [datasets.episode]", 1),
     r"depends_on names 'datasets.episode'"),
    (lambda t: t.replace("  report: \"2. World models\"\n", "  report: \"World models\"\n", 1), r"report must name"),
    (lambda t: t.replace("reward_std: 0.859", "rewrd_mean: 0.859", 1), r"no scorecard rule matches 'rewrd_mean'"),
])
def test_reference_errors_name_the_file_and_the_line(edit, fragment):
    text = edit(REF_TEXT)
    assert text != REF_TEXT
    with pytest.raises(reference.ReferenceFileError, match=fragment) as e:
        reference.parse(text, "paper_reference.yaml")
    assert str(e.value).startswith("paper_reference.yaml:") and "\n" not in str(e.value)
    line = int(str(e.value).split(":")[1])
    assert 1 <= line <= len(text.splitlines())


def test_a_bad_reference_file_stops_the_driver_before_any_work(tmp_path, monkeypatch, capsys):
    bad = tmp_path / "paper_reference.yaml"
    bad.write_text(REF_TEXT.replace("episodes: 300, success_rate: 1.00", "episodes: 300, success_rate: [1]", 1))
    monkeypatch.setattr(paths, "PAPER_REFERENCE", bad)
    reference.load.cache_clear()
    try:
        with pytest.raises(SystemExit) as e:
            cli.main(["--profile", "smoke", "--output-root", str(tmp_path / "out")])
    finally:
        reference.load.cache_clear()
    err = capsys.readouterr().err
    assert e.value.code == 2 and f"{bad}:" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out" / "data").exists()


def test_the_scorecard_is_built_from_the_file_every_time(smoke_reference):
    root, _, _ = smoke_reference
    tables = root / "data" / "smoke" / "tables"
    cfg = profiles.load("paper")  # no budget cut: every number judged on its value
    ref = reference.parse(REF_TEXT)
    card = scorecard.build(ref, tables, cfg).set_index("quantity")
    q = "controller_evaluation: ppo deterministic episodes"
    mine = int(card.loc[q, "this_run"])
    assert card.loc[q, "verdict"] == "not reproduced"  # smoke runs a few episodes, the paper 300
    corrected = reference.parse(REF_TEXT.replace("mode: deterministic, episodes: 300", f"mode: deterministic, episodes: {mine}", 1))
    assert scorecard.build(corrected, tables, cfg).set_index("quantity").loc[q, "verdict"] == "reproduced"
    # an entry removed from the file: its measured table is a row that says so, nothing silently dropped
    removed = {k: v for k, v in ref.items() if k != "drift"}
    card2 = scorecard.build(removed, tables, cfg)
    row = card2[card2.entry == "drift"]
    assert len(row) == 1 and "has no entry 'drift'" in row.note.iloc[0]
    # an entry no section produces: its paper rows, each saying so
    extra = dict(ref, new_claim={**ref["drift"], "table": "new_claim_vs_paper"})
    rows = scorecard.build(extra, tables, cfg).query("entry == 'new_claim'")
    assert len(rows) == len(card[card.index.str.startswith("drift:")])
    assert rows.note.str.startswith("produced by no section").all() and (rows.verdict == "not comparable").all()


def test_every_stated_value_is_on_the_scorecard_with_a_reason(smoke_reference):
    root, _, _ = smoke_reference
    ref = reference.load()
    card = scorecard.build(ref, root / "data" / "smoke" / "tables", profiles.load("smoke"))
    stated = card[card.entry == "stated"]
    assert len(stated) == len(ref["stated"]) >= 60
    assert (card.note.str.len() > 0).all() and not (card.note == "not comparable").any()
    unmapped = stated[stated.note.str.startswith("carried by nothing")]
    assert len(unmapped) == sum("unmapped" in it for it in ref["stated"])
    code = stated[stated.quantity == "stated: success_threshold"].iloc[0]
    assert code.verdict == "reproduced" and "hr.envs:SUCCESS_THRESHOLD = 0.05" in code.note
    t5 = card[card.quantity.str.startswith("table5:")]
    assert t5.note.str.contains("T is not stated by the paper; this run reads T = ").all()
    grpo_wm = card[card.quantity.str.startswith("world_model_one_step: grpo")]
    assert grpo_wm.note.str.contains("GRPO's world model trains on").all()
    assert card.paper.map(lambda v: isinstance(v, str)).all()  # as the paper prints them
    assert not card.paper.str.contains(r"\.\d*0000$").any()  # no 300.000000
    assert (card.paper[card.quantity == "controller_evaluation: ppo deterministic success_rate"] == "1.00").all()


# --- 4. manifests of the wrong shape ------------------------------------------------------------------


@pytest.mark.parametrize("manifest", ["[]", "null", '"a string"', '{"key": "k"}', "{not json",
                                      "MISSING_BYTES", "MISSING_KEY", "NO_FILES", "FILES_A_LIST"])
def test_a_manifest_of_the_wrong_shape_is_rebuilt_not_a_crash(tmp_path, manifest):
    calls = []
    store = Store(tmp_path)
    a = store.get("stage", "thing", {"n": 1}, _builder(calls))
    m = json.loads((a.path / "manifest.json").read_text())
    if manifest == "MISSING_BYTES":
        del m["files"]["payload.txt"]["bytes"]
        manifest = json.dumps(m)
    elif manifest == "MISSING_KEY":
        del m["key"]
        manifest = json.dumps(m)
    elif manifest == "NO_FILES":
        m["files"] = {}
        (a.path / "payload.txt").unlink()
        manifest = json.dumps(m)
    elif manifest == "FILES_A_LIST":
        m["files"] = ["payload.txt"]
        manifest = json.dumps(m)
    (a.path / "manifest.json").write_text(manifest)
    problem = verify(a.path)
    assert problem and "\n" not in problem
    spec_key = a.key
    from hr.report.store import Spec
    assert store.lookup(Spec("stage", "thing", {"n": 1}, {})) is None  # --plan: "to build", no traceback
    b = store.get("stage", "thing", {"n": 1}, _builder(calls))
    assert len(calls) == 2 and b.key == spec_key and verify(b.path) is None


# --- 5. refusals: before any work, one line, exit 2 ------------------------------------------------------


@pytest.mark.parametrize("args, fragment", [
    (["--output-root", "/etc/passwd"], "--output-root: /etc/passwd is a file"),
    (["--output-root", "/proc/no/such"], "--output-root: cannot write under /proc/no/such"),
    (["--profile="], "--profile: empty value"),
    (["--show-profile="], "--show-profile: empty value"),
    (["--show-profile", "nope"], "profile: unknown profile 'nope'"),
    (["--only="], "--only: empty value"),
    (["--only", "01", "--only", "01"], "--only: '01' given twice"),
    (["--profile", "smoke", "--profile", "quick"], "--profile: given twice"),
    (["-p", "run.seed=1", "-p", "run.seed=2"], "-p: run.seed given more than once"),
    (["-p", "run.seed="], "run.seed: expected int"),
    (["-p", "run.seed=4294967296"], "run.seed: must be a seed"),
    (["-p", "world_model.learning_rate=1e999"], "world_model.learning_rate: must be a finite number"),
    (["--executor="], "--executor: empty value"),
    (["--executor", "dask"], "executor"),
    (["--bogus"], "unrecognized arguments: --bogus"),
])
def test_bad_flags_are_refused_on_one_line(tmp_path, args, fragment):
    root = tmp_path / "root"
    root.mkdir()
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, str(paths.REPO_ROOT / "run_all.py"), "--output-root", str(root), *args]
                       if "--output-root" not in args else [sys.executable, str(paths.REPO_ROOT / "run_all.py"), *args],
                       capture_output=True, text=True, timeout=60, env=clean_env())
    _one_line_exit_2(r)
    assert fragment in r.stderr, r.stderr
    assert time.perf_counter() - t0 < 30 and not any(root.iterdir())


# --- 6 and 7. output and litter: Ctrl-C, dead runs, failed copies ------------------------------------------


def test_ctrl_c_is_one_line_and_leaves_nothing_behind(tmp_path):
    from test_signals import MARK, _processes_with  # every process of the run carries the mark

    root = tmp_path / "root"
    tag = uuid.uuid4().hex
    proc = subprocess.Popen([sys.executable, str(paths.REPO_ROOT / "run_all.py"), "--profile", "smoke",
                             "--output-root", str(root)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**clean_env(), MARK: tag})
    try:
        deadline = time.time() + 120
        reports = root / "reports" / "smoke"
        while time.time() < deadline and not list(housekeeping.kernels_dir().glob(f"{proc.pid}-*")):
            time.sleep(0.2)
        time.sleep(3)  # the kernel is up and running the notebook
        proc.send_signal(signal.SIGINT)
        sent = time.time()
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err[-2000:]
        assert time.time() - sent < 3, time.time() - sent
        assert "Traceback" not in err and "KeyboardInterrupt" not in err
        assert [line for line in err.splitlines() if "interrupted" in line] == [err.strip().splitlines()[-1]]
        assert not list(reports.glob(".running-*")) and not list(reports.glob(".progress-*"))
        assert not list(housekeeping.kernels_dir().glob(f"{proc.pid}-*"))
        assert not list((root / "data" / "smoke").glob("*/.tmp-*"))
        assert _processes_with(f"{MARK}={tag}\0".encode()) == []  # the kernel and its pool workers too
    finally:
        for pid in _processes_with(f"{MARK}={tag}\0".encode()):
            os.kill(pid, signal.SIGKILL)
        proc.kill()
        proc.wait()


def test_a_later_run_cleans_what_dead_runs_left_and_spares_live_ones(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stage = tmp_path / "data" / "smoke" / "controllers"
    stage.mkdir(parents=True)
    litter = [stage / f".tmp-ppo-final-abc-{dead.pid}-0123abcd", stage / f".stale-ppo-final-abc-{dead.pid}-0123abcd",
              tmp_path / "reports" / f".running-{dead.pid}", tmp_path / "reports" / f".progress-{dead.pid}.jsonl",
              tmp_path / "data" / f".table.csv.{dead.pid}.0123abcd.part"]
    live = [stage / f".tmp-sac-final-abc-{os.getpid()}-0123abcd", stage / ".tmp-unknown-format"]
    for p in litter[:3] + live:
        p.mkdir(parents=True, exist_ok=True)
    for p in litter[3:]:
        p.write_text("")
    removed = housekeeping.clean([tmp_path / "data" / "smoke", tmp_path / "reports", tmp_path / "data"])
    assert sorted(removed) == sorted(litter) and all(p.exists() for p in live)


def test_a_failed_copy_is_removed_by_a_later_success(tmp_path):
    reports = tmp_path / "reports" / "smoke"
    reports.mkdir(parents=True)
    stale = reports / "failed-07_scorecard.ipynb"
    stale.write_text("{}")
    r = run_all(tmp_path, "--only", "07", "--no-report", timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert not stale.exists() and (reports / "07_scorecard.ipynb").exists()
    assert "Traceback" not in r.stderr


def test_store_notices_are_shown_once(tmp_path, monkeypatch, capsys):
    from hr.report import progress

    log = tmp_path / "progress.jsonl"
    log.write_text("")
    monkeypatch.setenv(progress.ENV, str(log))
    progress.notice("hr.report.store: rebuilding x: corrupt")
    assert capsys.readouterr().err == ""  # the driver prints it from the progress file, once
    assert len(log.read_text().splitlines()) == 1


# --- 8. library functions check their arguments -----------------------------------------------------------


@pytest.mark.parametrize("call, fragment", [
    (lambda: rollout.drift(_toward_goal, _NanModel(99), trials=0, horizon=5, seed=0), "trials: must be an integer >= 1"),
    (lambda: rollout.drift(_toward_goal, _NanModel(99), trials=1, horizon=-3, seed=0), "horizon: must be an integer >= 1"),
    (lambda: rollout.drift(_toward_goal, _NanModel(99), trials=1, horizon=5, seed=-1), "seed: must be an integer >= 0"),
    (lambda: rollout.imagination(_toward_goal, _NanModel(99), trials=1, horizons=[], seed=0), "horizons: need a non-empty"),
    (lambda: rollout.imagination(_toward_goal, _NanModel(99), trials=0, horizons=[5], seed=0), "trials: must be"),
    (lambda: rollout.imagination(_toward_goal, _NanModel(99), trials=1, horizons=[0, 5], seed=0), "horizons entry"),
    (lambda: wm.fit(pd.DataFrame(), (8,), 1, 8, 1e-3, validation_fraction=1.0, seed=0), "validation_fraction: must be in [0, 1)"),
    (lambda: wm.fit(pd.DataFrame(), (8,), 1, 0, 1e-3, validation_fraction=0.2, seed=0), "batch_size: must be an integer >= 1"),
    (lambda: wm.fit(pd.DataFrame(), (8,), 0, 8, 1e-3, validation_fraction=0.2, seed=0), "epochs: must be an integer >= 1"),
    (lambda: wm.fit(pd.DataFrame(), (), 1, 8, 1e-3, validation_fraction=0.2, seed=0), "hidden: need a non-empty"),
    (lambda: wm.fit(pd.DataFrame(), (8,), 1, 8, float("nan"), validation_fraction=0.2, seed=0), "learning_rate: must be a finite"),
])
def test_library_functions_refuse_bad_arguments_on_one_line(call, fragment):
    with pytest.raises(ValueError) as e:
        call()
    assert fragment in str(e.value) and "\n" not in str(e.value)


def test_engine_arguments_and_shapes():
    from hr import cost_model, engine

    costs = {"policy_ms": 0.1, "simulator_ms": 1.2, "world_model_ms": 0.05}
    for kwargs, fragment in [({"sync_interval": 0}, "sync_interval: must be an integer >= 1"),
                             ({"horizon": 0}, "horizon: must be an integer >= 1")]:
        with pytest.raises(ValueError, match=fragment):
            cost_model.implied_speedup(costs, **{"horizon": 100, "sync_interval": 10, **kwargs})
    with pytest.raises(ValueError, match="costs: needs world_model_ms"):
        cost_model.implied_speedup({"policy_ms": 0.1, "simulator_ms": 1.2}, 100, 10)
    with pytest.raises(ValueError, match=r"costs\['simulator_ms'\]: must be > 0"):
        cost_model.implied_speedup({**costs, "simulator_ms": 0.0}, 100, 10)
    model = wm.WorldModel((8,))
    compiled = engine.CompiledWorldModel(model)
    one = compiled.predict_delta(np.zeros(3), np.ones(3))
    assert one.shape == (3,)
    np.testing.assert_allclose(one, model.predict_delta(np.zeros(3), np.ones(3)), rtol=1e-5, atol=1e-6)
    assert compiled.predict_delta(np.zeros((4, 3)), np.ones((4, 3))).shape == (4, 3)
    with pytest.raises(ValueError, match=r"state, action: need matching"):
        compiled.predict_delta(np.zeros((4, 3)), np.ones(3))


# --- 9. a report that reads at a glance ---------------------------------------------------------------


def test_the_scorecard_opens_in_words_and_reads_by_section(smoke_reference):
    root, _, _ = smoke_reference
    card = pd.read_csv(root / "data" / "smoke" / "tables" / "scorecard.csv", dtype={"paper": str})
    text = scorecard.summary(card, profiles.load("smoke"))
    c = card.verdict.value_counts()
    assert f"**{len(card)} numbers and settings**" in text and f"**{c.get('reproduced', 0)} reproduced**" in text
    assert "Not comparable, by reason:" in text
    groups = scorecard.by_section(card)
    assert [g[0] for g in groups] == sorted(set(card.report_section))
    assert sum(len(g[2]) for g in groups) == len(card)
    html = (root / "reports" / "smoke" / "report.html").read_text()
    assert "numbers and settings</strong>" in html and "### " not in html
    assert "300.000000" not in html


def test_saved_models_with_nan_weights_are_refused(tmp_path):
    import torch as th

    from hr.controllers import load_model, make_model

    model = wm.WorldModel((8,))
    with th.no_grad():
        model.net[0].weight[0, 0] = float("nan")
    wm.save(model, tmp_path / "wm.pt")
    with pytest.raises(ValueError, match=r"world model file .*wm\.pt: 1 tensor\(s\) hold NaN") as e:
        wm.load(tmp_path / "wm.pt")
    assert "\n" not in str(e.value)
    ppo = make_model("ppo", {"n_steps": 64, "batch_size": 32}, seed=0)
    with th.no_grad():
        next(ppo.policy.parameters()).fill_(float("inf"))
    ppo.save(tmp_path / "ppo.zip")
    with pytest.raises(ValueError, match=r"controller file .*ppo\.zip: \d+ parameter tensor\(s\) hold NaN or infinite"):
        load_model("ppo", tmp_path / "ppo.zip")


def test_the_driver_leaves_the_environment_as_it_found_it(tmp_path, capsys):
    before = dict(os.environ)
    assert cli.main(["--profile", "smoke", "--plan", "--output-root", str(tmp_path)]) == 0
    assert "plan for profile smoke" in capsys.readouterr().out
    assert dict(os.environ) == before


def test_notebooks_run_two_at_a_time_and_the_scorecard_after_all_before_it(tmp_path, monkeypatch):
    import threading
    from pathlib import Path

    events, lock, live = [], threading.Lock(), []

    class Fake:  # stands for cli._Notebook: a thread that "executes" for a moment
        def __init__(self, nb, reports, profile, overrides):
            self.nb, self.error = nb, []
            with lock:
                live.append(nb.stem)
                events.append(("start", nb.stem, len(live)))
            self.thread = threading.Thread(target=self._run)
            self.thread.start()

        def _run(self):
            time.sleep({"01_a": 0.3, "02_b": 0.6}.get(self.nb.stem, 0.2))
            with lock:
                live.remove(self.nb.stem)
                events.append(("end", self.nb.stem, len(live)))

        def finish(self):
            return 0.0

    monkeypatch.setattr(cli, "_Notebook", Fake)
    progress = tmp_path / "p.jsonl"
    progress.write_text("")
    names = ["01_a", "02_b", "03_c", "07_scorecard", "08_d"]
    timed: list = []
    cli._execute_all([Path(f"{n}.ipynb") for n in names], tmp_path, "smoke", {}, progress, 0, [], timed, slots=2)
    starts = [e for e in events if e[0] == "start"]
    assert max(e[2] for e in starts) == 2 and sorted(t["section"] for t in timed) == names  # two at most, all ran
    order = [(kind, name) for kind, name, _ in events]
    before = [order.index(("end", n)) for n in names[:3]]
    assert order.index(("start", "07_scorecard")) > max(before)  # the scorecard waits for every notebook before it
    assert ("start", "02_b") in order[:2]  # the first two start together
    # 03_c ends (0.5 s) while 02_b still runs (0.6 s): the scorecard must wait, 08_d, after it, need not
    assert order.index(("start", "08_d")) < order.index(("end", "02_b")) < order.index(("start", "07_scorecard"))


def test_notebooks_start_longest_first_by_the_last_runs_times_and_the_scorecard_still_waits(tmp_path, monkeypatch):
    import threading
    from pathlib import Path

    from hr.report import costs

    # the last run's times, read back from the run_costs.csv costs.write wrote
    last = costs.table([], [{"section": n, "wall_s": w} for n, w in
                            (("01_a", 1.0), ("02_b", 3.0), ("03_c", 2.0), ("07_scorecard", 9.0), ("08_d", 5.0))])
    costs.write(tmp_path, tmp_path, last)
    previous = costs.notebook_seconds(tmp_path)
    assert previous == {"01_a": 1.0, "02_b": 3.0, "03_c": 2.0, "07_scorecard": 9.0, "08_d": 5.0}
    assert costs.notebook_seconds(tmp_path / "nowhere") == {}
    names = ["01_a", "02_b", "03_c", "07_scorecard", "08_d", "09_new"]
    nbs = [Path(f"{n}.ipynb") for n in names]
    assert [p.stem for p in cli.longest_first(nbs, previous)] == ["09_new", "07_scorecard", "08_d", "02_b", "03_c",
                                                                   "01_a"]
    assert cli.longest_first(nbs, {}) == nbs

    events, lock = [], threading.Lock()

    class Fake:  # stands for cli._Notebook
        def __init__(self, nb, reports, profile, overrides):
            self.nb, self.error = nb, []
            with lock:
                events.append(("start", nb.stem))
            self.thread = threading.Thread(target=self._run)
            self.thread.start()

        def _run(self):
            time.sleep(0.1)
            with lock:
                events.append(("end", self.nb.stem))

        def finish(self):
            return 0.0

    monkeypatch.setattr(cli, "_Notebook", Fake)
    progress = tmp_path / "p.jsonl"
    progress.write_text("")
    cli._execute_all(nbs, tmp_path, "smoke", {}, progress, 0, [], [], slots=2, previous=previous)
    starts = [n for kind, n in events if kind == "start"]
    assert starts[:2] == ["09_new", "08_d"]  # the scorecard, longest of all last time, may not start yet
    assert events.index(("start", "07_scorecard")) > max(events.index(("end", n)) for n in names[:3])
