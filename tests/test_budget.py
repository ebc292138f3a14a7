"""The default run's budget (issue 21): where the time goes, no work done twice, the fast path where it
gives the same numbers, and questions decided at their own margin."""

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from conftest import random_world_model, scaled_model
from hr import engine, sync
from hr.envs import make_env
from hr.report import costs
from hr.report.sections import engine as engine_section
from hr.report.sections import fidelity
from hr.report.sections import fidelity as fidelity_section
from hr.report.sections import hybrid as hybrid_section


def _line(section, stage, built, loaded, wall, cpu, plan):
    return {"section": section, "stage": stage, "artifacts_built": built, "artifacts_loaded": loaded,
            "wall_s": wall, "cpu_s": cpu, "build_wall_s": wall, "plan_core_s": plan, "plan_wall_s": plan, "workers": 2}


def test_run_costs_has_a_row_per_stage_and_per_notebook():
    lines = [_line("01_controllers", "controllers", 3, 0, 100.0, 190.0, 150.0),
             _line("02_world_models", "datasets", 2, 0, 10.0, 19.0, 8.0),
             _line("03_hybrid_rollout", "controllers", 0, 3, 0.5, 0.0, 0.0)]  # an upstream stage, loaded
    df = costs.table(lines, [{"section": "01_controllers", "wall_s": 120.0}])
    assert list(df.columns) == costs.COLUMNS
    stages = df[df.stage != "notebook"]
    assert len(stages) == 3 and stages.artifacts_built.sum() == 5
    assert stages.measured_over_plan.iloc[0] == pytest.approx(190 / 150)  # CPU s over --plan's core-s
    assert stages.measured_over_plan.iloc[2] == costs.NO_RATIO  # nothing built, no estimate: no ratio, not 0
    nb = df[df.stage == "notebook"].iloc[0]
    assert nb.wall_s == 120.0 and nb.artifacts_built == 3


def test_the_build_phase_row_is_wall_over_the_schedule_and_a_stage_it_built_merges_with_its_notebook_load(tmp_path):
    phase = {**_line("all", costs.BUILD_PHASE, 5, 0, 60.0, 110.0, 100.0), "plan_wall_s": 50.0}
    built = _line("01_controllers", "controllers", 5, 0, 55.0, 110.0, 100.0)
    again = _line("01_controllers", "controllers", 0, 5, 0.4, 0.0, 0.0)  # the notebook's call then loads them
    df = costs.table([built, phase, again], [{"section": "01_controllers", "wall_s": 3.0}])
    stage = df[df.stage == "controllers"].iloc[0]
    assert (stage.artifacts_built, stage.artifacts_loaded) == (5, 0)  # one row: built once, not also "loaded"
    assert stage.wall_s == pytest.approx(55.4) and stage.measured_over_plan == pytest.approx(1.1)
    row = df[df.stage == costs.BUILD_PHASE].iloc[0]
    assert row.measured_over_plan == pytest.approx(60.0 / 50.0)  # wall over the schedule's wall, not CPU / core-s
    costs.write(tmp_path, tmp_path, df)
    md = costs.appendix_markdown(tmp_path, tmp_path)  # the report's appendix, read back from the written table
    assert "build phase 60 s, then 3 s of notebooks" in md and "| 01_controllers | controllers | 5 | 0 |" in md


def test_a_cached_rerun_keeps_the_last_building_runs_cost_table(tmp_path):
    import os

    cold = costs.table([{**_line("all", costs.BUILD_PHASE, 5, 0, 60.0, 110.0, 100.0), "plan_wall_s": 50.0},
                        _line("01_controllers", "controllers", 5, 0, 55.0, 110.0, 100.0)],
                       [{"section": "01_controllers", "wall_s": 3.0}])
    costs.write(tmp_path, tmp_path, cold)
    last = tmp_path / costs.LAST_BUILD
    os.utime(last, (last.stat().st_atime - 60, last.stat().st_mtime - 60))  # the cold run, a minute earlier
    cached = costs.table([_line("01_controllers", "controllers", 0, 5, 0.4, 0.0, 0.0)],
                         [{"section": "01_controllers", "wall_s": 2.0}])
    costs.write(tmp_path, tmp_path, cached)
    assert pd.read_csv(tmp_path / "run_costs.csv").artifacts_built.sum() == 0  # every run writes its own table
    kept = pd.read_csv(last)
    assert kept[kept.stage == costs.BUILD_PHASE].wall_s.iloc[0] == 60.0  # the cold run's, not replaced
    md = costs.appendix_markdown(tmp_path, tmp_path)
    assert "this run: 2 s of notebooks, nothing built; the table is the last run that built something" in md
    assert "build phase 60 s, 5 artifacts" in md
    # the cold run's stages and figure, read back from its kept files, not the rerun's all-loaded table
    assert "| 01_controllers | controllers | 5 | 0 | 55 | 110 |" in md and "| controllers | 0 | 5 |" not in md
    import base64

    assert base64.b64encode((tmp_path / "run_costs.png").read_bytes()).decode() not in md  # not the rerun's zeros
    assert md.count("data:image/png;base64,") == 1 and "Notebooks of that run, whole: 01_controllers 3 s" in md
    assert not list(tmp_path.glob("*.png"))[1:]  # one figure file: the kept table's is drawn from it, not stored


def test_build_phase_schedule_runs_stages_side_by_side():
    """--plan's wall estimate is the build phase's order: a stage's jobs wait only for the stages it needs,
    the stages others wait for go first, a free worker never idles while a job is ready."""
    stages = [("a", (), [10.0, 10.0, 10.0]), ("c", (), [8.0]), ("b", ("a",), [5.0])]
    # t=0: a, a; t=10: a and c (a first: b waits for it); t=20: b -> 25 (stage after stage: 20 + 8 + 5 = 33)
    assert costs.schedule(stages, 2, {"a": 1, "b": 0, "c": 0}) == pytest.approx(25.0)
    assert costs.schedule(stages, 1, {"a": 1}) == pytest.approx(43.0)  # one worker: the sum
    assert costs.schedule([("x", ("cached",), [4.0])], 2) == pytest.approx(4.0)  # a need not listed is done


def test_plan_prices_an_artifact_two_stages_share_once(tmp_path, monkeypatch):
    """A stage that asks for another stage's artifact (here section 8 made to ask for section 1's final PPO
    trainings beside its own jobs) is priced at nothing for it: the artifact is built once."""
    import dataclasses

    from hr.report import pipeline
    from hr.report.context import Context
    from hr.report.runenv import RunSettings
    from hr.report.sections import controllers

    stage = pipeline.BY_NAME["hybrid_training"]
    shared_jobs = lambda ctx, up: [*stage.jobs(ctx, up), *(j for j in controllers.training_jobs(ctx)  # noqa: E731
                                                            if j.stage == "controllers" and j.algo == "ppo")]
    monkeypatch.setitem(pipeline.BY_NAME, "hybrid_training", dataclasses.replace(stage, jobs=shared_jobs,
                                                                                collect=lambda *a: None))
    table = pipeline.plan(Context.create("smoke", run=RunSettings(output_root=tmp_path)))
    shared = table[table.duplicated("artifact", keep=False)]
    assert len(shared) and set(shared.section) == {"01_controllers", "08_hybrid_training"}
    for _, rows in shared.groupby("artifact"):
        assert (rows.estimated_core_s > 0).sum() == 1 and rows.iloc[0].section == "01_controllers"


@pytest.mark.parametrize("algo", ["ppo", "grpo"])
def test_a_shorter_rollout_is_the_start_of_a_longer_one(algo):
    """Section 3's success grid runs each episode once per N at the longest T it needs: every shorter T is a
    prefix, so its summary must be what a rollout of that length gives (GRPO's draws included)."""
    policy = engine.CompiledPolicy.from_sb3(scaled_model(algo, 30.0, 1.0), algo)
    model = engine.CompiledWorldModel(random_world_model())
    seeds = [5, 6, 7]
    long = sync.fast_rollout([make_env(40) for _ in seeds], policy, model, 4, 40, seeds)
    short = sync.fast_rollout([make_env(40) for _ in seeds], policy, model, 4, 15, seeds)
    for b in range(len(seeds)):
        p = long.member(b).prefix(15)
        np.testing.assert_array_equal(p.observed, short.member(b).observed)
        assert p.summary() == short.member(b).summary()
    with pytest.raises(ValueError, match="horizon: at most the rollout's 40 steps, got 41"):
        long.member(0).prefix(41)


def test_success_grid_sizes_its_samples_and_section_5_reuses_it_exactly():
    """300-odd episodes up to the reference T, fewer above it; fidelity takes the paper-schedule
    configurations from that grid only when it ran exactly them, and they equal what it would run itself."""
    policy = engine.CompiledPolicy.from_sb3(scaled_model("ppo", 30.0, 1.0), "ppo")
    model = engine.CompiledWorldModel(random_world_model())
    grid = hybrid_section.hybrid_success(policy, model, horizons=[6, 12, 30], sync_intervals=[1, 4], episodes=5,
                                  curve_episodes=2, reference_horizon=12, batch_size=3, seed=900)
    s = grid["success"]
    counts = s.groupby("horizon").episode.nunique().to_dict()
    assert counts == {6: 5, 12: 5, 30: 2}
    assert set(grid["success_timing"].horizon) == {12, 30} and (grid["success_timing"].cpu_s > 0).all()
    confs = tuple(fidelity_section.Configuration("fixed", n, None, mode, "paper")
                  for n, mode in ((1, "reset"), (4, "reset"), (4, "teleport")))
    p = fidelity_section.FidelityStudy(confs, episodes=5, horizon=12, batch_size=3, seed=900, drift_trials=2,
                                       drift_horizon=3, drift_seed=600)
    models = {"paper": [model], "markov": [model], "ensemble": [model, model]}
    reused = fidelity_section.fidelity_study(policy, models, p, grid)
    alone = fidelity_section.fidelity_study(policy, models, p, None)
    assert list(reused["configurations"].reused) == [True, True, False]
    assert not alone["configurations"].reused.any()
    cols = ["configuration", "episode", "seed", "any_time_success", "final_state_success", "final_distance", "reward"]
    pd.testing.assert_frame_equal(reused["episodes"][cols].reset_index(drop=True),
                                  alone["episodes"][cols].reset_index(drop=True))
    other = fidelity_section.fidelity_study(policy, models, dataclasses.replace(p, episodes=4), grid)  # not the grid's
    assert not other["configurations"].reused.any()


def test_the_goals_sample_size_follows_from_its_margin():
    n = fidelity.sample_size(0.05)
    assert n["fewest_to_meet"] == 38  # no disagreement: the high end is 1.96 / (n + 2)
    ones = np.ones(38, bool)
    assert fidelity.paired_error_interval(ones, ones)[1] <= 0.05 < fidelity.paired_error_interval(ones[1:], ones[1:])[1]
    # for_width: the interval's width at a share of the margin itself, the widest a share up to the margin gives
    assert n["for_width"] == fidelity.episodes_for_width(0.05) == 323
    assert all(fidelity.episodes_for_width(d) <= 323 for d in (0.0, 0.01, 0.03, 0.049))
    assert fidelity.episodes_for_width(0.051) > 323
    share = fidelity.decided_up_to(320)
    k = round(share * 320) // 2  # disagreements each way at the largest share that still decides "met"
    def split(k):
        hyb = np.r_[np.zeros(k, bool), np.ones(320 - k, bool)]
        sim = np.r_[np.ones(k, bool), np.zeros(k, bool), np.ones(320 - 2 * k, bool)]
        return fidelity.paired_error_interval(hyb, sim)[1]
    assert split(k) <= 0.05 < split(k + 1)
    assert 0.15 < share < 0.25  # a balanced fifth of the episodes may disagree at 320
    assert "enough" in fidelity.sample_note(323) and "too few" in fidelity.sample_note(322)
    # the default run's episode count is what the margin asks for (computed, not typed in twice)
    from hr.report.context import Context
    quick = Context.create("quick").cfg
    assert quick.fidelity.episodes == quick.hybrid.success_episodes >= n["for_width"]
    # a configuration not shown within the margin says how many episodes would clear it, were its numbers to stay,
    # and at how many its interval would be narrower than the margin (from its own share of disagreeing episodes)
    assert fidelity.episodes_to_decide(0.28, 0.02) == math.ceil(1.959964 ** 2 * 0.28 / 0.03 ** 2)
    assert fidelity.episodes_to_decide(0.1, 0.05) == float("inf")
    def width(n, k):  # the interval's width for k episodes disagreeing each way (a zero difference: [-hi, hi])
        hyb = np.r_[np.zeros(k, bool), np.ones(k, bool), np.ones(n - 2 * k, bool)]
        sim = np.r_[np.ones(k, bool), np.zeros(k, bool), np.ones(n - 2 * k, bool)]
        return fidelity.paired_error_interval(hyb, sim)[1] * 2
    w = fidelity.episodes_for_width(0.25)
    assert abs(w - (2 * 1.959964) ** 2 * 0.25 / 0.05 ** 2) < 5  # about (2 z)^2 d / margin^2
    assert width(w, w // 8) <= 0.05 < width(w - 8, (w - 8) // 8)  # a quarter disagreeing: narrow enough from w
    zero = fidelity.episodes_for_width(0.0)  # nothing disagrees: the 0.5 per cell still gives a width of 2 z / (n + 2)
    assert width(zero, 0) <= 0.05 < width(zero - 1, 0) and zero == 77


def test_the_margin_check_runs_the_unshown_configurations_again_on_fresh_episodes(smoke_reference, monkeypatch):
    """``python -m hr.report.bench margin``: a configuration not shown within the margin and the pure simulator on
    fresh episodes; the baseline's success is the simulator's own on those seeds (read back from a fresh N = 1
    rollout)."""
    from hr.report import seeds
    from hr.report.context import Context
    from hr.report.pipeline import load_cached, plan_jobs

    root, _, _ = smoke_reference
    monkeypatch.setenv("HR_OUTPUT_ROOT", str(root))
    ctx = Context.create("smoke", {"run.workers": 1}, cache_only=True)
    table = fidelity.fidelity_table(load_cached(ctx, ["fidelity"])["fidelity"])
    job = plan_jobs(ctx, "fidelity")[0]
    mine = table.controller == job.controller
    pick = table[mine & (table.sync_interval > 1) & (table["mode"] == "teleport")].index[0]
    forced = table.copy()  # every configuration too slow but one, whose interval reaches above the margin
    forced.loc[mine, "speedup"] = 1.0
    forced.loc[pick, ["speedup", "final_state_error_low", "final_state_error_high", "simulator_final_state_success"]] = (
        10.0, 0.0, 0.5, 0.5)
    base = seeds.episode_base(ctx.cfg, "margin")
    out = fidelity.margin_check(job, forced, episodes=4, seed=base)
    assert list(out.configuration) == [table.configuration[pick]] and list(out.episodes) == [4]
    policy, models = job.compiled()
    h = job.params.horizon
    envs = [make_env(h) for _ in range(4)]
    ep = [base + i for i in range(4)]
    rec = sync.fast_rollout(envs, policy, models["paper"], 1, h, ep, starts=engine.reset_batch(envs, ep))
    truth = np.mean([rec.member(b).summary()["final_state_success"] for b in range(4)])
    r = out.iloc[0]
    assert r.simulator_final_state_success == truth
    assert r.final_state_error == abs(r.final_state_success - truth)
    assert r.error_95_low <= r.final_state_error <= r.error_95_high
    # the verdict is the goal's rule on the fresh interval, at the screening's speedup
    fresh = pd.Series({"speedup": 10.0, "episodes": 4, "simulator_final_state_success": truth,
                       "final_state_error_low": r.error_95_low, "final_state_error_high": r.error_95_high})
    assert r.goal == fidelity.goal_verdict(fresh)


class _Frames:
    def __init__(self, frames):
        self.frames_ = frames
        self.controllers = list(frames)

    def frame(self, controller, kind):
        return self.frames_[controller]


def test_verdict_changes_lists_every_changed_episode_with_its_distances():
    rows = []
    for path, success, dist, diff in (("paper", [True, False], [0.049, 0.2], [0.0, 0.0]),
                                      ("batched", [False, False], [0.0502, 0.2], [3e-4, 1e-6])):
        for i in range(2):
            rows.append({"path": path, "sync_interval": 10, "episode": i, "seed": 800 + i,
                         "any_time_success": success[i], "final_state_success": success[i], "reward": -1.0,
                         "final_distance": dist[i], "max_position_difference": diff[i],
                         "first_differing_step": 3 if diff[i] else -1, "first_difference": diff[i] / 1e3,
                         "first_step_over_1mm": -1})
    res = _Frames({"ppo": pd.DataFrame(rows)})
    changes = engine_section.verdict_changes(res)
    assert len(changes) == 2 and set(changes.verdict) == {"any_time_success", "final_state_success"}
    assert (changes.seed == 800).all() and changes.paper_final_distance_m.iloc[0] == 0.049
    assert list(changes.first_differing_step) == [3, 3] and changes.first_difference_m.iloc[0] == 3e-7
    df = res.frame("ppo", "accuracy")
    split = engine_section.split_changes(df, 10, df[df.path == "batched"])
    assert split == {"any_time_success": (1, 0), "final_state_success": (1, 0)}  # a success lost, none gained
    both = df[df.path == "batched"].assign(any_time_success=True)  # the batched path a success on both seeds
    assert engine_section.split_changes(df, 10, both)["any_time_success"] == (0, 1)  # seed 801 gained
    acc = engine_section.accuracy_table(res)
    assert list(acc[acc.path == "batched"].any_time_verdict_changes) == [1]
    assert list(acc[acc.path == "paper"].final_state_verdict_changes) == [0]


def test_the_paired_difference_is_the_difference_of_success_rates_and_mcnemars_test():
    from scipy.stats import binom

    from hr.report.sections import fidelity

    # 100 paired episodes: 60 successes on both paths, 3 only on the paper path, 9 only on the fast path
    paper = np.array([1] * 60 + [1] * 3 + [0] * 9 + [0] * 28, bool)
    fast = np.array([1] * 60 + [0] * 3 + [1] * 9 + [0] * 28, bool)
    d = engine_section.paired_difference(3, 9, 100)
    assert d["difference"] == pytest.approx(fast.mean() - paper.mean())
    # section 5's own interval and test on the episodes themselves (the concordant ones change neither)
    low, high = fidelity.paired_error_interval(fast, paper)
    assert (d["size_low"], d["size_high"]) == (low, high) and high > 0.06 and d["equivalence"] == "not shown"
    assert d["mcnemar_p"] == pytest.approx(2 * binom.cdf(3, 12, 0.5))
    none = engine_section.paired_difference(0, 0, 100)
    assert none["difference"] == 0.0 and none["mcnemar_p"] == 1.0 and none["equivalence"] == "within"
    assert "the changes lean one way" in engine_section.bias_text(0, 10, 100)
    assert "not shown within section 5's margin" in engine_section.bias_text(0, 10, 100)
    assert "within section 5's margin of 0.05" in engine_section.bias_text(5, 5, 1000)
    assert "no bias shown" in engine_section.bias_text(5, 5, 1000)


def test_divergence_finds_where_two_trajectories_part():
    paper = np.zeros((6, 3))
    mine = paper.copy()
    mine[2, 1], mine[3:, 0] = 4e-8, [2e-4, 3e-3, 0.02]
    d = engine_section.divergence(mine, paper)
    assert d == {"max_position_difference": 0.02, "first_differing_step": 2, "first_difference": 4e-8,
                 "first_step_over_1mm": 4}
    assert engine_section.divergence(paper, paper.copy()) == {"max_position_difference": 0.0,
                                                              "first_differing_step": -1, "first_difference": 0.0,
                                                              "first_step_over_1mm": -1}


def test_the_welch_test_uses_its_own_timing_runs():
    timing = pd.DataFrame([{"method": "hybrid", "horizon": 500, "interval": 100, "run": r, "runtime_ms": 100.0 + r}
                           for r in range(4)] +
                          [{"method": "statistics", "horizon": 500, "interval": 100, "run": r, "runtime_ms": 200.0 + r}
                           for r in range(30)])
    res = _Frames({"ppo": timing})
    runs = hybrid_section._runtimes(res, "ppo", 100)
    assert len(runs) == 30 and runs.min() == 200.0
    only_timing = _Frames({"ppo": timing[timing.method == "hybrid"]})
    assert len(hybrid_section._runtimes(only_timing, "ppo", 100)) == 4


def test_no_two_seed_purposes_overlap_for_the_paper_profiles_counts():
    from hr.report import profiles, seeds

    cfg = profiles.load("paper")
    ranges = sorted(seeds.extents(cfg).values())
    assert len(ranges) == len(seeds.PURPOSES)
    assert all(hi <= lo2 for (_, hi, _), (lo2, _, _) in zip(ranges, ranges[1:]))
    assert seeds.extents(cfg)["contact_benchmark"][0] == cfg.evaluation.seed + 1_400_000  # section 9's own
    assert seeds.check_disjoint(cfg) is None
    with pytest.raises(profiles.ProfileError, match="evaluation.episodes: 150000 seeds from the evaluation purpose "
                                                     "would reach the checkpoint purpose's seeds"):
        profiles.load("quick", {"evaluation.episodes": 150_000})


def test_plan_scales_each_estimates_simulator_share_to_this_machines_step_and_the_rest_to_its_compute_probe(
        monkeypatch):
    from hr.report.jobs import COMPUTE_UNIT_S, DIRECT_STEP_S
    from hr.report.sections.world_models import WorldModelJob

    class Job:
        cost, simulator_share = 100.0, 0.5

    def clear():
        costs.simulator_step_s.cache_clear()
        costs.compute_unit_s.cache_clear()

    try:
        clear()
        measured = costs.simulator_step_s()  # read off the simulator: PyBullet steps, timed
        assert 1e-4 < measured < 2e-2
        probe = costs.compute_unit_s()  # the probe, timed: milliseconds on any machine that runs the report
        assert 1e-3 < probe < 0.5
        clear()
        monkeypatch.setenv(costs.SIMULATOR_STEP_VARIABLE, str(3 * DIRECT_STEP_S))
        monkeypatch.setenv(costs.COMPUTE_UNIT_VARIABLE, str(2 * COMPUTE_UNIT_S))
        assert costs.machine_factors() == pytest.approx((3.0, 2.0))
        assert costs.estimate(Job()) == pytest.approx(100 * (0.5 * 3 + 0.5 * 2))  # each half at its own speed
        Job.simulator_share = 0.0
        assert costs.estimate(Job()) == pytest.approx(200.0)  # no simulator step: the compute probe's alone
        assert WorldModelJob.simulator_share == 0.0  # a fit steps no simulator
        Job.simulator_share = 1.0
        assert costs.estimate(Job()) == pytest.approx(300.0)
        clear()
        monkeypatch.setenv(costs.SIMULATOR_STEP_VARIABLE, "fast")
        with pytest.raises(ValueError, match="HR_SIMULATOR_STEP_S: a positive number of seconds, got 'fast'"):
            costs.simulator_step_s()
        monkeypatch.setenv(costs.COMPUTE_UNIT_VARIABLE, "0")
        with pytest.raises(ValueError, match="HR_COMPUTE_UNIT_S: a positive number of seconds, got '0'"):
            costs.compute_unit_s()
    finally:
        clear()


def test_a_cost_line_carries_the_factors_it_was_priced_at_and_the_appendix_says_them(tmp_path, monkeypatch):
    from hr.report.jobs import COMPUTE_UNIT_S, DIRECT_STEP_S

    try:
        costs.simulator_step_s.cache_clear()
        costs.compute_unit_s.cache_clear()
        monkeypatch.setenv(costs.SIMULATOR_STEP_VARIABLE, str(0.5 * DIRECT_STEP_S))
        monkeypatch.setenv(costs.COMPUTE_UNIT_VARIABLE, str(1.25 * COMPUTE_UNIT_S))
        assert costs.factor_columns(True) == {"simulator_factor": 0.5, "compute_factor": 1.25}
        nothing = costs.factor_columns(False)  # nothing built, nothing priced: says so, not an empty number
        assert set(nothing.values()) == {costs.NO_RATIO}
        phase = {**_line("all", costs.BUILD_PHASE, 5, 0, 60.0, 110.0, 100.0), "plan_wall_s": 50.0,
                 **costs.factor_columns(True)}
        built = {**_line("01_controllers", "controllers", 5, 0, 55.0, 110.0, 100.0), **costs.factor_columns(True)}
        df = costs.table([built, phase], [{"section": "01_controllers", "wall_s": 3.0}])
        assert list(df.columns) == costs.COLUMNS
        assert df[df.stage == "controllers"].compute_factor.iloc[0] == 1.25
        costs.write(tmp_path, tmp_path, df)
        md = costs.appendix_markdown(tmp_path, tmp_path)
        assert "simulator share at 0.50 and the rest at 1.25 times the reference machine's" in md
    finally:
        costs.simulator_step_s.cache_clear()
        costs.compute_unit_s.cache_clear()


def test_the_verdict_note_names_the_configurations_above_one_in_a_hundred():
    acc = pd.DataFrame([{"controller": "sac", "sync_interval": 1, "path": "compiled", "episodes": 100,
                         "any_time_verdict_changes": 0, "final_state_verdict_changes": 3},
                        {"controller": "sac", "sync_interval": 1, "path": "batched", "episodes": 100,
                         "any_time_verdict_changes": 0, "final_state_verdict_changes": 1},
                        {"controller": "sac", "sync_interval": 1, "path": "paper", "episodes": 100,
                         "any_time_verdict_changes": 0, "final_state_verdict_changes": 0}])
    acc["max_position_difference_m"] = [0.044, 0.0, 0.0]
    # as verdict_changes lists them: compiled 1 lost and 2 gained, batched 1 gained
    changes = pd.DataFrame([{"controller": "sac", "sync_interval": 1, "path": path, "verdict": "final_state_success",
                             "paper": paper, "fast_path": not paper, "first_differing_step": k,
                             "first_difference_m": 3e-8, "first_step_over_1mm": 20 + k}
                            for k, path, paper in ((1, "compiled", True), (2, "compiled", False),
                                                   (3, "compiled", False), (4, "batched", False))])
    note = engine_section.verdict_note(acc, changes)
    assert "above it: SAC at N = 1, compiled: 0 any-time and 3 final-state of 100" in note
    assert "batched:" not in note and "step 1-4" in note and "from step 21-24" in note
    # at N = 1 the fast paths run SB3's own network row by row: any position difference there is named as a fault
    assert "**they are not**, SAC compiled: largest position difference 4.4e-02 m (a fault" in note
    exact = engine_section.verdict_note(acc.assign(max_position_difference_m=0.0), changes.iloc[:0])
    assert "they are, in every episode of SAC (largest position difference 0)." in exact and "they are not" not in exact
    # 3 of 100 cannot show a rate above 1 in 100 (exact interval [0.6%, 8.5%]); 9 of 200 can ([2.1%, 8.4%])
    assert "exact 95% interval [0.6%, 8.5%]: above it at this sample, not shown to exceed it" in note
    assert "bench verdicts --controllers sac --intervals 1" in note
    assert ("1 lost and 2 gained a success, so the fast path's final-state success rate differs from the paper path's "
            "by +0.010, 95% interval of its size [0.000, 0.048]: within section 5's margin of 0.05 by its goal's "
            "test; exact McNemar p = 1.00, no bias shown") in note
    more = acc.assign(episodes=200, final_state_verdict_changes=[9, 0, 0])
    assert "of 200 (a rate of 4.5%, exact 95% interval [2.1%, 8.4%]: above the bound; " in engine_section.verdict_note(
        more, changes)
    lo, hi = engine_section.rate_interval(3, 100)
    from scipy.stats import binom
    assert binom.sf(2, 100, lo) == pytest.approx(0.025, abs=1e-6) and binom.cdf(3, 100, hi) == pytest.approx(0.025, abs=1e-6)
    assert "every one of the 4 success rates (any-time and final-state per controller, N and fast path) lies within " \
           "0.05" in note
    assert "none of 400" in engine_section.verdict_note(acc, changes.iloc[:0])
    lopsided = pd.concat([changes] + [changes.iloc[[3]]] * 9)  # batched: 10 gained of 100
    lopsided_acc = acc.assign(final_state_verdict_changes=[3, 10, 0])
    assert ("not shown within 0.05 of the paper path's: SAC at N = 1, batched, final state success (not shown)"
            in engine_section.verdict_note(lopsided_acc, lopsided))
    grpo = acc.assign(controller="grpo", final_state_success=[0.6, 0.7, 0.5])
    note = engine_section.verdict_note(pd.concat([acc, grpo]), changes)
    assert "GRPO at N" not in note and "SAC at N = 1, compiled" in note  # the grouped one is not held to the bound
    assert "N = 1, compiled: 0.60 against 0.50 (difference +0.10, 95% interval +-0.14)" in note


def test_the_trajectory_figures_draw_the_success_benchmarks_own_rollouts(tmp_path):
    """Section 6's trajectories (and Figure 2) are the success benchmark's own first rollouts, kept by its job:
    their summaries are the benchmark's rows, episode for episode; an N outside the grid adds records, no rows,
    and leaves the rows of the others as they were."""
    policy = engine.CompiledPolicy.from_sb3(scaled_model("ppo", 30.0, 1.0), "ppo")
    model = engine.CompiledWorldModel(random_world_model())
    args = dict(horizons=[12, 20], sync_intervals=[1, 4], episodes=5, curve_episodes=2, reference_horizon=12,
                batch_size=3, seed=900)
    plain = hybrid_section.hybrid_success(policy, model, **args)
    out = hybrid_section.hybrid_success(policy, model, **args, record_intervals=(1, 4, 6), record_episodes=4)
    pd.testing.assert_frame_equal(out["success"], plain["success"])
    assert plain["records"] == {}
    hybrid_section.save_records(out["records"], tmp_path / "t.npz")
    recs = hybrid_section.load_records(tmp_path / "t.npz")
    assert {n: len(r) for n, r in recs.items()} == {1: 4, 4: 4, 6: 4}
    first = hybrid_section.load_records(tmp_path / "t.npz", 2)  # only the first two of each N read
    assert {n: len(r) for n, r in first.items()} == {1: 2, 4: 2, 6: 2}
    np.testing.assert_array_equal(first[4][1].observed, recs[4][1].observed)
    grid = out["success"][out["success"].horizon == 12]
    for n, records in recs.items():
        rows = grid[grid.sync_interval == n].set_index("episode")
        assert len(rows) == (0 if n == 6 else 5)
        for i, rec in enumerate(records):
            assert len(rec.real) == 12 and rec.real.sum() == len(range(0, 12, n))
            np.testing.assert_array_equal(rec.observed, out["records"][n][i].observed)
            for key, value in (rec.summary().items() if len(rows) else ()):
                assert rows.loc[i, key] == value, (n, i, key)


def test_section_4s_batched_path_is_section_3s_own_rollouts(smoke_reference, monkeypatch):
    """The accuracy check's batched path is not run twice: it is section 3's success benchmark's rollouts (its
    artifact upstream of the check's), so the check compares the very episodes section 3 reports with the paper
    path, row for row."""
    from hr.report.context import Context
    from hr.report.pipeline import load_cached, plan_jobs

    root, _, _ = smoke_reference
    monkeypatch.setenv("HR_OUTPUT_ROOT", str(root))
    ctx = Context.create("smoke", {"run.workers": 1}, cache_only=True)
    up = load_cached(ctx, ["engine_timing", "hybrid_success"])
    res, success = up["engine_timing"], up["hybrid_success"]
    e, h = ctx.cfg.engine, ctx.cfg.hybrid
    jobs = plan_jobs(ctx, "engine_accuracy")
    assert jobs and all(j.success is not None and j.spec.upstream["success"].key == success[(j.controller, "success")].key
                        for j in jobs)
    assert engine_section.batched_from_success(jobs[0].success, jobs[0].params) is not None
    assert engine_section.batched_from_success(jobs[0].success, dataclasses.replace(jobs[0].params, episodes=99)) is None
    graded = 0
    for c in res.controllers:
        acc = res.frame(c, "accuracy")
        acc = acc[acc.path == "batched"].set_index(["sync_interval", "episode"])
        assert len(acc) == e.accuracy_episodes * len(e.accuracy_intervals)
        kept = hybrid_section.load_records(success[(c, "success")].file("trajectories.npz"))
        for (n, i), r in acc.iterrows():  # the rollouts section 3 kept, episode for episode
            assert r.seed == jobs[0].params.seed + i
            for key, value in kept[n][i].summary().items():
                assert r[key] == value, (c, n, i, key)
        grid = pd.read_csv(success[(c, "success")].file("success.csv"))  # and its rows, where N is in its grid
        merged = acc.reset_index().merge(grid[grid.horizon == h.reference_horizon], on=["sync_interval", "seed"],
                                         suffixes=("", "_s3"))
        graded += len(merged)
        for col in ("final_distance", "reward", "any_time_success", "final_state_success"):
            assert (merged[col] == merged[f"{col}_s3"]).all(), (c, col)
    assert graded > 0


def test_the_verdicts_bench_counts_section_4s_changes_on_more_episodes(smoke_reference, monkeypatch):
    """``python -m hr.report.bench verdicts``: section 4's accuracy check on more episodes; its first ones are the
    section's own episodes and give the section's outcomes, episode for episode, and its counts."""
    from hr.report import bench
    from hr.report.context import Context
    from hr.report.pipeline import load_cached
    from hr.report.sections import engine as engine_section

    root, _, _ = smoke_reference
    monkeypatch.setenv("HR_OUTPUT_ROOT", str(root))
    ctx = Context.create("smoke", {"run.workers": 1}, cache_only=True)
    res = load_cached(ctx, ["engine_timing"])["engine_timing"]  # as section 4's notebook reads it: every kind
    first = ctx.cfg.engine.accuracy_episodes
    frames = {}
    real = engine_section.engine_accuracy

    def capture(sb3, algo, *a, **kw):
        frames[algo] = real(sb3, algo, *a, **kw)
        return frames[algo]

    monkeypatch.setattr(engine_section, "engine_accuracy", capture)
    out = bench.verdicts("smoke", ["ppo", "sac"], (1,), first + 3)
    assert set(out.controller) == {"ppo", "sac"} and set(out.path) == {"compiled", "batched", "sb3_batched"}
    assert (out.episodes == first + 3).all() and (out.low <= out.rate).all() and (out.rate <= out.high).all()
    changes = engine_section.verdict_changes(res)
    for c in ("ppo", "sac"):
        section = res.frame(c, "accuracy")
        section = section[section.sync_interval == 1].set_index(["path", "seed"])
        mine = frames[c].set_index(["path", "seed"]).final_distance
        # the section's episodes again, bit for bit, on every path: its batched path is section 3's rollouts, in
        # batches of engine.batch_size from the first seed, as the bench batches them
        assert set(section.index.get_level_values("path")) == {"paper", "compiled", "batched"}
        assert (mine.loc[section.index] == section.final_distance).all()
        for _, r in out[(out.controller == c) & (out.path == "compiled")].iterrows():
            k = ((changes.controller == c) & (changes.sync_interval == 1) & (changes.path == r.path)
                 & (changes.verdict == r.verdict)).sum()
            assert r[f"changes_in_first_{first}"] == k
        assert r.against_bound == ("at most" if r.high <= r.bound else "above" if r.low > r.bound else "not decided")
        assert r.lost + r.gained == r.changes and r.success_difference == (r.gained - r.lost) / r.episodes
        section_acc = engine_section.accuracy_table(res)
        row = section_acc[(section_acc.controller == c) & (section_acc.sync_interval == 1)
                          & (section_acc.path == "compiled")].iloc[0]
        fast = frames[c][(frames[c].path == "compiled") & (frames[c].sync_interval == 1)]
        paper = frames[c][(frames[c].path == "paper") & (frames[c].sync_interval == 1)]
        # the paired difference is the difference of the two success rates on the same seeds, read off the episodes
        final = out[(out.controller == c) & (out.path == "compiled") & (out.verdict == "final_state_success")].iloc[0]
        assert final.success_difference == pytest.approx(fast.final_state_success.mean() - paper.final_state_success.mean())
        assert row.episodes == first
        # at N = 1 every step is real: both fast paths run SB3's own network row by row, the paper path's episodes
        at_1 = frames[c][frames[c].sync_interval == 1]
        assert (at_1.max_position_difference == 0).all() and (out[out.controller == c].path != "sb3_batched").any()
        assert (out[(out.controller == c) & (out.path != "sb3_batched")].changes == 0).all()
    compiled = bench.verdicts("smoke", ["sac"], (1,), 4, arithmetic="compiled")  # what the compiled actor does there
    assert set(compiled.path) == {"compiled", "batched", "sb3_batched"}
    assert (frames["sac"][frames["sac"].path != "paper"].max_position_difference > 0).all()
    with pytest.raises(ValueError, match=r"^arithmetic: unknown 'exact'; allowed: auto, compiled, sb3$"):
        bench.verdicts("smoke", ["sac"], (1,), 4, arithmetic="exact")
    with pytest.raises(SystemExit):
        bench.main(["verdicts", "--controllers", "ppo,nope"])
