"""What stopped runs leave behind, and cleaning it up.

Every temporary thing a run creates carries the id of the process that owns it: artifact builds
(``.tmp-<name>-<pid>-<hex>``), artifacts set aside while their replacement moves in
(``.stale-<name>-<pid>-<hex>``), atomic file writes (``.<file>.<pid>.<hex>.part``), the driver's
progress file and running folders (``.progress-<pid>.jsonl``, ``.running-<pid>-<notebook>/``) and each notebook
kernel's connection file and sockets (``<tmp>/hr-kernels/<pid>-<hex>/``). A run that ends normally removes
its own; :func:`clean` removes those whose process is gone (a run killed by Ctrl-C, a crash, a power cut)
and never touches another live run's.

Processes are handled the same way. Every process of a run (the notebook kernels, their pool workers, Ray's
processes) carries the run's progress file, ``HR_PROGRESS_FILE=.../.progress-<driver pid>.jsonl``, in its
environment. A stopped driver kills its own (:func:`stop_descendants`); each of them also dies with its parent
(``PR_SET_PDEATHSIG``, :mod:`hr.report.kernel` and :mod:`hr.report.executor`), and :func:`stop_orphans` stops what is left
of a run whose driver is gone (whatever killed it), never a live run's.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import sys
import tempfile
import threading
from pathlib import Path
from typing import Iterator

_PID_PATTERNS = (
    re.compile(r"^\.tmp-.+-(\d+)-[0-9a-f]{8}$"),
    re.compile(r"^\.stale-.+-(\d+)-[0-9a-f]{8}$"),
    re.compile(r"^\..+\.(\d+)\.[0-9a-f]{8}\.part$"),
    re.compile(r"^\.progress-(\d+)\.jsonl$"),
    re.compile(r"^\.running-(\d+)(?:-[\w.]+)?$"),  # a notebook being executed: .running-<pid>-<notebook>
    re.compile(r"^(\d+)-[0-9a-f]{32}$"),  # kernel folders
)


def kernels_dir() -> Path:
    return Path(tempfile.gettempdir()) / "hr-kernels"


def alive(pid: int) -> bool:
    """Whether a process with this id exists (on this machine) and is not a zombie (a dead process that its
    parent has not reaped yet: a killed worker or kernel)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    stat = _stat(pid)
    return stat is None or stat[0] != "Z"  # no /proc (not Linux): it exists


def _stat(pid: int) -> list[str] | None:
    """The fields of ``/proc/<pid>/stat`` after the command name (state, ppid, pgid, ...), None if gone."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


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


def _processes() -> dict[int, tuple[int, int, str]]:
    """Every process of this machine: pid -> (parent pid, process group, state)."""
    table = {}
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            st = _stat(int(entry.name))
            if st is not None:
                table[int(entry.name)] = (int(st[1]), int(st[2]), st[0])
    return table


def _environ(pid: int) -> bytes:
    try:
        with open(f"/proc/{pid}/environ", "rb") as fh:
            return fh.read()
    except OSError:
        return b""


def _start_ticks(pid: int) -> int | None:
    st = _stat(pid)
    return int(st[19]) if st is not None else None


def _kill_all(victims: set[int], table: dict[int, tuple[int, int, str]]) -> None:
    """SIGKILL ``victims``, the process groups they lead first (a kernel's group holds its pool workers,
    including one being spawned right now); never this process's own group."""
    import signal

    mine = os.getpgrp()
    for pgid in {table[p][1] for p in victims if p in table}:
        if pgid != mine and pgid in victims:
            try:
                os.killpg(pgid, signal.SIGKILL)
            except OSError:
                pass
    for pid in victims:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


def _wait_gone(pids: set[int], timeout: float) -> set[int]:
    """Wait until every one of ``pids`` is gone or a zombie; returns those still running at the deadline."""
    import time

    deadline = time.monotonic() + timeout
    left = set(pids)
    while left:
        left = {p for p in left if alive(p) and p != os.getpid()}
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    return left


def _own_resource_tracker() -> int | None:
    """The pid of this process's multiprocessing resource tracker, if it started one (the build phase's pools
    do): it is spared, since it ends by itself when this process does, and killed before this process's pools
    are finalized, its replacement would print a traceback for every semaphore it never saw registered."""
    rt = sys.modules.get("multiprocessing.resource_tracker")
    return getattr(getattr(rt, "_resource_tracker", None), "_pid", None)


def stop_descendants(marker: str | None = None, timeout: float = 1.5) -> list[int]:
    """Kill this process's descendants (an interrupted run's notebook kernel, its pool workers, Ray's
    processes) and wait until they are gone; returns their ids.

    ``marker`` (``NAME=value``): only the children whose environment has it, with everything below them (a
    driver called inside another program leaves that program's other children alone)."""
    if not Path("/proc").is_dir():  # pragma: no cover - not Linux
        return []
    me, killed, tracker = os.getpid(), set(), _own_resource_tracker()
    want = f"{marker}\0".encode() if marker else None
    for _ in range(3):  # again: a child forked while the first round was being killed
        table = _processes()
        below: dict[int, list[int]] = {}
        for pid, (ppid, _pgid, _state) in table.items():
            below.setdefault(ppid, []).append(pid)
        roots = [p for p in below.get(me, []) if table[p][2] != "Z" and (want is None or want in _environ(p))
                 and p != tracker]
        victims, todo = set(), list(roots)
        while todo:
            pid = todo.pop()
            if pid not in victims:
                victims.add(pid)
                todo.extend(below.get(pid, []))
        victims = {p for p in victims if table[p][2] != "Z"} - killed
        if not victims:
            break
        _kill_all(victims, table)
        killed |= victims
    _wait_gone(killed, timeout)
    return sorted(killed)


_stopping = threading.Event()
_starting = threading.Lock()


def refuse_new_processes(timeout: float = 2.0) -> None:
    """This process stops its run: from now on it starts no kernel or pool worker (:func:`starting`). Returns once a start
    under way has finished, so that the new process is already a child, where :func:`stop_descendants` finds it."""
    _stopping.set()
    if _starting.acquire(timeout=timeout):
        _starting.release()


def stopping() -> bool:
    """Whether this process is stopping its run (a stop signal arrived): nothing new may start."""
    return _stopping.is_set()


def allow_new_processes() -> None:
    """A new run in this process (a driver called from other code again)."""
    _stopping.clear()


@contextlib.contextmanager
def starting(what: str) -> Iterator[None]:
    """Start a process of the run (a notebook kernel, a pool worker) in this block, unless the run is stopping
    (RuntimeError)."""
    with _starting:
        if _stopping.is_set():
            raise RuntimeError(f"the run is stopping: no {what} starts")
        yield


def stop_children() -> int:
    """Kill this process's child processes and everything below them (see :func:`stop_descendants`)."""
    return len(stop_descendants())


_RUN_MARK = re.compile(rb"(?:^|\0)HR_PROGRESS_FILE=[^\0]*/\.progress-(\d+)\.jsonl(?:\0|$)")


def stop_orphans() -> dict[int, list[int]]:
    """Stop the processes left running by runs whose driver is gone (a driver killed with SIGKILL whose kernel
    or workers outlived it): {dead driver's pid: the ids killed}. A process belongs to the run of the driver
    its ``HR_PROGRESS_FILE`` names; that driver counts as alive only if its pid is running and started before
    the process did (a reused pid is another program). A live run's processes are never touched."""
    if not Path("/proc").is_dir():  # pragma: no cover - not Linux
        return {}
    me, found = os.getpid(), {}
    table = _processes()
    for pid, (_ppid, _pgid, state) in table.items():
        if pid == me or state == "Z":
            continue
        m = _RUN_MARK.search(_environ(pid))
        if m is None:
            continue
        driver = int(m.group(1))
        if driver == me or pid == driver:
            continue
        started, driver_started = _start_ticks(pid), _start_ticks(driver)
        if alive(driver) and driver_started is not None and started is not None and driver_started <= started:
            continue  # a live run's
        found.setdefault(driver, []).append(pid)
    for pids in found.values():
        _kill_all(set(pids), table)
    _wait_gone({p for pids in found.values() for p in pids}, 1.5)
    return found
