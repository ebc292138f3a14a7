"""What stopped runs leave behind, and cleaning it up.

Every temporary thing a run creates carries the id of the process that owns it: artifact builds
(``.tmp-<name>-<pid>-<hex>``), artifacts set aside while their replacement moves in
(``.stale-<name>-<pid>-<hex>``), atomic file writes (``.<file>.<pid>.<hex>.part``), the driver's
progress file and running folder (``.progress-<pid>.jsonl``, ``.running-<pid>/``) and each notebook
kernel's connection file and sockets (``<tmp>/hr-kernels/<pid>-<hex>/``). A run that ends normally removes
its own; :func:`clean` removes those whose process is gone (a run killed by Ctrl-C, a crash, a power cut)
and never touches another live run's.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path

_PID_PATTERNS = (
    re.compile(r"^\.tmp-.+-(\d+)-[0-9a-f]{8}$"),
    re.compile(r"^\.stale-.+-(\d+)-[0-9a-f]{8}$"),
    re.compile(r"^\..+\.(\d+)\.[0-9a-f]{8}\.part$"),
    re.compile(r"^\.progress-(\d+)\.jsonl$"),
    re.compile(r"^\.running-(\d+)$"),
    re.compile(r"^(\d+)-[0-9a-f]{32}$"),  # kernel folders
)


def kernels_dir() -> Path:
    return Path(tempfile.gettempdir()) / "hr-kernels"


def alive(pid: int) -> bool:
    """Whether a process with this id exists (on this machine)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def owner(name: str) -> int | None:
    """The process id a temporary name carries, or None if ``name`` is not one of ours."""
    for pattern in _PID_PATTERNS:
        m = pattern.match(name)
        if m:
            return int(m.group(1))
    return None


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def clean(folders: list[Path]) -> list[Path]:
    """Remove, under each of ``folders`` (searched two levels deep), what processes that no longer exist
    left; returns what was removed."""
    removed = []
    for top in folders:
        if not top.is_dir():
            continue
        candidates = [p for p in top.iterdir()] + [p for d in top.iterdir() if d.is_dir() and not
                                                    d.name.startswith(".") for p in d.iterdir()]
        for path in candidates:
            pid = owner(path.name)
            if pid is not None and not alive(pid):
                _remove(path)
                removed.append(path)
    return removed


def clean_own(folders: list[Path]) -> None:
    """Remove what this process created under ``folders`` (at the end of a run, interrupted or not)."""
    me = os.getpid()
    for top in folders:
        if top.is_dir():
            for path in top.iterdir():
                if owner(path.name) == me:
                    _remove(path)


def stop_children() -> int:
    """Kill this process's child processes (the notebook kernel of an interrupted run; its pool workers end
    with it). Returns how many were signalled."""
    import signal

    me, n = os.getpid(), 0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == me:
            try:
                os.kill(int(stat.parent.name), signal.SIGKILL)
                n += 1
            except ProcessLookupError:
                pass
    return n
