"""Run notebook kernels on this interpreter, whatever kernelspecs the machine has installed.

papermill picks a kernel by name, and a ``python3`` kernelspec elsewhere on the machine (a user's
``~/.local/share/jupyter``) would run another Python without ``hr``. This manager always starts
``sys.executable`` running ``ipykernel_launcher``, the way nbval's ``--nbval-current-env`` does. It talks to the
kernel over local IPC sockets in a private temporary folder, ``<tmp>/hr-kernels/<driver pid>-<hex>/``, that
also holds the connection file: no TCP port is opened, and what a killed run leaves is one folder that the
next run removes (:mod:`hr.report.housekeeping`).

A kernel dies with the process that started it, SIGKILL included: its first statement asks Linux for
``PR_SET_PDEATHSIG`` (strictly: the death of the thread that started it, papermill's, which outlives its
kernel), and it exits at once if that parent is already gone; jupyter_client makes it the
leader of a process group of its own, which its pool workers share (a stopped driver kills that group,
:func:`hr.report.housekeeping.stop_descendants`). The workers die with the kernel in turn (:mod:`hr.report.executor`).
No kernel starts once the driver stops (:func:`hr.report.housekeeping.refuse_new_processes`).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import uuid
import weakref

import ipykernel.kernelspec
from jupyter_client.kernelspec import KernelSpecManager
from jupyter_client.manager import AsyncKernelManager

from . import housekeeping, runenv

# run in the kernel process before ipykernel: die with the parent (its pid is the first argument)
_LAUNCHER = """\
import os, sys
parent = int(sys.argv.pop(1))
try:
    import ctypes, signal
    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
except (OSError, AttributeError):  # not Linux: ipykernel's parent poller still ends it within a second
    pass
if os.getppid() != parent:  # the parent died before the call
    os._exit(1)
if sys.path and sys.path[0] == "":
    sys.path[0] = os.getcwd()  # as with python -m
import runpy
runpy.run_module("ipykernel_launcher", run_name="__main__", alter_sys=True)
"""

_loops: weakref.WeakSet[asyncio.AbstractEventLoop] = weakref.WeakSet()  # where papermill's clients run


def cancel_clients() -> int:
    """Cancel what runs in the event loops of this module's kernel managers (papermill's, in its thread): after
    its kernel was killed, papermill cleans up and returns at once instead of at its next check of the kernel.
    Returns how many loops were told."""

    def cancel(loop: asyncio.AbstractEventLoop) -> None:
        for task in asyncio.all_tasks(loop):
            task.cancel()

    told = 0
    for loop in list(_loops):
        if not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # closed meanwhile
                loop.call_soon_threadsafe(cancel, loop)
                told += 1
    return told


class _CurrentEnvSpecs(KernelSpecManager):
    def get_kernel_spec(self, kernel_name):  # noqa: ARG002 - every name maps to this interpreter
        return self.kernel_spec_class(resource_dir=ipykernel.kernelspec.RESOURCES,
                                      **ipykernel.kernelspec.get_kernel_dict())


class CurrentEnvKernelManager(AsyncKernelManager):
    def __init__(self, **kwargs):
        kwargs.setdefault("kernel_spec_manager", _CurrentEnvSpecs())
        kwargs.setdefault("transport", "ipc")
        folder = housekeeping.kernels_dir() / f"{os.getpid()}-{uuid.uuid4().hex}"
        with housekeeping.starting("kernel"):  # refused once the driver stops: not even its folder is made
            folder.mkdir(parents=True, exist_ok=True)
        kwargs.setdefault("ip", str(folder / "ipc"))  # socket files, removed at shutdown
        kwargs.setdefault("connection_file", str(folder / "kernel.json"))
        super().__init__(**kwargs)
        with contextlib.suppress(RuntimeError):  # no loop: a manager made outside papermill
            _loops.add(asyncio.get_running_loop())

    async def _async_launch_kernel(self, kernel_cmd: list[str], **kw) -> None:
        if kernel_cmd[1:3] == ["-m", "ipykernel_launcher"]:
            kernel_cmd = [kernel_cmd[0], "-c", _LAUNCHER, str(os.getpid()), *kernel_cmd[3:]]
        with housekeeping.starting("kernel"):  # synchronous inside (Popen): no other coroutine runs meanwhile
            await super()._async_launch_kernel(kernel_cmd, **kw)
        runenv.log_phase(f"kernel started (pid {self.provisioner.pid if self.provisioner else '?'})")
