"""The reproduction scorecard: every number of ``data/paper_reference.yaml`` against this run.

The card is built from the reference file every time (:func:`build`): each section saves what it
compared (``tables/measured/<entry>.csv``, :func:`hr.report.page.versus_paper`), and the scorecard compares
the file's current numbers with it, so a corrected paper number, a new entry or a removed one shows on the
next ``--only 07``. It picks a tolerance by the kind of number (:data:`hr.report.scoring.RULES`, first match on
the quantity's name) and gives a verdict:

- ``reproduced``: |this run - paper| within the tolerance;
- ``not reproduced``: outside it;
- ``not comparable``, with the reason: an absolute time measured on another machine, a number the paper
  marks inconsistent (``not_comparable`` in the reference), a quantity this profile does not measure, or
  one that depends on a budget this profile cuts (the entry's ``depends_on`` parameters differ from the
  paper profile's).

The paper's stated settings (``configuration``) are compared with the profile of the run, exactly.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import pandas as pd

from .profiles import Profile
from .profiles import load as load_profile
from .reference import META, NOT_COMPARABLE
from .scoring import NOT_COMPARABLE_VERDICT, NOT_REPRODUCED, REPRODUCED, RULES, VERDICTS, Rule, rule_for, verdict

COLUMNS = ["report_section", "paper_section", "entry", "quantity", "paper", "this_run", "tolerance", "verdict",
           "note"]


# Which section writes the measured table of each comparison entry (``tables/measured/<entry>.csv``, through
# :func:`hr.report.page.versus_paper`). An entry of the reference file that no section produces is a row that
# says so; a measured table with no entry in the file (an entry removed) is a row that says so too.
PRODUCED_BY: dict[str, str] = {
    "controller_evaluation": "01_controllers", "ppo_sweep": "01_controllers", "sac_sweep": "01_controllers",
    "datasets": "02_world_models", "world_model_one_step": "02_world_models", "drift": "02_world_models",
    "imagination": "02_world_models", "step_cost": "03_hybrid_rollout", "hybrid_runtime": "03_hybrid_rollout",
    "table2": "03_hybrid_rollout", "frame_skip": "03_hybrid_rollout", "table5": "03_hybrid_rollout",
    "hybrid_reward": "03_hybrid_rollout", "statistics": "03_hybrid_rollout",
}
MEASURED = "measured"  # subfolder of tables/ holding what each section compared


def _budget_note(entry: dict, cfg: Profile, paper: dict) -> str:
    """Why an entry is not comparable under this profile: the budgets it depends on that differ from the
    paper profile's (``paper``: its parameters), or '' when it runs the paper's."""
    mine = cfg.as_dict()
    cut = [f"{k} = {_fmt(mine[k])} (paper: {_fmt(paper[k])})" for k in entry.get("depends_on", []) if mine[k] != paper[k]]
    return f"profile {cfg.name} cuts its budget: {'; '.join(cut)}" if cut else ""


def _fmt(v: Any) -> str:
    """A value as the scorecard prints it: numbers with up to 4 significant digits, lists in brackets."""
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, str):
        try:
            v = float(v)
        except ValueError:
            return v
    if isinstance(v, (int,)) or (isinstance(v, float) and v.is_integer() and abs(v) < 1e15):
        return f"{int(v)}"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, dict) and set(v) == {"low", "high"}:
        return f"{_fmt(v['low'])} to {_fmt(v['high'])}"
    return str(v)


def _fill(text: str, cfg: Profile) -> str:
    """``{section.parameter}`` in a note replaced by this run's value."""
    values = cfg.as_dict()
    return re.sub(r"\{([a-z_]+\.[a-z_0-9]+)\}", lambda m: _fmt(values.get(m.group(1), m.group(0))), text)


def _label(keys: list[str], row: Any) -> str:
    return " ".join(str(row[k]) for k in keys)


def left_out(cfg: Profile, tables_dir: Path) -> dict[str, str]:
    """Controllers whose numbers this run does not stand behind, with the reason: those the run did not
    train (``run.controllers``) and those below the gate (``controller_gate.csv`` of section 1)."""
    from .profiles import CONTROLLERS

    out = {c: f"not run: run.controllers = {','.join(cfg.run.controllers)}" for c in CONTROLLERS
           if c not in cfg.run.controllers}
    gate = tables_dir / "controller_gate.csv"
    if gate.exists():
        for r in pd.read_csv(gate).itertuples():
            if not bool(r.passed):
                out[r.controller] = r.reason
    return out


def _mentions(label: str, controllers: dict[str, str]) -> str:
    """The reason of the first left-out controller that ``label`` names (as a word), else ''."""
    words = set(re.split(r"[^a-z0-9]+", label.lower()))
    return next((why for c, why in controllers.items() if c in words), "")


def read_measured(tables_dir: Path) -> dict[str, pd.DataFrame]:
    """What each section compared with the paper (``tables/measured/<entry>.csv``), by entry name."""
    folder = Path(tables_dir) / MEASURED
    return {p.stem: pd.read_csv(p) for p in sorted(folder.glob("*.csv"))} if folder.is_dir() else {}


def _row(entry_name: str, entry: dict, quantity: str, paper: str, this_run: Any, tolerance: str, verdict_: str,
         note: str) -> dict:
    return {"report_section": entry["report"], "paper_section": entry.get("section", ""), "entry": entry_name,
            "quantity": quantity, "paper": paper,
            "this_run": float(this_run) if isinstance(this_run, (int, float)) and not isinstance(this_run, bool)
            else this_run, "tolerance": tolerance, "verdict": verdict_, "note": note}


def build(reference: dict[str, Any], tables_dir: Path, cfg: Profile, excluded: dict[str, str] | None = None
          ) -> pd.DataFrame:
    """The scorecard, built from ``reference`` (the parsed, validated reference file) every time: each
    entry's paper numbers against what its section measured (``tables/measured/``), the stated settings
    against the profile ``cfg`` of the run (and the paper profile) or the code, the stated results against
    this run's tables. Every number of the file lands on the card: a row about a controller in ``excluded``
    (:func:`left_out`) is "not comparable" with that reason; an entry its section did not measure in this
    run, or that no section produces, gives its paper rows with the reason."""
    from .reference import compare

    tables_dir = Path(tables_dir)
    excluded = excluded or {}
    measured = read_measured(tables_dir)
    paper_profile = load_profile("paper").as_dict()
    rows: list[dict] = []
    for name, entry in reference.items():
        if name in META:
            continue
        if name not in PRODUCED_BY:
            missing = f"produced by no section: no notebook measures entry {name!r} (hr.report.scorecard.PRODUCED_BY)"
        elif name not in measured:
            missing = f"not run: {PRODUCED_BY[name]} wrote no {MEASURED}/{name}.csv in this output root"
        else:
            missing = ""
        keys = list(entry["keys"])
        if name == "statistics":
            rows += _statistics_rows(name, entry, compare(name, measured.get(name, pd.DataFrame()), reference),
                                     excluded, missing)
            continue
        compared = compare(name, measured.get(name, pd.DataFrame(columns=keys)), reference)
        rows += _entry_rows(name, entry, compared, cfg, _budget_note(entry, cfg, paper_profile), excluded, missing)
    for name in sorted(set(measured) - set(reference)):
        rows.append(_row(name, {"report": "?. Unknown"}, f"{name}: (every quantity)", "not in the file", "measured",
                         "none", NOT_COMPARABLE_VERDICT,
                         f"measured by {PRODUCED_BY.get(name, 'a section')}, but data/paper_reference.yaml has no entry "
                         f"{name!r} (removed?): nothing to compare it with"))
    rows += _configuration_rows(reference["configuration"], cfg, paper_profile)
    rows += _stated_rows(reference.get("stated", []), tables_dir, cfg, paper_profile, excluded)
    return pd.DataFrame(rows, columns=COLUMNS)


def _never_crossed(q: str, paper: Any, this_run: str, tol: str) -> tuple[str, str] | None:
    """A crossing the paper sees and this run never does ("never within H steps"): (verdict, reason)."""
    never = re.match(r"never within (\d+) steps", this_run)
    if not never or rule_for(q).kind != "step index":
        return None
    horizon = int(never.group(1))
    if rule_for(q).within(float(paper), horizon + 1):
        return NOT_COMPARABLE_VERDICT, f"this run never crosses within {horizon} steps: too close to the horizon to judge"
    return NOT_REPRODUCED, f"outside the tolerance ({tol}): this run never crosses within {horizon} steps, the paper at step {paper}"


def _entry_rows(name: str, entry: dict, compared: pd.DataFrame, cfg: Profile, budget: str,
                excluded: dict[str, str], missing: str) -> list[dict]:
    """The scorecard rows of one comparison entry, from its comparison with what the section measured."""
    keys, rows = list(entry["keys"]), []
    for c, prow in zip(compared.itertuples(index=False), _paper_rows(entry, compared, keys)):
        c = c._asdict()
        q = c["quantity"]
        mine = pd.to_numeric(c["this_run"], errors="coerce")
        v, tol, reason = verdict(q, float(prow[q]), mine)
        if pd.isna(mine) and isinstance(c["this_run"], str) and v == NOT_COMPARABLE_VERDICT and rule_for(q).within:
            v, reason = _never_crossed(q, c["paper"], c["this_run"], tol) or (v, c["this_run"])
        if q in prow.get(NOT_COMPARABLE, []):
            v, reason = NOT_COMPARABLE_VERDICT, "the paper's number is inconsistent: " + "; ".join(entry.get("notes", []))[:300]
        elif budget and v != NOT_COMPARABLE_VERDICT:
            v, reason = NOT_COMPARABLE_VERDICT, budget
        why = _mentions(_label(keys, c), excluded) or missing
        if why:
            v, reason = NOT_COMPARABLE_VERDICT, why
        choice = "; ".join(_fill(ch["note"], cfg) for ch in entry.get("choices", [])
                           if all(str(prow[k]) == str(val) for k, val in ch.get("rows", {}).items()))
        shown = float(mine) if pd.notna(mine) else c["this_run"] if str(c["this_run"]).startswith("never within") \
            else "not measured"
        rows.append(_row(name, entry, f"{name}: {_label(keys, c)} {q}".strip(), c["paper"], shown, tol, v,
                         _join(reason or _default_reason(v, tol, c["paper"], mine), choice)))
    return rows


def _paper_rows(entry: dict, compared: pd.DataFrame, keys: list[str]) -> list[dict]:
    """The reference row behind each compared row (same key values)."""
    out = []
    for c in compared.itertuples(index=False):
        c = c._asdict()
        out.append(next(r for r in entry["rows"] if all(str(r[k]) == str(c[k]) for k in keys)))
    return out


def _join(*parts: str) -> str:
    return "; ".join(p for p in parts if p)


def _default_reason(v: str, tol: str, paper: Any, mine: Any) -> str:
    """Why a row has its verdict, where nothing more specific applies."""
    if v == REPRODUCED:
        return f"within the tolerance ({tol})"
    if v == NOT_REPRODUCED:
        return f"outside the tolerance ({tol}): this run {_fmt(mine)}, the paper {paper}"
    return "not comparable"


def _statistics_rows(name: str, entry: dict, compared: pd.DataFrame, excluded: dict[str, str], missing: str) -> list[dict]:
    out = []
    tol = "same conclusion at alpha = 0.05"
    for r in compared.to_dict("records"):
        why = _mentions(str(r["pair"]), excluded) or missing
        p = pd.to_numeric(r["this_run_p"], errors="coerce")
        if why:
            v, note = NOT_COMPARABLE_VERDICT, why
        elif pd.isna(p):
            v, note = NOT_COMPARABLE_VERDICT, str(r["this_run_p"])
        elif r["same_conclusion_at_0.05"] is True:
            v, note = REPRODUCED, f"same conclusion: this run p = {_fmt(float(p))}, the paper {r['paper']}"
        else:
            v, note = NOT_REPRODUCED, f"opposite conclusion at 0.05: this run p = {_fmt(float(p))}, the paper {r['paper']}"
        out.append(_row(name, entry, f"statistics: {r['pair']} {r['test']} p-value", r["paper"],
                        float(p) if pd.notna(p) else "not measured", tol, v, note))
    return out


def _same(a: Any, b: Any) -> bool:
    """Settings equal: numbers within float rounding, lists element by element, texts exactly."""
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def _matches_paper(paper: Any, value: Any) -> bool:
    if isinstance(paper, dict):  # a stated range: the setting's smallest and largest entries
        vals = list(value) if isinstance(value, (list, tuple)) else [value]
        return _same(min(vals), paper["low"]) and _same(max(vals), paper["high"])
    if isinstance(paper, list) and isinstance(value, str):
        return False
    return _same(paper, list(value) if isinstance(value, tuple) else value)


def _configuration_rows(entry: dict, cfg: Profile, paper: dict) -> list[dict]:
    from .reference import printed

    mine = cfg.as_dict()
    out = []
    for r in entry["rows"]:
        value = mine[r["parameter"]]
        v, note = _setting_verdict(r["value"], value, paper[r["parameter"]], cfg.name)
        section = {**entry, "report": _section_of_parameter(r["parameter"])}
        out.append(_row("configuration", section, f"configuration: {r['parameter']}", printed(r, "value"), _fmt(value),
                        "exact", v, note))
    return out


def _setting_verdict(stated: Any, value: Any, paper_profile_value: Any, profile: str) -> tuple[str, str]:
    if _matches_paper(stated, value):
        return REPRODUCED, "this run uses the paper's setting"
    if not _matches_paper(stated, paper_profile_value):
        return NOT_REPRODUCED, f"the paper profile sets {_fmt(paper_profile_value)}, not the paper's value"
    return NOT_COMPARABLE_VERDICT, f"profile {profile} sets {_fmt(value)} (the paper profile sets the paper's value)"


def _code_value(spec: str) -> Any:
    import importlib

    module, _, expression = spec.partition(":")
    return eval(expression, vars(importlib.import_module(module)))  # noqa: S307 - from the reference file


def _select(df: pd.DataFrame, where: dict, cfg: Profile) -> pd.DataFrame:
    for col, want in where.items():
        want = _fill(want, cfg) if isinstance(want, str) else want  # "{hybrid.reference_horizon}"
        if col not in df:
            return df.iloc[0:0]
        if isinstance(want, dict):
            num = pd.to_numeric(df[col], errors="coerce")
            df = df[(num >= want["low"]) & (num <= want["high"])]
        else:
            df = df[df[col].astype(str) == str(want)]
    return df


def _stated_rows(items: list[dict], tables_dir: Path, cfg: Profile, paper: dict, excluded: dict[str, str]
                 ) -> list[dict]:
    mine = cfg.as_dict()
    out = []
    for it in items:
        entry = {"report": it["report"], "section": f"stated at line {it['line']}: \"{it['quote']}\""}
        q = f"stated: {it['id']}"
        stated = _fmt(it["paper"])
        choice = _fill(it.get("choice", ""), cfg)
        if "unmapped" in it:
            out.append(_row("stated", entry, q, stated, "not measured", "none", NOT_COMPARABLE_VERDICT,
                            "carried by nothing in this project: " + it["unmapped"]))
            continue
        if it["kind"] == "setting":
            if "parameter" in it:
                value = mine[it["parameter"]]
                v, note = _setting_verdict(it["paper"], value, paper[it["parameter"]], cfg.name)
                note = _join(f"{it['parameter']} = {_fmt(value)}", note, choice)
            else:
                try:
                    value = _code_value(it["code"])
                except Exception as e:  # a stale reference to the code is a row that says so
                    out.append(_row("stated", entry, q, stated, "not measured", "exact", NOT_COMPARABLE_VERDICT,
                                    f"{it['code']} cannot be evaluated ({type(e).__name__}: {e})"))
                    continue
                ok = _matches_paper(it["paper"], list(value) if isinstance(value, tuple) else value)
                v = REPRODUCED if ok else NOT_REPRODUCED
                note = _join(f"{it['code']} = {_fmt(value)}", choice)
            out.append(_row("stated", entry, q, stated, _fmt(value), "exact", v, note))
            continue
        out.append(_stated_result(it, entry, q, stated, tables_dir, cfg, paper, excluded, choice))
    return out


def _stated_result(it, entry, q, stated, tables_dir, cfg, paper, excluded, choice) -> dict:
    path = tables_dir / f"{it['table']}.csv"
    column = it["column"]
    rule = _rule_or_none(it["id"]) or _rule_or_none(column)
    tol = rule.tolerance if rule else "within the stated range"
    if isinstance(it["paper"], dict):
        tol = f"inside {stated}, else {tol}"
    why = _mentions(" ".join(str(v) for v in it.get("where", {}).values()), excluded)
    if not path.exists():
        return _row("stated", entry, q, stated, "not measured", tol, NOT_COMPARABLE_VERDICT,
                    _join(why or f"not run: this run wrote no table {it['table']!r}", choice))
    where = {k: _fill(v, cfg) if isinstance(v, str) else v for k, v in it.get("where", {}).items()}
    df = _select(pd.read_csv(path), where, cfg)
    vals = pd.to_numeric(df[column], errors="coerce").dropna() if column in df else pd.Series(dtype=float)
    agg = it.get("aggregate", "one")
    if why:
        return _row("stated", entry, q, stated, "not measured", tol, NOT_COMPARABLE_VERDICT, _join(why, choice))
    if vals.empty or (agg == "one" and len(vals) != 1):
        what = "no row" if vals.empty else f"{len(vals)} rows"
        return _row("stated", entry, q, stated, "not measured", tol, NOT_COMPARABLE_VERDICT,
                    _join(f"not measured: {what} of {it['table']} match {_fmt_where(where)} "
                          f"with a number in {column}", choice))
    p = it["paper"]
    if agg == "span":  # a stated range of values (a plateau): both ends of this run's span against both of the paper's
        lo, hi = float(vals.min()), float(vals.max())
        inside = p["low"] <= lo and hi <= p["high"]
        near = rule is not None and rule.within is not None and rule.within(float(p["low"]), lo) and \
            rule.within(float(p["high"]), hi)
        v = REPRODUCED if inside or near else NOT_REPRODUCED
        shown = f"{_fmt(lo)}-{_fmt(hi)}"
        tolerance = rule.tolerance if rule is not None else "no tolerance"
        note = _join("" if inside else (f"ends within {tolerance} of the paper's" if near else
                                        f"outside {stated}, and its ends not within {tolerance} of the paper's"),
                     f"span (min to max) of {column} over {it['table']} rows {_fmt_where(where)}")
        budget = _budget_note(it, cfg, paper)
        if budget:
            v, note = NOT_COMPARABLE_VERDICT, _join(budget, note)
        return _row("stated", entry, q, stated, shown, tol, v, _join(note, choice))
    value = float({"one": vals.iloc[0], "min": vals.min(), "max": vals.max(), "mean": vals.mean()}[agg])
    if isinstance(p, dict):
        inside = p["low"] <= value <= p["high"]
        near = min((p["low"], p["high"]), key=lambda end: abs(end - value))
        ok = inside or (rule is not None and rule.within is not None and rule.within(float(near), value))
        v = REPRODUCED if ok else NOT_REPRODUCED
    elif rule is None or rule.within is None:
        v = NOT_COMPARABLE_VERDICT
    else:
        v = REPRODUCED if rule.within(float(p), value) else NOT_REPRODUCED
    note = _join(_default_reason(v, tol, stated, value) if v != NOT_COMPARABLE_VERDICT else "",
                 f"{agg} of {column} over {it['table']} rows {_fmt_where(where)}".replace("one of ", ""))
    budget = _budget_note(it, cfg, paper)
    if budget and v != NOT_COMPARABLE_VERDICT:
        v, note = NOT_COMPARABLE_VERDICT, _join(budget, note)
    elif v == NOT_COMPARABLE_VERDICT and rule is not None:
        note = _join(rule.reason, note)
    return _row("stated", entry, q, stated, value, tol, v, _join(note, choice))


def _rule_or_none(name: str) -> Rule | None:
    try:
        return rule_for(name)
    except ValueError:
        return None


def _fmt_where(where: dict) -> str:
    return "(" + ", ".join(f"{k} = {_fmt(v)}" for k, v in where.items()) + ")" if where else "(all)"


_REASONS = (  # (how the summary names a group of not-comparable rows, what its notes start with or contain)
    ("absolute times measured on another machine", "absolute time"),
    ("budgets this profile cuts", "cuts its budget"),
    ("numbers the paper itself gets inconsistent", "inconsistent"),
    ("controllers left out of this run", "not run: run.controllers"),
    ("controllers below the gate", "gate"),
    ("values the paper states that this project carries nowhere", "carried by nothing"),
    ("settings this profile changes", "(the paper profile sets the paper's value)"),
    ("sections not run in this output root", "not run:"),
    ("quantities this run does not measure", "not measured"),
    ("quantities this run does not measure", "not computed"),
    ("quantities this run does not measure", "not assessed"),
)


def _reason_group(note: str) -> str:
    return next((label for label, key in _REASONS if key in note), "other reasons")


def _section_of_parameter(name: str) -> str:
    """The report section a profile parameter belongs to (for the configuration rows)."""
    head = name.split(".")[0]
    if head in ("ppo", "sac", "grpo", "run", "evaluation"):
        return "1. Controllers"
    if head in ("datasets", "world_model", "validation"):
        return "2. World models"
    return {"hybrid": "3. Hybrid rollout", "engine": "4. The fast engine", "fidelity": "5. Fidelity"}.get(
        head, "6. The framework")


def summary(card: pd.DataFrame, cfg: Profile) -> str:
    """A few sentences in words: what reproduced, what did not, and why (markdown)."""
    n = len(card)
    c = card.verdict.value_counts()
    rep, nrep, nc = (int(c.get(v, 0)) for v in VERDICTS)
    lines = [f"This run (profile `{cfg.name}`) puts **{n} numbers and settings** the paper states beside its own: "
             f"**{rep} reproduced**, **{nrep} not reproduced** and **{nc} not comparable**."]
    by_section = []
    for section, g in card.groupby("report_section", sort=True):
        gc = g.verdict.value_counts()
        by_section.append(f"{section}: {int(gc.get(REPRODUCED, 0))} of {len(g)} reproduced"
                          + (f", {int(gc.get(NOT_REPRODUCED, 0))} not" if gc.get(NOT_REPRODUCED, 0) else ""))
    lines.append("By section: " + "; ".join(by_section) + ".")
    misses = card[card.verdict == NOT_REPRODUCED]
    if len(misses):
        shown = [f"{r.quantity} (paper {r.paper}, this run {_fmt(r.this_run)})" for r in misses.head(6).itertuples()]
        lines.append("Not reproduced" + (f" (the first 6 of {len(misses)})" if len(misses) > 6 else "") + ": "
                     + "; ".join(shown) + ". Each row's note gives the tolerance it misses.")
    groups = card[card.verdict == NOT_COMPARABLE_VERDICT].note.map(_reason_group).value_counts()
    if len(groups):
        lines.append("Not comparable, by reason: " + "; ".join(f"{k} {label}" for label, k in groups.items()) + ".")
    if cfg.name != "paper":
        lines.append(f"The `{cfg.name}` profile cuts budgets (episodes, timesteps, grids) to fit its time; "
                     "`python run_all.py --profile paper` runs the paper's, under which those rows are judged.")
    return "\n\n".join(lines)


def by_section(card: pd.DataFrame) -> list[tuple[str, str, pd.DataFrame]]:
    """The card grouped for reading: (report section, the paper sections its rows come from, its rows with
    the columns a reader needs and numbers printed with up to 4 significant digits)."""
    out = []
    for section, g in card.groupby("report_section", sort=True):
        sources = "; ".join(f"{e}: {ps}" for e, ps in dict(zip(g.entry, g.paper_section)).items()
                            if e != "stated") or ""
        view = g[["quantity", "paper", "this_run", "tolerance", "verdict", "note"]].copy()
        view["this_run"] = view.this_run.map(_fmt)
        view["paper"] = view.paper.map(_fmt)
        out.append((section, sources, view.reset_index(drop=True)))
    return out


def counts(card: pd.DataFrame) -> pd.DataFrame:
    """Rows per verdict (every verdict listed, zeros included)."""
    c = card.verdict.value_counts()
    return pd.DataFrame({"verdict": list(VERDICTS), "count": [int(c.get(v, 0)) for v in VERDICTS]})


def inconsistencies(reference: dict[str, Any]) -> pd.DataFrame:
    return pd.DataFrame(reference["inconsistencies"])


# Every table and figure of the paper, and what regenerates it: (paper item, file stem, report section).
PAPER_ITEMS: tuple[tuple[str, str, str], ...] = (
    ("Figure 1", "fig1_framework", "6. The framework"),
    ("Figure 2", "fig2_synchronization", "6. The framework"),
    ("Figure 3", "fig3_one_step_ppo", "2. World models"),
    ("Figure 4", "fig4_one_step_sac", "2. World models"),
    ("Figure 5", "fig5_one_step_grpo", "2. World models"),
    ("Figure 6", "fig6_imagination_H5", "2. World models"),
    ("Figure 7", "fig7_imagination_H10", "2. World models"),
    ("Figure 8", "fig8_imagination_H30", "2. World models"),
    ("Figure 9", "fig9_drift_ppo", "2. World models"),
    ("Figure 10", "fig10_drift_sac", "2. World models"),
    ("Figure 11", "fig11_drift_grpo", "2. World models"),
    ("Figure 12", "fig12_runtime_vs_interval", "3. Hybrid rollout"),
    ("Figure 13", "fig13_success_vs_interval", "3. Hybrid rollout"),
    ("Figure 14", "fig14_runtime_vs_success_ppo", "3. Hybrid rollout"),
    ("Figure 15", "fig15_runtime_vs_success_sac", "3. Hybrid rollout"),
    ("Figure 16", "fig16_runtime_vs_success_grpo", "3. Hybrid rollout"),
    ("Table 1", "table1_model_configuration", "2. World models"),
    ("Table 2", "table2", "3. Hybrid rollout"),
    ("Table 3", "table3_metrics", "6. The framework"),
    ("Table 4", "table4_stages", "6. The framework"),
    ("Table 5", "table5", "3. Hybrid rollout"),
)


def paper_figure(kind: str, controller: str) -> tuple[str, str]:
    """(file stem, "Figure N") of a per-controller figure of the paper (``one_step``, ``drift``,
    ``runtime_vs_success``), from :data:`PAPER_ITEMS`: names never depend on which controllers ran."""
    for item, stem, _ in PAPER_ITEMS:
        if re.fullmatch(rf"fig\d+_{kind}_{controller}", stem):
            return stem, item
    raise KeyError(f"paper figure: none of kind {kind!r} for controller {controller!r}")


def imagination_figures(horizons) -> dict[int, tuple[str, str]]:
    """{H: (file stem, "Figure N")} of the paper's imagination-only figures (Figures 6-8: H = 5, 10, 30) for
    the horizons among ``horizons``, from :data:`PAPER_ITEMS`."""
    out = {}
    for item, stem, _ in PAPER_ITEMS:
        m = re.fullmatch(r"fig\d+_imagination_H(\d+)", stem)
        if m and int(m.group(1)) in {int(h) for h in horizons}:
            out[int(m.group(1))] = (stem, item)
    return dict(sorted(out.items()))


def paper_items(tables_dir: Path, figures_dir: Path) -> pd.DataFrame:
    """Where each of the paper's tables and figures is regenerated, and whether this run wrote it (Figures 7
    and 8 need imagination horizons 10 and 30, which the smoke profile does not run)."""
    rows = []
    for item, stem, section in PAPER_ITEMS:
        path = (figures_dir if item.startswith("Figure") else tables_dir) / (
            f"{stem}.png" if item.startswith("Figure") else f"{stem}.csv")
        rows.append({"paper": item, "regenerated_as": path.name, "report_section": section,
                     "written_by_this_run": path.exists()})
    return pd.DataFrame(rows)


def tolerances() -> pd.DataFrame:
    """The tolerance rules as the report shows them."""
    return pd.DataFrame([{"kind": r.kind, "matches": r.pattern, "tolerance": r.tolerance,
                          "comparable": r.within is not None} for r in RULES])
