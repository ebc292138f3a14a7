"""Every folder the project reads or writes, in one place.

Inputs that ship with the repository (the notebooks, ``data/paper_reference.yaml``) are found from the
repository root. Generated outputs go under the *output root* ``root``, the run's
(``hr.report.runenv.RunSettings.root``: the repository root unless ``run_all.py --output-root`` names another
folder; the tests use it to build into a temporary folder):

    <output root>/data/<profile>/            cached artifacts, one folder per stage
    <output root>/data/<profile>/tables/     every table of the report as CSV
    <output root>/figures/<profile>/         every figure of the report as PNG
    <output root>/reports/<profile>/         executed notebooks and report.html
"""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[3]  # src/hr/report/paths.py
NOTEBOOKS_DIR = REPO_ROOT / "notebooks"
PAPER_REFERENCE = REPO_ROOT / "data" / "paper_reference.yaml"


def data_dir(profile: str, root: Path) -> Path:
    return root / "data" / profile


def tables_dir(profile: str, root: Path) -> Path:
    return data_dir(profile, root) / "tables"


def figures_dir(profile: str, root: Path) -> Path:
    return root / "figures" / profile


def reports_dir(profile: str, root: Path) -> Path:
    return root / "reports" / profile
