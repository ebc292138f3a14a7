"""Run notebook kernels on this interpreter, whatever kernelspecs the machine has installed.

papermill picks a kernel by name, and a ``python3`` kernelspec elsewhere on the machine (a user's
``~/.local/share/jupyter``) would run another Python without ``hr``. This manager always starts
``sys.executable -m ipykernel_launcher``, the way nbval's ``--nbval-current-env`` does. It talks to the
kernel over local IPC sockets in a private temporary folder, ``<tmp>/hr-kernels/<driver pid>-<hex>/``, that
also holds the connection file: no TCP port is opened, and what a killed run leaves is one folder that the
next run removes (:mod:`hr.housekeeping`).
"""

from __future__ import annotations

import os
import uuid

import ipykernel.kernelspec
from jupyter_client.kernelspec import KernelSpecManager
from jupyter_client.manager import AsyncKernelManager

from . import housekeeping


class _CurrentEnvSpecs(KernelSpecManager):
    def get_kernel_spec(self, kernel_name):  # noqa: ARG002 - every name maps to this interpreter
        return self.kernel_spec_class(resource_dir=ipykernel.kernelspec.RESOURCES,
                                      **ipykernel.kernelspec.get_kernel_dict())


class CurrentEnvKernelManager(AsyncKernelManager):
    def __init__(self, **kwargs):
        kwargs.setdefault("kernel_spec_manager", _CurrentEnvSpecs())
        kwargs.setdefault("transport", "ipc")
        folder = housekeeping.kernels_dir() / f"{os.getpid()}-{uuid.uuid4().hex}"
        folder.mkdir(parents=True, exist_ok=True)
        kwargs.setdefault("ip", str(folder / "ipc"))  # socket files, removed at shutdown
        kwargs.setdefault("connection_file", str(folder / "kernel.json"))
        super().__init__(**kwargs)
