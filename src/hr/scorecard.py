"""The reproduction scorecard: every number of ``data/paper_reference.yaml`` against this run.

Each section notebook writes its ``*_vs_paper`` table through :func:`hr.reference.compare` (long format:
key columns, ``quantity``, ``paper``, ``this_run``). The scorecard reads those tables, picks a tolerance
by the kind of number (:data:`RULES`, first match on the quantity's name) and gives a verdict:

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
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import pandas as pd

from .profiles import Profile
from .profiles import load as load_profile
from .reference import META, NOT_COMPARABLE

REPRODUCED, NOT_REPRODUCED, NOT_COMPARABLE_VERDICT = "reproduced", "not reproduced", "not comparable"
VERDICTS = (REPRODUCED, NOT_REPRODUCED, NOT_COMPARABLE_VERDICT)
COLUMNS = ["section", "quantity", "paper", "this_run", "tolerance", "verdict", "note"]


@dataclass(frozen=True)
class Rule:
    pattern: str
    kind: str
    tolerance: str  # as shown in the scorecard
    within: Callable[[float, float], bool] | None  # None: never comparable (with ``reason``)
    reason: str = ""


def _abs(limit: float):
    return lambda paper, mine: abs(mine - paper) <= limit


def _rel(limit: float, floor: float = 0.0):
    return lambda paper, mine: abs(mine - paper) <= max(limit * abs(paper), floor)


def _factor(limit: float):
    return lambda paper, mine: paper > 0 and mine > 0 and max(mine / paper, paper / mine) <= limit


def _distance(paper: float, mine: float) -> bool:
    """Goal distances and drift: within 50 % or 1 cm below 1 m; within a factor of 10 above it (the paper's
    diverged distances of 1e5-1e7 m are orders of magnitude, not measurements)."""
    if abs(paper) > 1.0:
        return _factor(10.0)(paper, mine)
    return _rel(0.5, 0.01)(paper, mine)


RULES: tuple[Rule, ...] = (
    Rule(r"(^|_)ms($|_)|runtime", "absolute time", "none (not comparable)", None,
         "absolute time on another machine (paper: Intel i7-10750H); compare speedups instead"),
    Rule(r"_std$", "spread", "within 50 %", _rel(0.5, 0.05)),
    Rule(r"success", "rate", "within 0.10 absolute", _abs(0.10)),
    Rule(r"^r2$", "R^2", "within 0.05 absolute", _abs(0.05)),
    Rule(r"^mse$", "MSE", "within a factor of 2", _factor(2.0)),
    Rule(r"reward", "return", "within 25 % (at least 1)", _rel(0.25, 1.0)),
    Rule(r"length", "episode length", "within 25 % (at least 0.5 steps)", _rel(0.25, 0.5)),
    Rule(r"first_step", "step index", "within 3 steps", _abs(3)),
    Rule(r"distance|drift|reduction", "distance (m)", "within 50 % or 0.01 m; factor 10 above 1 m", _distance),
    Rule(r"speedup", "speedup", "within 25 %", _rel(0.25)),
    Rule(r"episodes|transitions|interval|^value$", "count / setting", "exact", _abs(1e-9)),
)


def rule_for(quantity: str) -> Rule:
    for rule in RULES:
        if re.search(rule.pattern, quantity):
            return rule
    raise ValueError(f"quantity: no scorecard rule matches {quantity!r}; add one to hr.scorecard.RULES")


def verdict(quantity: str, paper: float, this_run: float) -> tuple[str, str, str]:
    """(verdict, tolerance text, reason) for one number."""
    rule = rule_for(quantity)
    if rule.within is None:
        return NOT_COMPARABLE_VERDICT, rule.tolerance, rule.reason
    if this_run is None or (isinstance(this_run, float) and math.isnan(this_run)):
        return NOT_COMPARABLE_VERDICT, rule.tolerance, "not measured by this profile"
    ok = rule.within(float(paper), float(this_run))
    return (REPRODUCED if ok else NOT_REPRODUCED), rule.tolerance, ""


def _budget_note(entry: dict, cfg: Profile, paper: dict) -> str:
    """Why an entry is not comparable under this profile: the budgets it depends on that differ from the
    paper profile's (``paper``: its parameters), or '' when it runs the paper's."""
    mine = cfg.as_dict()
    cut = [f"{k} = {mine[k]} (paper: {paper[k]})" for k in entry.get("depends_on", []) if mine[k] != paper[k]]
    return f"profile {cfg.name} cuts its budget: {'; '.join(cut)}" if cut else ""


def _label(keys: list[str], row: pd.Series) -> str:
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


def build(reference: dict[str, Any], tables: dict[str, pd.DataFrame], cfg: Profile,
          excluded: dict[str, str] | None = None) -> pd.DataFrame:
    """The scorecard rows for every entry of ``reference`` (the parsed YAML), from ``tables`` (the
    comparison tables by name) and the profile ``cfg`` of the run. Every number lands on the scorecard:
    a row about a controller in ``excluded`` (:func:`left_out`) is "not comparable" with that reason,
    and an entry whose table this run did not write gives its paper rows with the reason."""
    from .reference import compare

    excluded = excluded or {}
    rows = []
    paper_profile = load_profile("paper").as_dict()
    for name, entry in reference.items():
        if name in META:
            continue
        table = entry.get("table")
        missing = ""
        if table not in tables and name != "statistics":
            missing = f"not run: this run wrote no table {table!r}"
            tables = {**tables, table: compare(name, pd.DataFrame(columns=list(entry["keys"])))}
        elif table not in tables:
            missing = f"not run: this run wrote no table {table!r}"
            tables = {**tables, table: pd.DataFrame(columns=["pair", "test", "paper", "this_run_p",
                                                             "same_conclusion_at_0.05"])}
        section = f"{entry['report']}: {entry['section']}"
        budget = _budget_note(entry, cfg, paper_profile)
        paper_rows = pd.DataFrame(entry["rows"])
        keys = list(entry["keys"])
        if name == "statistics":
            rows += _statistics_rows(section, tables[table], excluded)
            if missing:
                rows += [{"section": section, "quantity": f"statistics: {r['pair']} {q}", "paper": float(value),
                          "this_run": "not measured", "tolerance": "same conclusion at alpha = 0.05",
                          "verdict": NOT_COMPARABLE_VERDICT, "note": missing}
                         for r in entry["rows"] for q, value in r.items() if q != "pair"]
            continue
        compared = tables[table]
        for _, c in compared.iterrows():
            prow = paper_rows
            for k in keys:
                prow = prow[prow[k].astype(str) == str(c[k])]
            marked = prow[NOT_COMPARABLE].iloc[0] if NOT_COMPARABLE in prow and len(prow) else None
            mine = pd.to_numeric(c.this_run, errors="coerce")
            v, tol, reason = verdict(c.quantity, c.paper, mine)
            if pd.isna(mine) and isinstance(c.this_run, str) and v == NOT_COMPARABLE_VERDICT and rule_for(c.quantity).within:
                reason = c.this_run
            if isinstance(marked, list) and c.quantity in marked:
                v, reason = NOT_COMPARABLE_VERDICT, "the paper's number is inconsistent: " + "; ".join(entry.get("notes", []))[:300]
            elif budget and v != NOT_COMPARABLE_VERDICT:
                v, reason = NOT_COMPARABLE_VERDICT, budget
            why = _mentions(_label(keys, c), excluded) or missing
            if why:
                v, reason = NOT_COMPARABLE_VERDICT, why
            rows.append({"section": section, "quantity": f"{name}: {_label(keys, c)} {c.quantity}".strip(),
                         "paper": float(c.paper), "this_run": float(mine) if pd.notna(mine) else "not measured",
                         "tolerance": tol, "verdict": v,
                         "note": reason})
    rows += _configuration_rows(reference["configuration"], cfg, paper_profile)
    card = pd.DataFrame(rows, columns=COLUMNS)
    card["note"] = [n if isinstance(n, str) and n else _default_note(r) for n, r in zip(card.note, card.itertuples())]
    return card


def _default_note(r) -> str:
    """Every row says why it has its verdict (the rows without a specific reason)."""
    if r.verdict == REPRODUCED:
        return f"within the tolerance ({r.tolerance})"
    if r.verdict == NOT_REPRODUCED:
        paper = f"{r.paper:g}" if isinstance(r.paper, (int, float)) else str(r.paper)
        mine = f"{r.this_run:g}" if isinstance(r.this_run, (int, float)) else str(r.this_run)
        return f"outside the tolerance ({r.tolerance}): this run {mine}, the paper {paper}"
    return "not comparable"


def _statistics_rows(section: str, table: pd.DataFrame, excluded: dict[str, str]) -> list[dict]:
    out = []
    for _, r in table.iterrows():
        same = r["same_conclusion_at_0.05"]
        why = _mentions(str(r.pair), excluded)
        p = pd.to_numeric(r.this_run_p, errors="coerce")
        if why:
            v, note = NOT_COMPARABLE_VERDICT, why
        elif pd.isna(p):
            v, note = NOT_COMPARABLE_VERDICT, str(r.this_run_p) if isinstance(r.this_run_p, str) else "test not run by this profile"
        else:
            v, note = (REPRODUCED if str(same) == "True" else NOT_REPRODUCED), ""
        out.append({"section": section, "quantity": f"statistics: {r.pair} {r.test} p-value", "paper": r.paper,
                    "this_run": p if pd.notna(p) else "not measured", "tolerance": "same conclusion at alpha = 0.05", "verdict": v,
                    "note": note})
    return out


def _configuration_rows(entry: dict, cfg: Profile, paper: dict) -> list[dict]:
    mine = cfg.as_dict()
    out = []
    for r in entry["rows"]:
        value = mine[r["parameter"]]
        if value == r["value"]:
            v, note = REPRODUCED, ""
        else:
            v, note = NOT_COMPARABLE_VERDICT, f"profile {cfg.name} sets {value} (the paper profile sets the paper's value)"
            if paper[r["parameter"]] != r["value"]:
                v, note = NOT_REPRODUCED, "the paper profile differs from the paper"
        out.append({"section": f"{entry['report']}: {entry['section']}", "quantity": f"configuration: {r['parameter']}",
                    "paper": float(r["value"]), "this_run": float(value), "tolerance": "exact", "verdict": v,
                    "note": note})
    return out


def read_tables(folder: Path) -> dict[str, pd.DataFrame]:
    return {p.stem: pd.read_csv(p) for p in sorted(folder.glob("*_vs_paper.csv"))}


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
