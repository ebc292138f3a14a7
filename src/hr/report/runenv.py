"""The run's settings, passed as one object; environment variables only where a process must be told.

:class:`RunSettings` is the run state (output root, executor, Ray address, force time, cache-only, progress
file, default profile). The driver builds it from its arguments; library code receives it through
:class:`hr.report.context.Context` (``ctx.run``) and never reads the environment itself.

``run_all.py`` runs each notebook in a kernel process, and the kernel runs trials in pool or Ray worker
processes; those processes are told the settings as the ``HR_*`` variables below, set by the driver for the
length of the run only (:func:`exported`: calling :func:`hr.report.cli.main` in a process leaves nothing set).
A process reads them once, in :meth:`RunSettings.from_environment` (a notebook's ``Context.create``, a
worker's progress lines). Everything else is passed explicitly: the profile and overrides as papermill
parameters, the store in each job. (``HR_NUMERICS`` belongs to :mod:`hr.numerics`: it must be in place
before MKL starts.)
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

VARIABLES = {
    "HR_PROFILE": "the profile a notebook uses when its profile parameter is None (the notebook tests set it)",
    "HR_OUTPUT_ROOT": "where data/, figures/ and reports/ are written (--output-root)",
    "HR_EXECUTOR": "where independent trials run: local or ray (--executor)",
    "HR_RAY_ADDRESS": "the Ray cluster to join (--ray-address)",
    "HR_FORCE_SINCE": "rebuild artifacts created before this unix time (--force: the run's start)",
    "HR_CACHE_ONLY": "1: never build, a missing artifact is an error",
    "HR_PROGRESS_FILE": "the driver's progress file, which stages and workers append to",
    "HR_PHASE_LOG": "a file the driver, its kernels and pools append one line to per phase (tests of stopping a run)",
    "HR_SIMULATOR_STEP_S": "this machine's PyBullet step in seconds, for --plan's estimates (unset: measured, about 1 s)",
    "HR_COMPUTE_UNIT_S": "this machine's compute probe in seconds, for --plan's estimates (unset: measured, about 0.1 s)",
}


@dataclass(frozen=True)
class RunSettings:
    """The state of one run; ``RunSettings()`` is an interactive session's (outputs under the repository)."""

    output_root: Path | None = None  # None: the repository root
    executor: str = "local"
    ray_address: str | None = None
    force_since: float | None = None
    cache_only: bool = False
    progress_file: str | None = None
    profile: str | None = None  # the profile a notebook uses when its profile parameter is None

    @property
    def root(self) -> Path:
        """The folder under which data/, figures/ and reports/ are generated."""
        from .paths import REPO_ROOT

        return Path(self.output_root or REPO_ROOT).resolve()

    @classmethod
    def from_environment(cls) -> "RunSettings":
        """What this process was told (the one reader of the HR_ variables)."""
        force = get("HR_FORCE_SINCE")
        root = get("HR_OUTPUT_ROOT")
        return cls(output_root=Path(root) if root else None, executor=get("HR_EXECUTOR") or "local",
                   ray_address=get("HR_RAY_ADDRESS"), force_since=float(force) if force else None,
                   cache_only=flag("HR_CACHE_ONLY"), progress_file=get("HR_PROGRESS_FILE"),
                   profile=get("HR_PROFILE"))

    def variables(self) -> dict[str, str | None]:
        """The HR_ variables that tell a kernel or worker process these settings (None: unset)."""
        return {"HR_OUTPUT_ROOT": str(self.output_root) if self.output_root else None,
                "HR_EXECUTOR": self.executor if self.executor != "local" else None,
                "HR_RAY_ADDRESS": self.ray_address, "HR_FORCE_SINCE": repr(self.force_since) if self.force_since else None,
                "HR_CACHE_ONLY": "1" if self.cache_only else None, "HR_PROGRESS_FILE": self.progress_file,
                "HR_PROFILE": self.profile}


def get(name: str) -> str | None:
    """The value of one run variable, None when unset or empty."""
    if name not in VARIABLES:
        raise KeyError(f"run variable: unknown {name!r}; known: {', '.join(VARIABLES)}")
    return os.environ.get(name) or None


def flag(name: str) -> bool:
    return (get(name) or "0") != "0"


def log_phase(text: str) -> None:
    """Append ``<unix time> <pid> <text>`` to ``$HR_PHASE_LOG``, if set (one write: lines of processes
    writing at once do not mix); never fails."""
    path = get("HR_PHASE_LOG")
    if path:
        import time

        try:
            fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            try:
                os.write(fd, f"{time.time():.3f} {os.getpid()} {text}\n".encode())
            finally:
                os.close(fd)
        except OSError:
            pass


@contextlib.contextmanager
def exported(**values: str | None) -> Iterator[None]:
    """Set run variables (None: unset) for the block; the previous values are restored afterwards."""
    unknown = [k for k in values if k not in VARIABLES and k != "MPLBACKEND"]
    if unknown:
        raise KeyError(f"run variable: unknown {unknown[0]!r}; known: {', '.join(VARIABLES)}")
    before = {k: os.environ.get(k) for k in values}
    try:
        for k, v in values.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = str(v)
        yield
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
