"""The paper's reported numbers (``data/paper_reference.yaml``) and this run's values beside them."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import pandas as pd
import yaml

from . import paths

NOT_COMPARABLE = "not_comparable"  # a row's list of quantities that cannot be compared (see the entry's notes)
META = ("configuration", "inconsistencies")  # entries that are not per-section comparisons


@lru_cache(maxsize=1)
def load() -> dict[str, Any]:
    """The whole reference file: one entry per compared paper section, plus ``configuration`` (the
    settings the paper states) and ``inconsistencies`` (with what this project did)."""
    with open(paths.PAPER_REFERENCE) as fh:
        return yaml.safe_load(fh)


def entry(name: str) -> dict[str, Any]:
    ref = load()
    if name not in ref:
        raise KeyError(f"paper reference: no entry {name!r}; have {', '.join(ref)}")
    return ref[name]


def frame(name: str) -> pd.DataFrame:
    """The paper's rows of one entry as a table."""
    return pd.DataFrame(entry(name)["rows"])


def compare(name: str, this_run: pd.DataFrame) -> pd.DataFrame:
    """Long table: one row per (key columns, quantity) with ``paper``, ``this_run`` and ``difference``.

    Every numeric quantity the paper gives for a row is compared with the same column of ``this_run``;
    where this run has no number, ``this_run`` and ``difference`` say why (never an empty cell).
    """
    e = entry(name)
    keys = list(e["keys"])
    paper = frame(name)
    rows = []
    for _, prow in paper.iterrows():
        match = this_run
        for k in keys:
            match = match[match[k] == prow[k]]
        for q in paper.columns:
            if q in keys or q == NOT_COMPARABLE or not isinstance(prow[q], (int, float)) or pd.isna(prow[q]):
                continue
            raw = match[q].iloc[0] if len(match) and q in match else None
            value = pd.to_numeric(raw, errors="coerce") if raw is not None else float("nan")
            if pd.isna(value):
                why = (raw if isinstance(raw, str) and raw else "not measured: this run has no such row" if not len(match)
                       else f"not measured: this run has no {q}")
                rows.append({**{k: prow[k] for k in keys}, "quantity": q, "paper": float(prow[q]), "this_run": why,
                             "difference": why})
                continue
            rows.append({**{k: prow[k] for k in keys}, "quantity": q, "paper": float(prow[q]), "this_run": float(value),
                         "difference": float(value) - float(prow[q])})
    return pd.DataFrame(rows)


def notes(name: str) -> list[str]:
    return list(entry(name).get("notes", []))
