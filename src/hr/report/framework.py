"""The paper's Tables 3 and 4, generated from the code that computes them.

:data:`METRICS` lists every metric of Table 3 with the function that computes it here; :func:`table3`
shows each function's qualified name and the first line of its docstring, so a renamed or removed
function breaks the table instead of leaving it stale. :func:`table4` derives the experimental stages
from the jobs a profile actually runs (``hr.report.plan``): artifacts per stage, and their kinds.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Callable

import pandas as pd

from .. import envs, metrics, rollout
from ..controllers import evaluation
from .sections import hybrid as hybrid_section


@dataclass(frozen=True)
class Metric:
    category: str
    metric: str
    purpose: str  # the paper's words, Table 3
    computed_by: Callable


METRICS: tuple[Metric, ...] = (
    Metric("Task Performance", "Success Rate", "Task completion reliability", metrics.is_success),
    Metric("Task Performance", "Success Rate (any-time, final-state)", "Task completion reliability",
           rollout.HybridRecord.summary),
    Metric("Task Performance", "Mean Reward", "Control quality", evaluation.summarize),
    Metric("Task Performance", "Episode Length", "Efficiency of convergence", evaluation.run_episodes),
    Metric("Task Performance", "Goal Distance", "Continuous performance measure", envs.goal_distance),
    Metric("Prediction Accuracy", "MSE", "Absolute prediction error", metrics.mse_per_axis),
    Metric("Prediction Accuracy", "R^2 (x, y, z)", "Variance explained per axis", metrics.r2_per_axis),
    Metric("Prediction Accuracy", "Drift", "Error accumulation over time", rollout.drift),
    Metric("Efficiency", "Inference Time", "Runtime cost", hybrid_section.step_costs),
    Metric("Efficiency", "Speedup", "Efficiency gain vs baseline", hybrid_section.hybrid_speedups),
)

STAGES = {  # the paper's Table 4 (purpose in its words) -> the artifacts that realize it
    ("validation", "one_step"): ("One-step validation", "Local transition accuracy"),
    ("validation", "drift"): ("Drift evaluation", "Error accumulation over time"),
    ("validation", "imagination"): ("Imagination-only rollout", "Model usability as simulator"),
    ("hybrid", None): ("Hybrid benchmark", "Efficiency vs performance tradeoff"),
    ("engine", None): ("Fast engine (beyond the paper)", "Speed limit of hybrid rollout, same accuracy"),
}


def _first_line(fn: Callable) -> str:
    doc = inspect.getdoc(fn) or ""
    return doc.splitlines()[0] if doc else ""


def table3() -> pd.DataFrame:
    """Table 3: category, metric, purpose, and the function that computes it (with its docstring)."""
    return pd.DataFrame([{"category": m.category, "metric": m.metric, "purpose": m.purpose,
                          "computed_by": f"{m.computed_by.__module__}.{m.computed_by.__qualname__}",
                          "definition": _first_line(m.computed_by)} for m in METRICS])


def table4(plan: pd.DataFrame) -> pd.DataFrame:
    """Table 4 from a profile's plan (``hr.report.plan.plan``): each experimental stage, its purpose, the report
    section that runs it, how many artifacts this profile builds for it, and their kinds."""
    rows = []
    for (stage, kind), (experiment, purpose) in STAGES.items():
        if kind is None:
            sub = plan[plan.stage == stage]
        else:
            sub = plan[(plan.stage == stage) & plan.artifact.str.contains(f"-{kind}-")]
        kinds = sorted({a.split("-")[-2] for a in sub.artifact})
        rows.append({"experiment_type": experiment, "purpose": purpose,
                     "report_section": ", ".join(sorted(sub.section.unique())), "artifacts": int(len(sub)),
                     "kinds": ", ".join(kinds)})
    return pd.DataFrame(rows)


def check_tests_covered(plan: pd.DataFrame) -> None:
    """Every validation test and every hybrid and engine stage that the plan builds has a row in Table 4
    (raises otherwise)."""
    kinds = {a.split("-")[-2] for a in plan[plan.stage == "validation"].artifact}
    missing = sorted(k for k in kinds if ("validation", k) not in STAGES)
    missing += [s for s in ("hybrid", "engine") if s in set(plan.stage) and (s, None) not in STAGES]
    if missing:
        raise AssertionError(f"Table 4: stages without a row: {missing}")
