"""The scoring rules: how near to the paper a number of this run must be, by the kind of number.

One rule per kind (:data:`RULES`, the first whose pattern matches the quantity's name) gives a tolerance and
a verdict (:func:`verdict`). Below both users: the reference file's validator (:mod:`hr.report.reference`: every
quantity it states must have a rule) and the scorecard (:mod:`hr.report.scorecard`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Callable

import pandas as pd

REPRODUCED, NOT_REPRODUCED, NOT_COMPARABLE_VERDICT = "reproduced", "not reproduced", "not comparable"
VERDICTS = (REPRODUCED, NOT_REPRODUCED, NOT_COMPARABLE_VERDICT)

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
    Rule(r"_over_|ratio", "ratio of costs", "within 50 %", _rel(0.5)),
    Rule(r"episodes|transitions|interval|^value$", "count / setting", "exact", _abs(1e-9)),
)


def rule_for(quantity: str) -> Rule:
    for rule in RULES:
        if re.search(rule.pattern, quantity):
            return rule
    raise ValueError(f"quantity: no scorecard rule matches {quantity!r}; add one to hr.report.scoring.RULES")


def verdict(quantity: str, paper: float, this_run: float) -> tuple[str, str, str]:
    """(verdict, tolerance text, reason) for one number."""
    rule = rule_for(quantity)
    if rule.within is None:
        return NOT_COMPARABLE_VERDICT, rule.tolerance, rule.reason
    if this_run is None or (isinstance(this_run, float) and math.isnan(this_run)) or pd.isna(this_run):
        return NOT_COMPARABLE_VERDICT, rule.tolerance, "not measured by this profile"
    ok = rule.within(float(paper), float(this_run))
    return (REPRODUCED if ok else NOT_REPRODUCED), rule.tolerance, ""
