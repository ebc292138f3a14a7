"""The run's settings that must cross process boundaries, in one place.

``run_all.py`` runs each notebook in a kernel process, and the kernel runs trials in pool or Ray worker
processes; what they must know about the run travels as these environment variables, set by the driver
for the length of the run only (:func:`exported`: calling :func:`hr.cli.main` in a process leaves nothing
set) and read through :func:`get`. Everything else is passed explicitly: the profile and overrides as
papermill parameters, the store in each job. (``HR_NUMERICS`` belongs to :mod:`hr.numerics`: it must be
in place before MKL starts.)
"""

from __future__ import annotations

import contextlib
import os
from typing import Iterator

VARIABLES = {
    "HR_PROFILE": "the profile a notebook uses when its profile parameter is None (the notebook tests set it)",
    "HR_OUTPUT_ROOT": "where data/, figures/ and reports/ are written (--output-root)",
    "HR_EXECUTOR": "where independent trials run: local or ray (--executor)",
    "HR_RAY_ADDRESS": "the Ray cluster to join (--ray-address)",
    "HR_FORCE_SINCE": "rebuild artifacts created before this unix time (--force: the run's start)",
    "HR_CACHE_ONLY": "1: never build, a missing artifact is an error",
    "HR_PROGRESS_FILE": "the driver's progress file, which stages and workers append to",
}


def get(name: str) -> str | None:
    """The value of one run variable, None when unset or empty."""
    if name not in VARIABLES:
        raise KeyError(f"run variable: unknown {name!r}; known: {', '.join(VARIABLES)}")
    return os.environ.get(name) or None


def flag(name: str) -> bool:
    return (get(name) or "0") != "0"


def inherited() -> dict[str, str]:
    """The run variables of this process, for a worker to start with."""
    return {k: v for k in VARIABLES if (v := os.environ.get(k))}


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
