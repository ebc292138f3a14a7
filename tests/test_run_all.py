"""The whole driver on the smoke profile, into a temporary folder: the report holds every table and figure."""

import json
import re
import time

import pandas as pd
import pytest

from conftest import clean_env, run_all
from hr.report import paths

EXPECTED_TABLES = {"controller_training", "controller_seeds", "controller_seed_summary", "controller_gate", "ppo_sweep",
                   "ppo_sweep_vs_paper", "sac_sweep", "sac_sweep_vs_paper",
                   "controller_checkpoints", "grpo_penalty_probe", "controller_evaluation",
                   "controller_evaluation_vs_paper",
                   "world_model_datasets", "world_model_datasets_vs_paper", "table1_model_configuration",
                   "world_model_one_step", "world_model_one_step_vs_paper", "world_model_one_step_filters", "drift",
                   "drift_crossings", "drift_vs_paper", "imagination", "imagination_vs_paper",
                   "world_model_one_step_markov", "step_cost", "step_cost_vs_paper", "hybrid_runtime",
                   "hybrid_runtime_vs_paper", "hybrid_speedup_vs_implied", "hybrid_success", "table5", "table5_vs_paper",
                   "hybrid_reward_vs_paper", "frame_skip", "frame_skip_vs_paper", "table2", "table2_vs_paper",
                   "hybrid_statistics", "hybrid_statistics_vs_paper",
                   "engine_speedup", "engine_costs", "engine_targets", "engine_accuracy",
                   "table3_metrics", "table4_stages", "scorecard", "scorecard_counts", "scorecard_tolerances",
                   "paper_inconsistencies", "fidelity", "fidelity_dominating", "fidelity_goal", "fidelity_ik",
                   "fidelity_drift_markov", "hybrid_training", "hybrid_training_gains", "hybrid_training_misled",
                   "hybrid_training_refresh", "contact_keeps_up_to", "contact_controllers", "contact_one_step", "contact_candidates",
                   "contact_one_step_object",
                   "contact_hybrid", "contact_paths"}
EXPECTED_FIGURES = {"ppo_sweep_heatmap", "sac_sweep_heatmap", "controller_checkpoints", "grpo_penalty_probe",
                    "controller_evaluation", "world_model_loss", "fig3_one_step_ppo", "fig4_one_step_sac",
                    "fig5_one_step_grpo", "fig9_drift_ppo", "fig10_drift_sac", "fig11_drift_grpo",
                    "fig6_imagination_H5", "fig12_runtime_vs_interval", "fig13_success_vs_interval",
                    "fig14_runtime_vs_success_ppo", "fig15_runtime_vs_success_sac", "fig16_runtime_vs_success_grpo",
                    "frame_skip", "engine_speedup", "engine_throughput", "fig1_framework", "fig2_synchronization",
                    "trajectories_ppo", "trajectories_sac", "trajectories_grpo", "final_distance_distribution",
                    "fidelity_frontier", "hybrid_training_ppo", "hybrid_training_sac",
                    "contact_drift", "contact_success"}


def test_report_holds_every_table_and_figure(smoke_reference):
    root, r, _ = smoke_reference
    assert r.returncode == 0, r.stderr[-3000:]
    report = root / "reports" / "smoke" / "report.html"
    assert r.stdout.strip().splitlines()[-1] == str(report)  # the report's path is printed last
    html = report.read_text()
    tables = {p.stem for p in (root / "data" / "smoke" / "tables").glob("*.csv")}
    figures = {p.stem for p in (root / "figures" / "smoke").glob("*.png")}
    assert EXPECTED_TABLES <= tables and EXPECTED_FIGURES <= figures
    for name in tables | figures:
        assert f"`{name}`" in html or f"<code>{name}</code>" in html, name
    assert html.count('src="data:image/png;base64,') >= len(figures)
    assert not re.search(r'<script[^>]+src="https?://', html)  # self-contained
    for key in ("profile", "git revision", "Package versions", "Contents"):
        assert key in html
    anchors = set(re.findall(r'id="([^"]+)"', html))
    links = re.findall(r'<ul class="hr-toc">(.*?)</ul>', html, re.S)[0]
    targets = re.findall(r'href="#([^"]+)"', links)
    assert targets and all(t in anchors for t in targets)


def test_controller_evaluation_table_has_the_protocols_rows(smoke_reference):
    root, r, _ = smoke_reference
    df = pd.read_csv(root / "data" / "smoke" / "tables" / "controller_evaluation.csv")
    assert list(df.columns[:9]) == ["controller", "mode", "seed", "episodes", "success_rate", "reward_mean",
                                    "reward_std", "length_mean", "length_std"]
    rows = set(zip(df.controller, df["mode"]))
    assert {("ppo", "deterministic"), ("sac", "deterministic"), ("grpo", "deterministic"), ("grpo", "grouped"),
            ("grpo_untrained", "grouped")} <= rows
    assert (df.episodes == 5).all() and df.success_rate.between(0, 1).all()


def test_the_build_phase_builds_every_artifact_before_the_notebooks(smoke_reference):
    """run_all.py builds every stage side by side first; the notebooks only load (run_costs.csv says so)."""
    root, _, _ = smoke_reference
    costs = pd.read_csv(root / "first_run_costs.csv")  # the cold run's (conftest keeps it)
    phase = costs[costs.stage == "build phase"]
    assert len(phase) == 1
    manifests = list((root / "data" / "smoke").glob("*/*/manifest.json"))
    assert int(phase.artifacts_built.iloc[0]) == len(manifests) > 0
    stages = costs[~costs.stage.isin(["build phase", "notebook"])]
    assert stages.artifacts_built.sum() == len(manifests)  # each built once, by one stage
    assert float(phase.cpu_s.iloc[0]) == pytest.approx(pd.to_numeric(stages.cpu_s).sum(), rel=1e-3)


def test_every_artifact_has_a_manifest_and_a_rerun_reuses_them(smoke_reference):
    root, _, first_wall = smoke_reference
    manifests = sorted((root / "data" / "smoke").glob("*/*/manifest.json"))
    assert manifests
    before = {p: json.loads(p.read_text())["created_unix"] for p in manifests}
    t0 = time.perf_counter()
    r = run_all(root)
    assert r.returncode == 0, r.stderr[-3000:]
    after = {p: json.loads(p.read_text())["created_unix"] for p in manifests}
    assert before == after  # nothing rebuilt
    assert sorted((root / "data" / "smoke").glob("*/*/manifest.json")) == manifests
    assert time.perf_counter() - t0 < first_wall


def test_a_failing_notebook_stops_the_run_and_keeps_the_previous_report(smoke_reference, tmp_path):
    root, _, _ = smoke_reference
    report = root / "reports" / "smoke" / "report.html"
    before = report.read_bytes()
    # a run whose notebook fails: an untrainable controller file in the cache-only mode
    r = run_all(root, "-p", "run.seed=12345", env={**clean_env(), "HR_CACHE_ONLY": "1"})
    assert r.returncode == 1
    assert "FAILED" in r.stderr and "failed-01_controllers.ipynb" in r.stderr
    assert "not in the cache" in r.stderr
    failed = root / "reports" / "smoke" / "failed-01_controllers.ipynb"  # the executed copy, with the error
    assert "not in the cache" in failed.read_text()
    assert report.read_bytes() == before



def test_plan_shows_every_stage_cached_after_a_run(smoke_reference):
    root, _, _ = smoke_reference
    r = run_all(root, "--plan", timeout=60)
    assert r.returncode == 0, r.stderr
    rows = [line for line in r.stdout.splitlines() if line.startswith(("01_", "02_", "03_")) and "core-hours" not in line
            and len(line.split()) >= 5]
    assert rows and all(line.split()[2] == "yes" for line in rows)


def test_plan_of_the_paper_profile_is_fast_and_costs_everything(tmp_path):
    t0 = time.perf_counter()
    r = run_all(tmp_path, "--plan", timeout=60, profile="paper")
    assert r.returncode == 0, r.stderr
    assert time.perf_counter() - t0 < 20
    assert "total:" in r.stdout and " no " in r.stdout and " yes " not in r.stdout
    assert not (tmp_path / "data").exists()  # planning builds nothing


def test_every_table_loads_with_one_type_per_column(smoke_reference):
    """pandas.read_csv on every table: no column mixes numbers with text (a reason lives in ``<column>_text``
    beside its number, hr.report.page.typed), and an empty cell is a number whose row says why (its
    ``_text``, or the row's note or reason), never an unexplained gap (issue 12, issue 39)."""
    from hr.report.page import AS_PRINTED, TEXT_SUFFIX

    root, _, _ = smoke_reference
    tables = sorted((root / "data" / "smoke" / "tables").rglob("*.csv"))
    assert len(tables) > 60
    mixed, unexplained, numeric = {}, {}, 0
    for p in tables:
        df = pd.read_csv(p)
        for c in df.columns:
            if c in AS_PRINTED:
                continue
            present = df[c].dropna()
            is_number = pd.to_numeric(present.astype(str), errors="coerce").notna()
            if is_number.any() and not is_number.all():
                mixed.setdefault(p.stem, []).append(c)
            numeric += bool(pd.api.types.is_numeric_dtype(df[c]) and len(present))
            if c.endswith(TEXT_SUFFIX) or not df[c].isna().any():
                continue
            why = pd.Series(False, index=df.index)
            for col in (c + TEXT_SUFFIX, "note", "reason"):
                if col in df:
                    why |= df[col].fillna("").astype(str).ne("")
            if (df[c].isna() & ~why).any():
                unexplained.setdefault(p.stem, []).append(c)
    assert not mixed, mixed
    assert not unexplained, unexplained
    assert numeric > 200  # the numeric columns read as numbers
    costs = pd.read_csv(root / "first_run_costs.csv")  # the cold run's (conftest keeps it)
    assert costs.cpu_s.sum() > 0 and pd.api.types.is_float_dtype(costs.cpu_s)


def test_a_rerun_that_changes_nothing_does_nothing(smoke_reference):
    """Every notebook's inputs unchanged: no build phase, no kernel, the executed copies and the report kept
    byte for byte (hr.report.freshness)."""
    root, _, _ = smoke_reference
    reports = root / "reports" / "smoke"
    r = run_all(root)  # the first rerun may re-execute what an earlier test changed
    assert r.returncode == 0, r.stderr[-3000:]
    def state():
        return {p.name: p.read_bytes() for p in [*reports.glob("*.ipynb"), reports / "report.html"]}

    before = state()
    r = run_all(root)
    assert r.returncode == 0, r.stderr[-3000:]
    count = len(list(paths.NOTEBOOKS_DIR.glob("[0-9][0-9]_*.ipynb")))
    assert f"nothing changed since the last run: {count} executed notebook(s) kept, nothing built" in r.stdout
    assert "running" not in r.stdout and "[build]" not in r.stdout
    assert state() == before
    assert r.stdout.strip().splitlines()[-1] == str(reports / "report.html")


def test_force_and_a_changed_artifact_execute_again_what_they_touch(smoke_reference, tmp_path):
    """--force runs the notebook however current; a rebuilt artifact makes the notebooks stale (every one: the
    driver does not track which artifact a notebook reads), and the next rerun does nothing again."""
    import shutil

    src, _, _ = smoke_reference
    root = tmp_path / "copy"
    shutil.copytree(src, root)
    assert "nothing changed" in run_all(root, "--only", "07").stdout
    r = run_all(root, "--only", "07", "--force")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "[07_scorecard] running" in r.stdout
    decide = next((root / "data" / "smoke" / "contact_decision").glob("push-decide-*"))
    shutil.rmtree(decide)  # an artifact gone: its stage builds it again, and what reads the store is stale
    r = run_all(root, "--only", "09")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "[09_contact] running" in r.stdout and decide.exists()
    assert "nothing changed" in run_all(root, "--only", "09").stdout


def test_a_changed_notebook_or_parameter_is_stale(tmp_path):
    from hr.report import freshness

    nb = tmp_path / "01_x.ipynb"
    nb.write_text("{}")
    (tmp_path / "data").mkdir()
    check = freshness.Checker("smoke", {}, tmp_path / "data", tmp_path / "tables", tmp_path / "reports")
    executed = tmp_path / "reports" / nb.name
    executed.parent.mkdir()
    executed.write_text("executed")
    freshness.record(executed, check.print_of(nb))
    assert check.stale([nb]) == []
    nb.write_text("{ }")
    assert check.stale([nb]) == [nb]
    nb.write_text("{}")
    assert check.stale([nb]) == []
    assert freshness.Checker("smoke", {"a": 1}, tmp_path / "data", tmp_path / "tables", tmp_path / "reports").stale([nb]) == [nb]
    freshness.forget(executed)
    assert check.stale([nb]) == [nb]
