"""Progress of long stages, shown where the user is looking.

Under ``run_all.py`` (``HR_PROGRESS_FILE`` set) every stage, worker processes included, appends one JSON
line per update to that file and the driver draws the bars in its terminal, so executed notebooks stay
free of progress noise. Run interactively, nothing is written and the notebook shows a plain ``tqdm``
bar over finished trials (see :mod:`hr.report.executor`).
"""

from __future__ import annotations

import functools
import json
import time
from typing import Callable

from . import runenv

ENV = "HR_PROGRESS_FILE"


def enabled() -> bool:
    return bool(runenv.get(ENV))


def report(stage: str, done: int, total: int, note: str = "") -> None:
    path = runenv.get(ENV)
    if not path:
        return
    line = json.dumps({"t": time.time(), "stage": stage, "done": int(done), "total": int(total), "note": note})
    with open(path, "a") as fh:  # one short write per line: appends from several processes interleave whole
        fh.write(line + "\n")


def reporter(stage: str) -> Callable[[int, int], None]:
    """``report(stage, done, total)`` as the callback a library training takes (``progress=``)."""
    return functools.partial(report, stage)


def notice(text: str) -> None:
    """Something the user should see (e.g. a corrupt artifact being rebuilt): once, in the driver's terminal
    under ``run_all.py``, else on this process's stderr."""
    import sys

    path = runenv.get(ENV)
    if path:
        with open(path, "a") as fh:
            fh.write(json.dumps({"t": time.time(), "notice": text}) + "\n")
    else:
        print(text, file=sys.stderr)


def cost(line: dict) -> None:
    """One stage's cost line (:mod:`hr.report.costs`) for the driver's ``run_costs`` table; nothing when no driver
    listens."""
    path = runenv.get(ENV)
    if path:
        with open(path, "a") as fh:
            fh.write(json.dumps({"t": time.time(), "cost": line}) + "\n")
