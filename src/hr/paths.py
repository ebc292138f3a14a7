"""Every folder the project reads or writes, in one place.

Inputs that ship with the repository (the notebooks, ``data/paper_reference.yaml``) are found from the
repository root. Generated outputs go under the *output root*, which is the repository root unless the
environment variable ``HR_OUTPUT_ROOT`` names another folder (``run_all.py --output-root`` sets it; the
tests use it to build into a temporary folder):

    <output root>/data/<profile>/            cached artifacts, one folder per stage
    <output root>/data/<profile>/tables/     every table of the report as CSV
    <output root>/figures/<profile>/         every figure of the report as PNG
    <output root>/reports/<profile>/         executed notebooks and report.html
"""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS_DIR = REPO_ROOT / "notebooks"
PAPER_REFERENCE = REPO_ROOT / "data" / "paper_reference.yaml"


def output_root() -> Path:
    """The folder under which data/, figures/ and reports/ are generated."""
    from . import runenv

    return Path(runenv.get("HR_OUTPUT_ROOT") or REPO_ROOT).resolve()


def data_dir(profile: str) -> Path:
    return output_root() / "data" / profile


def tables_dir(profile: str) -> Path:
    return data_dir(profile) / "tables"


def figures_dir(profile: str) -> Path:
    return output_root() / "figures" / profile


def reports_dir(profile: str) -> Path:
    return output_root() / "reports" / profile
