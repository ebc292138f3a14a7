"""Compare the tables of two runs, timing aside: ``python -m hr.report.compare ROOT_A ROOT_B [--profile smoke]``.

A refactor must not change the report's numbers: every table of ``ROOT_A/data/<profile>/tables`` must equal
the same table of ``ROOT_B`` once the columns and rows that measure time on this machine are left out
(:data:`TIMING`; tables whose rows are chosen by measured speedups, :data:`TIMED_TABLES`, are skipped).
Prints one line per table and exits 1 if any differs or is missing on one side. The determinism tests use
the same rules.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import pandas as pd

# Columns and rows that measure time on this machine; everything else must repeat exactly for a seed.
TIMING = re.compile(r"wall|cpu|_ms|^ms_|runtime|speedup|welch|implied|simulator_over|per_s|fit_s|seconds")
# Tables whose rows are chosen by measured speedups (which configuration is fastest or dominates), or
# count verdicts that include speedups, and the run's own cost table.
TIMED_TABLES = {"fidelity_goal", "fidelity_dominating", "scorecard_counts", "run_costs", "run_costs_last_build",
                "run_notebooks", "run_notebooks_last_build", "at_a_glance",
                # section 9's choice: the candidates are those at 3x or more, so which are chosen depends on CPU time
                "contact_candidates", "contact_decision", "contact_controller_choice", "contact_controller_claim",
                # section 10: the component and step costs, and what is chosen or priced from them
                "simulators_costs", "simulators_steps", "simulators_pays_up_to", "simulators_break_even"}


def untimed(df: pd.DataFrame) -> pd.DataFrame:
    """A table without its timing columns and the rows that name a timing quantity."""
    df = df[[c for c in df.columns if not TIMING.search(str(c))]]
    text = df.select_dtypes(include=["object", "str"])
    if len(text.columns):
        df = df[~text.apply(lambda col: col.astype(str).str.contains(TIMING)).any(axis=1)]
    return df.reset_index(drop=True)


def tables(folder: Path) -> dict[str, pd.DataFrame]:
    """Every table under ``folder`` (``measured/`` included), timing left out, by relative name."""
    out = {}
    for p in sorted(folder.rglob("*.csv")):
        name = p.relative_to(folder).with_suffix("").as_posix()
        if p.stem not in TIMED_TABLES:
            out[name] = untimed(pd.read_csv(p))
    return out


def compare(a: Path, b: Path) -> list[tuple[str, str]]:
    """(table, verdict) for every table of either folder: ``equal``, ``differs: ...`` or ``only in ...``."""
    ta, tb = tables(a), tables(b)
    out = []
    for name in sorted(set(ta) | set(tb)):
        if name not in tb or name not in ta:
            out.append((name, f"only in {'the first' if name in ta else 'the second'}"))
            continue
        x, y = ta[name], tb[name]
        if list(x.columns) != list(y.columns):
            out.append((name, f"differs: columns {sorted(set(x.columns) ^ set(y.columns)) or 'in another order'}"))
        elif x.shape != y.shape:
            out.append((name, f"differs: {x.shape[0]} rows against {y.shape[0]}"))
        else:
            try:
                pd.testing.assert_frame_equal(x, y, check_dtype=False, rtol=0, atol=0)
                out.append((name, "equal"))
            except AssertionError as e:
                out.append((name, "differs: " + " ".join(str(e).split())[:200]))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hr.report.compare", description=__doc__.split("\n\n")[0])
    p.add_argument("first", type=Path, help="output root of the first run")
    p.add_argument("second", type=Path, help="output root of the second run")
    p.add_argument("--profile", default="smoke")
    args = p.parse_args(argv)
    folders = [root / "data" / args.profile / "tables" for root in (args.first, args.second)]
    for f in folders:
        if not f.is_dir():
            p.error(f"{f}: no tables there")
    rows = compare(*folders)
    for name, verdict in rows:
        print(f"{name:45} {verdict}")
    bad = [r for r in rows if r[1] != "equal"]
    print(f"{len(rows) - len(bad)} of {len(rows)} tables equal (timing columns and rows aside)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
