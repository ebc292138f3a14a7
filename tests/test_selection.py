"""Several seeds per controller: selection on checkpoint episodes, the gate, the across-seed figures, and a
smoke run with a controller below the gate and another left out of the run."""

import json
import re
from types import SimpleNamespace

import pandas as pd
import pytest
import torch

from conftest import run_all
from hr.report.sections import controllers as section
from hr.report.sections import fidelity
from hr.report.store import Store


def fake_run(store: Store, algo: str, seed: int, curve: list[tuple[int, float, float]]):
    """A final-training artifact whose checkpoint evaluations are ``curve``: (timesteps, success, reward)."""
    def build(folder):
        rows = [{"timesteps": t, "episodes": 25, "success_rate": s, "reward_mean": r} for t, s, r in curve]
        pd.DataFrame(rows).assign(kept=False).to_csv(folder / "checkpoints.csv", index=False)
    return store.get("controllers", f"{algo}-final-s{seed}", {"algo": algo, "seed": seed, "curve": curve}, build,
                     seed=seed)


@pytest.fixture
def runs(tmp_path):
    store = Store(tmp_path)
    return {"ppo": [(0, fake_run(store, "ppo", 0, [(10, 0.04, -48.0), (20, 0.08, -46.0)])),
                    (1, fake_run(store, "ppo", 1, [(10, 0.5, -20.0), (20, 1.0, -2.5), (30, 1.0, -2.1)])),
                    (2, fake_run(store, "ppo", 2, [(10, 1.0, -2.0), (20, 0.96, -3.0)])),
                    (3, fake_run(store, "ppo", 3, [(10, 1.0, -2.0)]))],
            "sac": [(0, fake_run(store, "sac", 0, [(10, 0.2, -30.0)])),
                    (1, fake_run(store, "sac", 1, [(10, 0.3, -25.0)]))]}


def test_the_best_checkpoint_seed_is_selected_deterministically(runs):
    table = section.seed_table(runs)
    chosen = table[table.selected].set_index("controller")
    assert chosen.loc["ppo", "seed"] == 2  # success ties at 1.0: the better reward, then the lower seed
    assert chosen.loc["sac", "seed"] == 1
    assert table.groupby("controller").selected.sum().eq(1).all()
    rec = table.set_index(["controller", "seed"])
    assert rec.loc[("ppo", 1), "steps_to_100"] == 20 and rec.loc[("ppo", 0), "steps_to_100"] == "not reached"
    assert section.seed_table(runs).equals(table)  # the same artifacts, the same choice
    assert section.selection_reason(table, "ppo") == (
        "seed 2 kept: the best checkpoint-episode success of 4 seeds (1.00 on 25 episodes), shared by 3 seeds; "
        "the best checkpoint reward (-2.00) decided, then the lowest seed (2 seeds had that reward)")
    reversed_runs = {k: list(reversed(v)) for k, v in runs.items()}
    assert set(section.seed_table(reversed_runs)[lambda t: t.selected].seed) == set(chosen.seed)  # order-free


def test_the_gate_names_the_controller_its_success_and_the_bar(runs):
    gate = section.gate_table(section.seed_table(runs), 0.9).set_index("controller")
    assert bool(gate.loc["ppo", "passed"]) and gate.loc["ppo", "reason"] == "passed"
    assert not bool(gate.loc["sac", "passed"])
    assert gate.loc["sac", "reason"] == ("SAC failed the gate: its best seed (1 of 2) reached success 0.30 on the "
                                         "checkpoint episodes, below evaluation.min_success = 0.9")
    c = section.Controllers({"ppo": runs["ppo"][2][1], "sac": runs["sac"][1][1]}, {}, runs,
                            section.seed_table(runs), gate.reset_index())
    assert set(c.usable) == {"ppo"} and set(c.failed) == {"sac"}


def test_across_seed_summary_has_intervals_and_no_empty_numbers():
    t = pd.DataFrame({"controller": ["ppo"] * 3 + ["sac"] * 2, "mode": "deterministic",
                      "seed": [0, 1, 2, 0, 1], "evaluation_success": [0.06, 1.0, 1.0, 1.0, 1.0],
                      "selected": [False, True, False, True, False]})
    s = section.seed_summary(t, {"ppo": 1.0, "sac": 1.0}).set_index("controller")
    assert s.loc["ppo", "success_mean"] == pytest.approx(0.6867, abs=1e-3)
    assert s.loc["ppo", "mean_ci_low"] < s.loc["ppo", "success_mean"] < s.loc["ppo", "mean_ci_high"] + 1e-12
    assert s.loc["ppo", "seeds_at_paper_success"] == 2 and s.loc["sac", "seeds_at_paper_success"] == 2
    assert s.loc["sac", "mean_ci_low"] == s.loc["sac", "mean_ci_high"] == 1.0
    assert "every seed equal" in s.loc["sac", "note"]
    assert not s.drop(columns="note").isna().any().any()
    # below 4 seeds the IQM trims nothing: the columns say so instead of repeating the mean
    assert s.loc["ppo", "success_iqm"] == "n = 3: IQM = mean" and s.loc["sac", "iqm_ci_low"] == "n = 2: IQM = mean"
    five = pd.DataFrame({"controller": "ppo", "mode": "deterministic", "seed": range(5),
                         "evaluation_success": [0.0, 0.5, 0.9, 1.0, 1.0], "selected": [True] + [False] * 4})
    r = section.seed_summary(five, {"ppo": 1.0}).iloc[0]
    assert r.success_iqm == pytest.approx((0.5 + 0.9 + 1.0) / 3) and r.success_iqm != r.success_mean
    assert "IQM 0.800" in section.seed_summary_note(r, "kept")


@pytest.mark.parametrize("hybrid, sim, verdict", [
    # perfect agreement on 20 episodes still bounds the error only by 1.96 / 22: not shown within 0.05
    ([1] * 20, [1] * 20, "not met: not shown within the margin (95% interval [0.000, 0.089] on 20 episodes)"),
    ([1] * 40, [1] * 40, "met"),  # ... on 40 by 1.96 / 42 < 0.05
    ([1] * 145 + [0] * 15 + [1] * 160, [1] * 160 + [0] * 15 + [1] * 145, "met"),  # 30 of 320 disagree, evenly
    ([1] * 290 + [0] * 30, [1] * 320, "not met: outside the margin"),  # 30 one way: 0.094, clear of 0.05
    ([1] * 300 + [0] * 20, [1] * 320, "not met: not shown within the margin"),  # 20 one way: 0.062, reaches above
    ([1] * 300, [1] * 300, "met"),
    ([0] * 20 + [1] * 20, [1] * 40, "not met: outside the margin"),
    ([0] * 40, [0] * 40, "not assessable"),  # both sides zero: never "met"
])
def test_the_fidelity_goal_is_decided_on_its_interval(hybrid, sim, verdict):
    import numpy as np

    h, s = np.array(hybrid, bool), np.array(sim, bool)
    low, high = fidelity.paired_error_interval(h, s)
    r = pd.Series({"speedup": 10.0, "episodes": len(h), "simulator_final_state_success": s.mean(),
                   "final_state_error_low": low, "final_state_error_high": high})
    assert fidelity.goal_verdict(r).startswith(verdict)


def test_the_goal_table_reads_met_or_not_met_for_every_controller_and_sizes_the_unshown_from_its_share():
    import numpy as np

    def row(controller, configuration, speedup, hybrid, sim):
        h, s = np.array(hybrid, bool), np.array(sim, bool)
        low, high = fidelity.paired_error_interval(h, s)
        return {"controller": controller, "configuration": configuration, "speedup": speedup, "episodes": len(h),
                "final_state_success": h.mean(), "simulator_final_state_success": s.mean(),
                "final_state_error": abs(h.mean() - s.mean()), "final_state_error_low": low,
                "final_state_error_high": high, "hybrid_only_successes": int((h & ~s).sum()),
                "simulator_only_successes": int((~h & s).sum())}
    even = [1] * 145 + [0] * 15 + [1] * 160, [1] * 160 + [0] * 15 + [1] * 145  # 30 of 320 disagree: met
    tie = [1] * 40 + [0] * 40 + [1] * 240, [0] * 40 + [1] * 40 + [1] * 240  # 80 of 320, evenly: 0.000 [0, 0.055]
    lean = [1] * 45 + [0] * 35 + [1] * 240, [0] * 45 + [1] * 35 + [1] * 240  # 80 of 320, 10 more one way: 0.031
    table = pd.DataFrame([
        row("ppo", "a", 5.0, *even), row("ppo", "b", 8.0, [1] * 290 + [0] * 30, [1] * 320),  # b: outside
        row("ppo", "c", 9.0, [1] * 20, [1] * 20),  # the fastest, not shown within the margin on 20 episodes
        row("grpo", "a", 5.0, *lean), row("grpo", "e", 4.0, *tie),  # both not shown within; e the closer
        row("grpo", "b", 2.0, *even),  # met on its interval, but too slow
        row("sac", "a", 5.0, [1] * 250 + [0] * 70, [1] * 320)])
    goal = fidelity.goal_table(table).set_index("controller")
    assert goal.goal.str.match(r"^(met|not met: )").all()
    # PPO: the fastest configuration that meets it, before faster ones outside or not shown within the margin
    assert goal.loc["ppo", "configuration"] == "a" and goal.loc["ppo", "goal"] == "met"
    assert goal.loc["ppo", "episodes_to_clear_margin"] == "cleared" and goal.loc["ppo", "configurations_not_shown_within"] == 1
    # GRPO: the met one is too slow; the fastest not shown within the margin (a), not the closest (e), with the
    # episodes at which its interval would be narrower than the margin from its own share of disagreement
    g = goal.loc["grpo"]
    assert g.configuration == "a" and g.goal.startswith(fidelity.NOT_SHOWN) and g.configurations_not_shown_within == 2
    assert g.disagreeing_share == 0.25 and g.episodes_for_width == fidelity.episodes_for_width(0.25) > 320
    assert g.episodes_to_clear_margin == fidelity.episodes_to_decide(0.25, g.final_state_error)
    assert goal.loc["sac", "goal"] == "not met: outside the margin" and goal.loc["sac", "episodes_to_clear_margin"] == "cleared"
    job = SimpleNamespace(controller="grpo", cost=3600.0, params=SimpleNamespace(episodes=320))
    note = fidelity.decide_note(goal.reset_index(), lambda: [job])
    assert note.startswith("**Not shown within the margin") and "GRPO" in note and "PPO" not in note
    w = fidelity.episodes_for_width(0.25)
    assert f"from {w:,} episodes" in note  # its fidelity job priced at that count: cost x w / 320
    assert f"at {3600.0 * w / 320 / 3600:.2f} core-hours then, now 1.00" in note
    assert fidelity.decide_note(goal.reset_index()[lambda d: d.controller != "grpo"], lambda: []) == ""


@pytest.fixture(scope="module")
def gated_run(tmp_path_factory):
    """SAC below a gate of 0.5 (the smoke profile's SAC never solves a checkpoint episode), PPO left out."""
    root = tmp_path_factory.mktemp("gated")
    r = run_all(root, "-p", "run.controllers=sac,grpo", "-p", "evaluation.min_success=0.5")
    assert r.returncode == 0, r.stderr[-4000:]
    return root, r


def test_a_controller_below_the_gate_is_announced_and_left_out(gated_run):
    root, r = gated_run
    lines = [ln for ln in r.stderr.splitlines() if "GATE:" in ln and "SAC_HER" not in ln]  # section 10's own below
    assert len(lines) == 1 and "SAC failed the gate" in lines[0] and "evaluation.min_success = 0.5" in lines[0]
    fetch = [ln for ln in r.stderr.splitlines() if "GATE: SAC_HER-FETCHREACH-V4 failed the gate" in ln]
    assert fetch and all("section 10 leaves its trained-controller study out" in ln for ln in fetch)
    assert "Traceback" not in r.stdout + r.stderr  # a successful run prints progress and results only
    tables = root / "data" / "smoke" / "tables"
    gate = pd.read_csv(tables / "controller_gate.csv").set_index("controller")
    assert not bool(gate.loc["sac", "passed"]) and bool(gate.loc["grpo", "passed"])
    for name in ("hybrid_success", "world_model_one_step", "fidelity", "engine_accuracy"):
        assert set(pd.read_csv(tables / f"{name}.csv").controller) == {"grpo"}, name
    card = pd.read_csv(tables / "scorecard.csv")
    sac = card[card.quantity.str.contains(r"\bsac\b") & ~card.quantity.str.contains(r"\bppo\b")
               & ~card.quantity.str.startswith("configuration:")]  # rows naming PPO too carry PPO's "not run"
    assert len(sac) and (sac.verdict == "not comparable").all() and sac.note.str.contains("SAC failed the gate").all()
    ppo = card[card.quantity.str.startswith("controller_evaluation: ppo")]
    assert len(ppo) and ppo.note.str.startswith("not run: run.controllers = sac,grpo").all()
    html = (root / "reports" / "smoke" / "report.html").read_text()
    assert "Controller gate failed: SAC" in html and html.count("SAC is left out of this section") == 5


def test_figures_are_named_as_the_paper_names_them_whatever_ran(gated_run):
    root, _ = gated_run
    figures = {p.stem for p in (root / "figures" / "smoke").glob("fig*.png")}
    assert {"fig5_one_step_grpo", "fig11_drift_grpo", "fig16_runtime_vs_success_grpo"} <= figures
    assert not figures & {"fig3_one_step_ppo", "fig4_one_step_sac", "fig3_one_step_grpo", "fig9_drift_grpo",
                          "fig14_runtime_vs_success_grpo"}


def test_the_seed_table_and_manifests_record_seeds_and_numerics(gated_run):
    root, _ = gated_run
    seeds = pd.read_csv(root / "data" / "smoke" / "tables" / "controller_seeds.csv")
    assert set(zip(seeds.controller, seeds.seed)) == {("sac", 0), ("sac", 1), ("grpo", 0), ("grpo", 1)}
    assert seeds.groupby("controller").selected.sum().eq(1).all()
    for p in (root / "data" / "smoke" / "controllers").glob("*/manifest.json"):
        m = json.loads(p.read_text())
        expected = "native" if m["label"].startswith("sac") else "portable"
        assert m["numerics"]["mode"] == expected, p
        assert m["numerics"]["mkl_cbwr"] == ("COMPATIBLE" if expected == "portable" else "OFF")
    html = (root / "reports" / "smoke" / "report.html").read_text()
    assert re.search(r"numerical setting.{0,200}portable", html, re.S) and "MKL branch COMPATIBLE" in html


@pytest.mark.parametrize("algo,hyper,sweep,final", [
    ("ppo", {"learning_rate": 3e-4, "gamma": 0.98, "n_steps": 64, "batch_size": 32}, 300, 600),
    ("sac", {"learning_rate": 1e-3, "gamma": 0.98, "batch_size": 32, "learning_starts": 40}, 120, 240),
])
def test_a_sweep_configuration_read_from_a_final_training_is_that_configuration_trained_alone(algo, hyper, sweep, final):
    """The sweep configuration with the final hyperparameters at the final's seed is not trained twice: the
    final training's model at the sweep budget (hr.controllers.training.Snapshot) has exactly the weights of
    the configuration trained alone, checkpoint evaluations and all."""
    import io

    from hr.controllers.training import ALGORITHMS, train

    envs = 2 if algo == "ppo" else 1
    alone = train(algo, hyper, sweep, 0, n_envs=envs).model
    long = train(algo, hyper, final, 0, eval_freq=40, eval_episodes=2, eval_seed=110_000, n_envs=envs,
                 snapshot_at=sweep, stop_after_perfect=1)
    snap = ALGORITHMS[algo].load(io.BytesIO(long.snapshot.saved), device="cpu")
    a, b = alone.policy.state_dict(), snap.policy.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert snap.num_timesteps == alone.num_timesteps >= sweep
    assert not all(torch.equal(a[k], long.model.policy.state_dict()[k]) for k in a)  # the final trained on
