"""The reproduction scorecard (hr.report.scorecard) and the generated Tables 3 and 4 (hr.report.framework)."""

import copy

import pandas as pd
import pytest

from hr.report import framework, profiles, reference, scorecard, scoring
from hr.report.runenv import RunSettings


@pytest.fixture(scope="module")
def smoke_tables(smoke_reference):
    root, _, _ = smoke_reference
    return root / "data" / "smoke" / "tables"


def test_every_reference_entry_lands_on_the_scorecard(smoke_tables):
    ref = reference.load()
    card = scorecard.build(ref, smoke_tables, profiles.load("smoke"))
    assert set(card.entry) == set(ref) - {"inconsistencies"}  # configuration and stated rows included
    assert list(card.columns) == scorecard.COLUMNS and set(card.verdict) <= set(scorecard.VERDICTS)
    assert card.report_section.str.match(r"^\d\. ").all()  # every row names the report section that produced it
    for name, entry in ref.items():  # every number of every row is on the card
        if name in reference.META or name == "statistics":
            continue
        numbers = sum(1 for row in entry["rows"] for k, v in row.items()
                      if k not in entry["keys"] and k != reference.NOT_COMPARABLE and isinstance(v, (int, float)))
        assert (card.entry == name).sum() == numbers, name
    assert (card.entry == "statistics").sum() == 2 * len(ref["statistics"]["rows"])
    assert (card.entry == "configuration").sum() == len(ref["configuration"]["rows"])


def test_a_changed_reference_number_flips_its_verdict(smoke_tables):
    ref = copy.deepcopy(reference.load())
    cfg = profiles.load("paper")  # no budget cut: every number is judged on its value
    card = scorecard.build(ref, smoke_tables, cfg).set_index("quantity")
    q = "controller_evaluation: ppo deterministic episodes"
    assert card.loc[q, "verdict"] == "not reproduced"  # smoke runs 5 episodes, the paper 300
    ref["controller_evaluation"]["rows"][0]["episodes"] = int(card.loc[q, "this_run"])
    assert scorecard.build(ref, smoke_tables, cfg).set_index("quantity").loc[q, "verdict"] == "reproduced"


@pytest.mark.parametrize("quantity, paper, mine, expected", [
    ("success_rate", 1.0, 0.93, "reproduced"), ("success_rate", 1.0, 0.85, "not reproduced"),
    ("r2", 0.99, 0.95, "reproduced"), ("r2", 0.99, 0.90, "not reproduced"),
    ("final_distance_mean", 4.92e7, 1e7, "reproduced"), ("final_distance_mean", 4.92e7, 1e5, "not reproduced"),
    ("final_distance", 0.088, 0.03, "not reproduced"), ("speedup", 2.63, 3.0, "reproduced"),
    ("runtime_ms_mean", 796.0, 700.0, "not comparable"), ("simulator_ms", 1.5, 1.2, "not comparable"),
    ("reward_mean", -1.68, float("nan"), "not comparable")])
def test_tolerances_per_kind_of_number(quantity, paper, mine, expected):
    assert scoring.verdict(quantity, paper, mine)[0] == expected


def test_budget_cuts_and_paper_inconsistencies_are_not_comparable(smoke_tables):
    card = scorecard.build(reference.load(), smoke_tables, profiles.load("smoke")).set_index("quantity")
    assert card.loc["datasets: ppo transitions", "verdict"] == "not comparable"
    assert "datasets.episodes" in card.loc["datasets: ppo transitions", "note"]
    assert card.loc["table2: ppo hybrid_rollout speedup", "verdict"] == "not comparable"
    assert card.loc["configuration: grpo.group_size", "verdict"] == "reproduced"
    counts = scorecard.counts(card.reset_index())
    assert counts["count"].sum() == len(card) and list(counts.verdict) == list(scorecard.VERDICTS)


def test_a_missing_table_gives_its_rows_with_the_reason(smoke_tables, tmp_path):
    import shutil

    tables = tmp_path / "tables"
    shutil.copytree(smoke_tables, tables)
    (tables / "measured" / "drift.csv").unlink()
    card = scorecard.build(reference.load(), tables, profiles.load("smoke"))
    rows = card[card.entry == "drift"]
    assert len(rows) == (scorecard.build(reference.load(), smoke_tables, profiles.load("smoke")).entry == "drift").sum()
    assert (rows.verdict == "not comparable").all()  # no row dropped, each with the reason
    assert rows.note.str.contains("not run: 02_world_models wrote no measured/drift.csv").all()


def test_rows_of_a_left_out_controller_carry_its_reason(smoke_tables):
    why = "SAC failed the gate: its best seed (0 of 2) reached success 0.00"
    card = scorecard.build(reference.load(), smoke_tables, profiles.load("smoke"), {"sac": why})
    sac = card[card.quantity.str.contains(r"\bsac\b") & ~card.entry.isin(["configuration", "stated"])]
    assert len(sac) > 10 and (sac.verdict == "not comparable").all() and sac.note.str.startswith(why).all()
    others = card[card.quantity.str.startswith("controller_evaluation: ppo")]
    assert not others.note.str.contains("SAC failed").any()


def test_tables_3_and_4_come_from_the_code(smoke_reference):
    t3 = framework.table3()
    assert (t3.definition.str.len() > 0).all()  # every metric's function documents what it computes
    assert t3.computed_by.str.startswith("hr.").all()
    from hr.report.context import Context
    from hr.report.plan import plan

    root, _, _ = smoke_reference
    smoke_plan = plan(Context.create("smoke", run=RunSettings(output_root=root)))
    framework.check_tests_covered(smoke_plan)
    assert {"validation", "hybrid", "engine"} <= set(smoke_plan.stage)
    with pytest.raises(AssertionError, match="stages without a row: \\['novel'\\]"):
        framework.check_tests_covered(pd.DataFrame({"stage": ["validation"], "artifact": ["ppo-novel-abc"]}))
    t4 = pd.read_csv(root / "data" / "smoke" / "tables" / "table4_stages.csv")
    assert list(t4.experiment_type[:4]) == ["One-step validation", "Drift evaluation", "Imagination-only rollout",
                                            "Hybrid benchmark"]
    assert (t4.artifacts > 0).all()


def test_report_opens_on_the_scorecard(smoke_reference):
    root, _, _ = smoke_reference
    html = (root / "reports" / "smoke" / "report.html").read_text()
    first_section = html.index("Reproduction scorecard")  # after "At a glance", before every other section
    assert html.index(">At a glance<") < first_section < html.index('id="sec-01"') < html.index('id="sec-06"')


def test_every_code_reference_of_the_shipped_reference_file_evaluates():
    # a module moved or a name renamed would turn the row into "not measured" on the card: caught here instead
    stated = [it for it in reference.load()["stated"] if "code" in it]
    assert len(stated) >= 7
    for it in stated:
        scorecard._code_value(it["code"])  # raises on a stale module or name
