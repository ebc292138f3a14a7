"""The paper's reported numbers (``data/paper_reference.yaml``) and this run's values beside them.

The reference file is the source of truth for every paper number in the report: it is read and validated
against its schema (:func:`validate`) every time it is loaded, and the scorecard is rebuilt from it each
run. A YAML error or an entry of the wrong shape is a one-line :class:`ReferenceFileError` naming the
file, the line and what is wrong; ``run_all.py`` checks the file before any notebook starts.

Entries:

- a *comparison* (``table``, ``report``, ``section``, ``keys``, ``rows``; optional ``notes``,
  ``depends_on``, ``selected``): each row gives the paper's numbers for one combination of the key
  columns; ``not_comparable`` lists quantities of that row the paper gets inconsistent;
- ``statistics``: the paper's significance statements (``<test>_p_below`` or ``<test>_p``);
- ``configuration``: settings the paper states, each against a profile parameter;
- ``stated``: every other value the paper states, a setting (a profile parameter or a value in the code)
  or a result (a table of this run, a row filter and a column);
- ``inconsistencies``: what the paper gets inconsistent, and what this project did.

Numbers keep the text the paper prints them with (``1.00``, ``4.92e7``): :func:`printed`.
"""

from __future__ import annotations

import math
import re
from functools import lru_cache
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from . import paths
from .scoring import rule_for

NOT_COMPARABLE = "not_comparable"  # a row's list of quantities that cannot be compared (see the entry's notes)
META = ("configuration", "inconsistencies", "stated")  # entries that are not per-section comparisons
STATISTICS = "statistics"
STATISTICS_TESTS = {"welch": "welch_p", "mannwhitney": "mannwhitney_p"}  # test -> this run's column
ALPHA = 0.05


class ReferenceFileError(ValueError):
    """The reference file cannot be read or does not follow its schema (one line: file, line, problem)."""


# --- loading, with line numbers and the numbers' printed text ------------------------------------------

# id(mapping or list) -> (the object, its line, {key: the scalar's text as written}); the object is kept so
# that its id cannot be reused by another while the entry exists
_SOURCE: dict[int, tuple[Any, int, dict[str, str]]] = {}


class _Loader(yaml.SafeLoader):
    def construct_mapping(self, node, deep=False):  # noqa: ARG002 - always deep: rows are built whole
        mapping = super().construct_mapping(node, deep=True)
        _SOURCE[id(mapping)] = (mapping, node.start_mark.line + 1, {
            k.value: v.value for k, v in node.value if isinstance(k, yaml.ScalarNode) and isinstance(v, yaml.ScalarNode)})
        return mapping

    def construct_sequence(self, node, deep=False):  # noqa: ARG002
        seq = super().construct_sequence(node, deep=True)
        _SOURCE[id(seq)] = (seq, node.start_mark.line + 1, {})
        return seq


_Loader.add_implicit_resolver(  # YAML 1.2 floats: 4.92e7 (PyYAML's YAML 1.1 rule would read it as text)
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _Loader.construct_mapping)
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _Loader.construct_sequence)


def parse(text: str, path: Path | str = "paper_reference.yaml") -> dict[str, Any]:
    """Parse and validate reference text; a problem is a one-line :class:`ReferenceFileError`."""
    try:
        data = yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f":{mark.line + 1}" if mark is not None else ""
        what = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ReferenceFileError(f"{path}{where}: not valid YAML ({what})") from None
    validate(data, path)
    return data


@lru_cache(maxsize=1)
def load() -> dict[str, Any]:
    """The whole reference file, validated (the cache is per process: a notebook kernel reads it fresh)."""
    path = paths.PAPER_REFERENCE
    try:
        text = path.read_text()
    except OSError as e:
        raise ReferenceFileError(f"{path}: cannot be read ({e.strerror})") from None
    return parse(text, path)


def line(obj: Any) -> int | None:
    """The line of a mapping or list of the loaded file (None for one built elsewhere)."""
    found = _SOURCE.get(id(obj))
    return found[1] if found is not None and found[0] is obj else None


def printed(row: dict, quantity: str) -> str:
    """A number of the reference as the file (and the paper) writes it: ``1.00``, not ``1.0``."""
    found = _SOURCE.get(id(row))
    text = found[2].get(quantity) if found is not None and found[0] is row else None
    if text is not None:
        return text
    v = row[quantity]
    return f"{v:g}" if isinstance(v, float) else str(v)


# --- the schema -------------------------------------------------------------------------------------------


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def validate(data: Any, path: Path | str) -> None:
    """Check the shape of every entry; raise a one-line :class:`ReferenceFileError` at the first problem."""
    from .profiles import load as load_profile

    def fail(obj, where: str, problem: str):
        n = line(obj)
        raise ReferenceFileError(f"{path}{f':{n}' if n else ''}: {where}: {problem}")

    if not isinstance(data, dict) or not data:
        raise ReferenceFileError(f"{path}: must be a mapping of entries, got {type(data).__name__}")
    known_params = set(load_profile("paper").as_dict())
    for name, entry in data.items():
        if not isinstance(entry, (dict, list)):
            fail(data, name, f"must be a mapping, got {type(entry).__name__}")
        if name == "inconsistencies":
            if not isinstance(entry, list) or not entry:
                fail(data, name, "must be a non-empty list")
            for i, item in enumerate(entry):
                if not isinstance(item, dict) or set(item) != {"issue", "paper", "this_project"} or not all(
                        isinstance(v, str) and v.strip() for v in item.values()):
                    fail(item if isinstance(item, dict) else entry, f"{name} item {i + 1}",
                         "needs exactly issue, paper and this_project, each a non-empty text")
            continue
        if name == "stated":
            _validate_stated(entry, known_params, fail)
            continue
        _validate_entry(name, entry, known_params, fail)


def _validate_entry(name: str, entry: Any, known_params: set[str], fail) -> None:
    """A comparison entry (or ``configuration``): its fields, then its rows."""
    if not isinstance(entry, dict):
        fail(entry, name, "must be a mapping")
    for field in ("report", "section"):
        if not isinstance(entry.get(field), str) or not entry[field].strip():
            fail(entry, name, f"needs a non-empty text {field!r}")
    if not str(entry["report"])[:1].isdigit():
        fail(entry, name, f"report must name a report section ('1. Controllers'), got {entry['report']!r}")
    keys = entry.get("keys")
    if not isinstance(keys, list) or not keys or not all(isinstance(k, str) for k in keys):
        fail(entry, name, "needs keys: a non-empty list of column names")
    rows = entry.get("rows")
    if not isinstance(rows, list) or not rows:
        fail(entry, name, "needs rows: a non-empty list")
    allowed = {"table", "report", "section", "keys", "rows", "notes", "depends_on", "selected", "choices"}
    extra = set(entry) - allowed - ({"table"} if name == "configuration" else set())
    if extra:
        fail(entry, name, f"unknown field {sorted(extra)[0]!r}; allowed: {', '.join(sorted(allowed))}")
    if name != "configuration" and (not isinstance(entry.get("table"), str) or not entry["table"]):
        fail(entry, name, "needs table: the name of the comparison table its section writes")
    for field in ("notes", "depends_on"):
        if field in entry and (not isinstance(entry[field], list) or not all(isinstance(v, str) for v in entry[field])):
            fail(entry, name, f"{field} must be a list of texts")
    for p in entry.get("depends_on", []):
        if p not in known_params:
            fail(entry, name, f"depends_on names {p!r}, which is not a profile parameter")
    for c in entry.get("choices", []):
        if not isinstance(c, dict) or not isinstance(c.get("note"), str) or set(c) - {"note", "rows"} or \
                not isinstance(c.get("rows", {}), dict) or set(c.get("rows", {})) - set(keys):
            fail(c if isinstance(c, dict) else entry, name,
                 "each of choices needs a note and optionally rows: {key column: value}")
    _validate_rows(name, rows, keys, known_params, fail)


def _validate_rows(name: str, rows: list, keys: list[str], known_params: set[str], fail) -> None:
    seen = set()
    for i, row in enumerate(rows):
        where = f"{name} row {i + 1}"
        if not isinstance(row, dict):
            fail(rows, where, f"must be a mapping, got {type(row).__name__}")
        missing = [k for k in keys if k not in row]
        if missing:
            fail(row, where, f"has no key column {missing[0]!r}")
        ident = tuple(str(row[k]) for k in keys)
        if ident in seen:
            fail(row, where, f"repeats the key {', '.join(ident)}")
        seen.add(ident)
        if name == "configuration":
            if row["parameter"] not in known_params:
                fail(row, where, f"{row['parameter']!r} is not a profile parameter (run_all.py --show-profile)")
            if set(row) != {"parameter", "value"} or not (_number(row["value"]) or isinstance(row["value"], (str, list))):
                fail(row, where, "needs exactly parameter and value (a number, a text or a list)")
            continue
        quantities = [q for q in row if q not in keys and q != NOT_COMPARABLE]
        if not quantities:
            fail(row, where, "states no number")
        for q in quantities:
            if not _number(row[q]):
                fail(row, where, f"{q} must be a finite number, got {row[q]!r}")
            if name != STATISTICS:
                try:
                    rule_for(q)
                except ValueError as e:
                    fail(row, where, str(e))
            elif not any(q in (t + "_p", t + "_p_below") for t in STATISTICS_TESTS):
                fail(row, where, f"{q}: a statistics row states <test>_p or <test>_p_below, "
                     f"tests: {', '.join(STATISTICS_TESTS)}")
        marked = row.get(NOT_COMPARABLE, [])
        if not isinstance(marked, list) or any(m not in quantities for m in marked):
            fail(row, where, f"{NOT_COMPARABLE} must list quantities of this row ({', '.join(quantities)})")


STATED_KINDS = ("setting", "result")


def _validate_stated(entry: Any, known_params: set[str], fail) -> None:
    if not isinstance(entry, list) or not entry:
        fail(entry, "stated", "must be a non-empty list")
    ids = set()
    for i, item in enumerate(entry):
        where = f"stated item {i + 1}"
        if not isinstance(item, dict):
            fail(entry, where, "must be a mapping")
        sid = item.get("id")
        if not isinstance(sid, str) or not sid:
            fail(item, where, "needs an id")
        if sid in ids:
            fail(item, where, f"repeats the id {sid!r}")
        ids.add(sid)
        where = f"stated {sid}"
        if item.get("kind") not in STATED_KINDS:
            fail(item, where, f"kind must be one of {', '.join(STATED_KINDS)}, got {item.get('kind')!r}")
        for field in ("report", "quote"):
            if not isinstance(item.get(field), str) or not item[field].strip():
                fail(item, where, f"needs a non-empty text {field!r}")
        if not isinstance(item.get("line"), int):
            fail(item, where, "needs line: the line of the paper's text")
        paper = item.get("paper")
        ok = (_number(paper) or isinstance(paper, str)
              or (isinstance(paper, list) and paper and all(_number(v) or isinstance(v, str) for v in paper))
              or (isinstance(paper, dict) and set(paper) == {"low", "high"} and all(_number(v) for v in paper.values())
                  and paper["low"] <= paper["high"]))
        if not ok:
            fail(item, where, "paper must be a number, a text, a non-empty list, or {low, high} with low <= high")
        allowed = {"id", "kind", "report", "paper", "quote", "line", "parameter", "code", "table", "where", "column",
                   "aggregate", "unmapped", "depends_on", "choice", "comment"}
        if set(item) - allowed:
            fail(item, where, f"unknown field {sorted(set(item) - allowed)[0]!r}; allowed: {', '.join(sorted(allowed))}")
        if not str(item["report"])[:1].isdigit():
            fail(item, where, f"report must name a report section ('1. Controllers'), got {item['report']!r}")
        for p in item.get("depends_on", []):
            if p not in known_params:
                fail(item, where, f"depends_on names {p!r}, which is not a profile parameter")
        sources = [k for k in ("parameter", "code", "table", "unmapped") if k in item]
        if len(sources) != 1:
            fail(item, where, "needs exactly one of parameter, code, table or unmapped")
        if "parameter" in item and item["parameter"] not in known_params:
            fail(item, where, f"parameter {item['parameter']!r} is not a profile parameter")
        if "code" in item and (not isinstance(item["code"], str) or ":" not in item["code"]):
            fail(item, where, "code must be 'module:attribute'")
        if "table" in item:
            if item["kind"] != "result":
                fail(item, where, "a table is where a result is measured: kind must be result")
            if not isinstance(item.get("column"), str):
                fail(item, where, "a result read from a table needs column")
            if not isinstance(item.get("where", {}), dict):
                fail(item, where, "where must be a mapping of column: value")
            if item.get("aggregate", "one") not in ("one", "min", "max", "mean", "span"):
                fail(item, where, "aggregate must be one, min, max, mean or span")
            if item.get("aggregate") == "span" and not isinstance(item.get("paper"), dict):
                fail(item, where, "aggregate span needs a stated range as paper ({low: ..., high: ...})")


# --- lookups -----------------------------------------------------------------------------------------


def entry(name: str, ref: dict[str, Any] | None = None) -> dict[str, Any]:
    ref = load() if ref is None else ref
    if name not in ref:
        raise KeyError(f"paper reference: no entry {name!r}; have {', '.join(ref)}")
    return ref[name]


def frame(name: str) -> pd.DataFrame:
    """The paper's rows of one entry as a table."""
    return pd.DataFrame(entry(name)["rows"])


def notes(name: str) -> list[str]:
    return list(entry(name).get("notes", []))


# --- comparisons ---------------------------------------------------------------------------------------


def compare(name: str, this_run: pd.DataFrame, ref: dict[str, Any] | None = None) -> pd.DataFrame:
    """Long table: one row per (key columns, quantity) with ``paper`` (as printed), ``this_run`` and
    ``difference``.

    Every quantity the paper gives for a row is compared with the same column of ``this_run``; where this
    run has no number, ``this_run`` and ``difference`` say why (never an empty cell). ``ref``: the parsed
    reference (default: the file)."""
    e = entry(name, ref)
    if name == STATISTICS:
        return _compare_statistics(e, this_run)
    keys = list(e["keys"])
    rows = []
    for prow in e["rows"]:
        match = this_run
        for k in keys:
            match = match[match[k].astype(str) == str(prow[k])] if k in match else match.iloc[0:0]
        for q in prow:
            if q in keys or q == NOT_COMPARABLE:
                continue
            raw = match[q].iloc[0] if len(match) and q in match else None
            value = pd.to_numeric(raw, errors="coerce") if raw is not None else float("nan")
            if pd.isna(value) and len(match) and f"{q}_text" in match:  # a typed table's reason (hr.report.page.typed)
                raw = match[f"{q}_text"].iloc[0] if isinstance(match[f"{q}_text"].iloc[0], str) else raw
            base = {**{k: prow[k] for k in keys}, "quantity": q, "paper": printed(prow, q)}
            if pd.isna(value):
                why = (raw if isinstance(raw, str) and raw else "not measured: this run has no such row" if not len(match)
                       else f"not measured: this run has no {q}")
                rows.append({**base, "this_run": why, "difference": why})
                continue
            rows.append({**base, "this_run": float(value), "difference": float(value) - float(prow[q])})
    return pd.DataFrame(rows)


def _compare_statistics(e: dict, table: pd.DataFrame) -> pd.DataFrame:
    """The paper's conclusions (significant or not at 0.05) beside this run's p-values: one row per
    (pair, test)."""
    rows = []
    for prow in e["rows"]:
        mine = table[table.pair == prow["pair"]] if "pair" in table else table.iloc[0:0]
        for test, col in STATISTICS_TESTS.items():
            if f"{test}_p_below" in prow:
                q, paper_sig = f"{test}_p_below", True
                paper_text = f"p < {printed(prow, q)}"
            elif f"{test}_p" in prow:
                q = f"{test}_p"
                paper_text, paper_sig = f"p = {printed(prow, q)}", bool(prow[q] < ALPHA)
            else:
                continue
            p = pd.to_numeric(mine[col].iloc[0], errors="coerce") if len(mine) and col in mine else float("nan")
            base = {"pair": prow["pair"], "test": test, "quantity": q, "paper": paper_text}
            if pd.notna(p) and math.isfinite(p):
                rows.append({**base, "this_run_p": float(p), "same_conclusion_at_0.05": bool((p < ALPHA) == paper_sig)})
            else:
                why = "not run: this run has no such pair" if not len(mine) else "not run: too few samples"
                rows.append({**base, "this_run_p": why, "same_conclusion_at_0.05": why})
    return pd.DataFrame(rows)
