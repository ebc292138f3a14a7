"""The report's "At a glance" page: built from the tables the sections wrote, each row's answer and number
read again here from those tables by a route of its own; the report opens with it; every section opens with its
answers in at most 120 words; folded blocks keep every table."""

import re

import pandas as pd
import pytest

from hr.report import glance, page


@pytest.fixture(scope="module")
def reference(smoke_reference):
    root, _, _ = smoke_reference
    tables = root / "data" / "smoke" / "tables"
    return tables, pd.read_csv(tables / "at_a_glance.csv"), (root / "reports" / "smoke" / "report.html").read_text()


def _num(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"-?\d+\.\d+|-?\d+", text)]


def test_the_written_table_is_the_one_built_from_the_sections_tables(reference):
    tables, written, _ = reference
    assert list(written.columns) == glance.COLUMNS
    built = glance.build(tables)
    pd.testing.assert_frame_equal(written.astype(str), built.astype(str))
    assert {glance.anchor(s) for s in written.section} >= {f"sec-0{i}" for i in (1, 2, 3, 4, 5, 7, 8, 9)}  # each asks


def test_each_answer_and_number_is_its_source_tables(reference):
    tables, g, _ = reference
    summary = pd.read_csv(tables / "controller_seed_summary.csv")
    card = pd.read_csv(tables / "scorecard.csv")
    for r in summary.itertuples():
        row = g[g.question.str.startswith(f"Does {r.controller.upper()} ({r.mode})")].iloc[0]
        assert row.answer == card.set_index("quantity").loc[f"controller_evaluation: {r.controller} {r.mode} success_rate",
                                                              "verdict"]
        assert _num(row.number)[:4] == pytest.approx([r.selected_success, r.success_mean, r.mean_ci_low, r.mean_ci_high],
                                                     abs=5e-4)
    counts = pd.read_csv(tables / "scorecard_counts.csv").set_index("verdict")["count"]
    row = g[g.table == "scorecard_counts"].iloc[0]
    assert row.answer == f"{counts['reproduced']} reproduced, {counts['not reproduced']} not"
    drift = card[card.entry == "drift"]
    row = g[g.question.str.contains("drift")].iloc[0]
    ok, bad = (drift.verdict == "reproduced").sum(), (drift.verdict == "not reproduced").sum()
    assert _num(row.number)[:2] == [ok, ok + bad] and _num(row["sample"])[0] == len(drift)
    goal = pd.read_csv(tables / "fidelity_goal.csv")
    for r in goal.itertuples():
        row = g[g.question.str.startswith(f"Is {r.controller.upper()}'s")].iloc[0]
        assert r.goal.startswith(row.answer)
        assert _num(row.number)[:3] == pytest.approx([r.final_state_error, r.error_95_low, r.error_95_high], abs=5e-4)
        assert _num(row["sample"]) == [r.episodes]
    items = pd.read_csv(tables / "paper_items.csv")
    for title, group in items.groupby("report_section"):
        row = g[(g.table == "paper_items") & (g.section == title)].iloc[0]
        assert _num(row.number)[:2] == [group.written_by_this_run.sum(), len(group)]
    dec = pd.read_csv(tables / "contact_decision.csv").iloc[0]
    row = g[g.table == "contact_decision"].iloc[0]
    assert row.answer == ("yes" if dec.estimate_verdict == "within" and dec.speedup >= 3 else "no")
    assert _num(row.number)[:4] == pytest.approx([dec.final_state_error, dec.final_state_error_low,
                                                  dec.final_state_error_high, dec.speedup], abs=0.05)
    assert _num(row["sample"]) == [dec.episodes]


def test_a_changed_source_table_changes_the_answer(reference, tmp_path):
    """Built, not typed in: a fidelity goal flipped in its table reads flipped at a glance."""
    tables, _, _ = reference
    for p in tables.glob("*.csv"):
        (tmp_path / p.name).write_bytes(p.read_bytes())
    goal = pd.read_csv(tmp_path / "fidelity_goal.csv")
    goal["goal"] = "met"
    goal.to_csv(tmp_path / "fidelity_goal.csv", index=False)
    g = glance.build(tmp_path)
    assert (g[g.table == "fidelity_goal"].answer == "met").all()
    (tmp_path / "contact_decision.csv").unlink()
    assert "contact_decision" not in set(glance.build(tmp_path).table)


def test_the_report_opens_with_the_answers_and_each_section_with_its_own(reference):
    _, g, body = reference
    headings = re.findall(r"<h2[^>]*>(.*?)</h2>", body, re.S)
    assert re.sub(r"<[^>]+>|¶", "", headings[0]).strip() == "At a glance"
    glance_at, scorecard_at = body.index(">At a glance<"), body.index('id="sec-07"')
    assert glance_at < scorecard_at
    for title in sorted(set(g.section)):
        sec = glance.anchor(title)
        assert f'href="#{sec}"' in body and f'id="{sec}"' in body
        start = body.index(f'id="{sec}"')
        m = re.search(r"This run.s answer\.</strong>(.*?)</p>", body[start:], re.S)
        assert m, sec
        words = len(re.sub(r"<[^>]+>", " ", m.group(1)).split())
        assert 0 < words <= glance.OPENING_WORDS + 3, (title, words)


def test_folding_hides_words_but_keeps_every_table(reference):
    tables, _, body = reference
    assert page.visible_words(body) < len(re.sub(r"<[^>]+>", " ", body).split())
    shown = set(re.findall(r"<strong>Table <code>([^<]+)</code></strong>", body))
    assert {p.stem for p in tables.glob("*.csv")} - {"run_costs", "run_costs_last_build", "run_notebooks",
                                                        "run_notebooks_last_build", "at_a_glance"} <= shown
    folded = '<details><summary>Show the table (9 rows)</summary>\n<table><tr>' + "<tr>" * 9 + "</table>\n</details>"
    out = page._folded_output({"data": {"text/html": "<table><tr>" + "<tr>" * 9 + "</table>"}})
    assert out["data"]["text/html"] == folded
    assert page.visible_words("<p>one two</p><details><summary>more</summary><p>three four five</p></details>") == 3
    heading = page._fold_text("### 1. Controllers\n\n" + "word " * 50 + "end. The rest follows.")
    assert heading.startswith("### 1. Controllers\n\n") and "<details><summary>more</summary>" in heading
