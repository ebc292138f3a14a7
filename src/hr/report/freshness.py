"""Whether a notebook's executed copy is still the one this run would produce, so that a rerun that changes
nothing does nothing (as Ploomber and DVC skip unchanged tasks).

A notebook's fingerprint is a digest of everything its execution depends on: the notebook's source, its
parameters (profile and overrides), the library's and the report's code (every ``.py`` under ``src/hr/``), the
paper's reference numbers (``data/paper_reference.yaml``), the installed packages' versions, every artifact of
the profile's store (each ``manifest.json``, and each file's size and modification time: a rebuilt or damaged
artifact changes them), and for the notebooks that read
the others' tables (:data:`hr.report.cli.AFTER_ALL_BEFORE`: the scorecard) those tables. The driver does not
track which artifacts a notebook reads, so any changed artifact makes every notebook stale: conservative, never
stale-but-skipped. The fingerprint is written beside the executed copy (``<notebook>.ipynb.fingerprint``) once
that copy is in place; a notebook is fresh when both exist and the fingerprint matches."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from . import paths
from .store import write_text_atomic

SUFFIX = ".fingerprint"


def _digest_files(files, root: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(files):
        h.update(str(f.relative_to(root)).encode())
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def code_digest() -> str:
    """The library's and the report's code, and the paper's reference numbers."""
    src = paths.REPO_ROOT / "src" / "hr"
    files = [p for p in src.rglob("*.py") if "__pycache__" not in p.parts]
    return _digest_files(files + [paths.REPO_ROOT / "data" / "paper_reference.yaml"], paths.REPO_ROOT)


def store_digest(data_dir: Path) -> str:
    """The profile's store as it is on disk (tables left out: the notebooks write them): every artifact's
    manifest by content, and every file of every artifact by size and modification time, so that a damaged or
    replaced file (which the store would rebuild on load, by its sha256) makes the notebooks stale too."""
    if not data_dir.exists():
        return ""
    files = sorted(p for p in data_dir.rglob("*") if p.is_file() and not _skipped(p.relative_to(data_dir).parts))
    h = hashlib.sha256(_digest_files([p for p in files if p.name == "manifest.json"], data_dir).encode())
    for p in files:
        st = p.stat()
        h.update(f"{p.relative_to(data_dir)}\0{st.st_size}\0{st.st_mtime_ns}\0".encode())
    return h.hexdigest()


def _skipped(parts: tuple[str, ...]) -> bool:
    """The store's own bookkeeping (``.locks``, temporary folders: names starting with a dot) and the tables."""
    return "tables" in parts or any(p.startswith(".") for p in parts)


def tables_digest(tables_dir: Path) -> str:
    files = list((tables_dir / "measured").glob("*.csv")) if (tables_dir / "measured").exists() else []
    return _digest_files(files, tables_dir)


def fingerprint(notebook: Path, parameters: dict[str, Any], *, code: str, store: str, versions: dict[str, str],
                tables: str = "") -> str:
    """The digest of one notebook's execution's inputs (module docstring)."""
    h = hashlib.sha256()
    for part in (notebook.read_bytes(), json.dumps(parameters, sort_keys=True, default=str).encode(), code.encode(),
                 store.encode(), json.dumps(versions, sort_keys=True).encode(), tables.encode()):
        h.update(hashlib.sha256(part).digest())
    return h.hexdigest()


def marker(executed: Path) -> Path:
    return executed.with_name(executed.name + SUFFIX)


def is_fresh(executed: Path, print_: str) -> bool:
    """Whether ``executed`` exists and was made from inputs with the fingerprint ``print_``."""
    m = marker(executed)
    return executed.exists() and m.exists() and m.read_text().strip() == print_


def record(executed: Path, print_: str) -> None:
    """Mark ``executed`` (just moved into place) as made from inputs with the fingerprint ``print_``."""
    write_text_atomic(marker(executed), print_ + "\n")


def forget(executed: Path) -> None:
    """A notebook about to run again: its old fingerprint goes first, so a failed run leaves it stale."""
    marker(executed).unlink(missing_ok=True)


class Checker:
    """The fingerprints of one run's notebooks: code and package versions read once, the store (and the tables
    the ``after_all`` notebooks read) each time a fingerprint is asked for, since builds and notebooks change them."""

    def __init__(self, profile: str, overrides: dict[str, Any], data_dir: Path, tables_dir: Path, reports: Path,
                 after_all: tuple[str, ...] = ()):
        from .store import package_versions

        self.parameters = {"profile": profile, "overrides": overrides}
        self.data_dir, self.tables_dir, self.reports, self.after_all = data_dir, tables_dir, reports, after_all
        self.code, self.versions = code_digest(), package_versions()

    def print_of(self, notebook: Path, store: str | None = None) -> str:
        tables = tables_digest(self.tables_dir) if notebook.stem in self.after_all else ""
        return fingerprint(notebook, self.parameters, code=self.code, versions=self.versions, tables=tables,
                           store=store_digest(self.data_dir) if store is None else store)

    def stale(self, selected: list[Path]) -> list[Path]:
        """The notebooks of ``selected`` whose executed copy is missing or was made from other inputs; a notebook
        of ``after_all`` is stale too where any notebook before it is."""
        store = store_digest(self.data_dir)
        out = [nb for nb in selected if not is_fresh(self.reports / nb.name, self.print_of(nb, store))]
        for nb in selected:
            if nb.stem in self.after_all and nb not in out and any(b in out for b in selected[:selected.index(nb)]):
                out.append(nb)
        return [nb for nb in selected if nb in out]
