"""The numerical setting of a run: the same seed gives the same controller on every x86-64 CPU.

torch's x86 wheel does its matrix products in Intel MKL, which picks a code path per CPU (SSE4.2, AVX2,
AVX-512, and another one on AMD), and its element-wise kernels in ATen, which pick AVX2 or AVX-512. Each
path rounds differently, and PPO on sparse-reward PandaReach is fragile enough that such rounding
decides between 100% and 6% success (issue 12). Two modes, chosen by ``HR_NUMERICS``:

``portable`` (the default)
    ``MKL_CBWR=COMPATIBLE`` (MKL's conditional numerical reproducibility on its SSE2 code path, the one
    branch Intel documents as giving the same results on Intel and non-Intel CPUs), ATen's kernels pinned
    to AVX2 (``ATEN_CPU_CAPABILITY=avx2``, where the CPU has AVX2) and one torch thread. Measured cost:
    ``python -m hr.report.bench numerics``.
``native``
    whatever MKL picks on this CPU (fastest for large matrix products; identical only on a CPU with the same
    MKL code path). ATen stays pinned to AVX2, which costs nothing measurable for these small networks.

A job may ask for a mode of its own (``<controller>.numerics``: SAC trains in native mode by default,
since the portable branch halves its speed): the executor runs it in worker processes switched to that
mode before their first computation (:func:`use`), and the mode goes into the artifact's key.

``import hr`` changes nothing in the process. A process opts in with :func:`use`, before torch computes
(and before it is imported, for ATen's pin): the report's driver, its notebooks' first cell, its pool and Ray
workers and the test suite call it; a library user who wants the report's numbers calls ``hr.numerics.use()``
first thing, else torch runs as it would without hr. :func:`use` sets the variables in ``os.environ``, which
child processes inherit. A variable the user set explicitly is kept, and recorded as such.
:func:`describe` reports what MKL and ATen actually use (read back from MKL, not from the environment);
:func:`tag` is part of every artifact key, so an artifact built under another setting is never loaded as
if it were the same.
"""

from __future__ import annotations

import ctypes
import os
from functools import lru_cache
from typing import Any

ENV = "HR_NUMERICS"
MODES = ("portable", "native")
DEFAULT_MODE = "portable"

# what MKL's mkl_cbwr_get(MKL_CBWR_BRANCH) returns (mkl_service.h)
_MKL_BRANCHES = {0: "OFF", 1: "OFF", 2: "AUTO", 3: "COMPATIBLE", 4: "SSE2", 6: "SSSE3", 7: "SSE4_1", 8: "SSE4_2",
                 9: "AVX", 10: "AVX2", 11: "AVX512_MIC", 12: "AVX512", 13: "AVX512_MIC_E1", 14: "AVX512_E1"}
_PORTABLE = {"MKL_CBWR": "COMPATIBLE", "ATEN_CPU_CAPABILITY": "avx2"}


class NumericsError(RuntimeError):
    """The requested numerical setting could not be put in force (the message is one line)."""


def mode() -> str:
    """The requested mode: ``$HR_NUMERICS``, else portable."""
    name = os.environ.get(ENV, "") or DEFAULT_MODE
    if name not in MODES:
        raise NumericsError(f"{ENV}: unknown mode {name!r}; allowed: {', '.join(MODES)}")
    return name


def _cpu_has_avx2() -> bool:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return " avx2" in line
    except OSError:
        pass
    return False


def check_mode(name: str, value: str) -> None:
    if value not in MODES:
        raise NumericsError(f"{name}: unknown numerical mode {value!r}; allowed: {', '.join(MODES)}")


def environment(mode_: str | None = None) -> dict[str, str]:
    """The variables a child process needs to compute under ``mode_`` (default: this process's mode). In
    native mode ``MKL_CBWR`` is absent: a child must drop an inherited one (see :func:`use`)."""
    m = mode_ or mode()
    check_mode("numerics", m)
    env = {ENV: m}
    if "ATEN_CPU_CAPABILITY" in os.environ:
        env["ATEN_CPU_CAPABILITY"] = os.environ["ATEN_CPU_CAPABILITY"]
    if m == "portable":  # a user's explicit MKL_CBWR in a portable process is kept, as use() keeps it
        env["MKL_CBWR"] = os.environ.get("MKL_CBWR", "") if mode() == "portable" else ""
        env["MKL_CBWR"] = env["MKL_CBWR"] or _PORTABLE["MKL_CBWR"]
    return env


def use(mode_: str | None = None) -> None:
    """Put this process under ``mode_`` (default: ``$HR_NUMERICS``, else portable); idempotent. Sets the
    variables (``HR_NUMERICS``; ``ATEN_CPU_CAPABILITY=avx2`` where the CPU has AVX2, unless set; portable:
    ``MKL_CBWR=COMPATIBLE`` unless set, native: no ``MKL_CBWR``), which MKL and ATen read when torch loads and
    child processes inherit. Where torch is already imported, MKL's branch is switched through
    ``mkl_cbwr_set``, which MKL accepts only before its first computation (else :class:`NumericsError`);
    ATen's pin then depends on whether ATen has dispatched yet (:func:`describe` reads both back)."""
    import sys

    m = mode_ or mode()
    check_mode("numerics", m)
    os.environ[ENV] = m
    if _cpu_has_avx2():
        os.environ.setdefault("ATEN_CPU_CAPABILITY", _PORTABLE["ATEN_CPU_CAPABILITY"])
    if m == "portable":
        os.environ.setdefault("MKL_CBWR", _PORTABLE["MKL_CBWR"])
    else:
        os.environ.pop("MKL_CBWR", None)
    users_own = m == "portable" and os.environ["MKL_CBWR"] != _PORTABLE["MKL_CBWR"]
    if ("torch" not in sys.modules and not _mkl.cache_info().currsize) or users_own:
        return  # MKL reads the variable when it starts
    try:
        get, _, set_ = _mkl()
    except (OSError, AttributeError):
        return  # no MKL: nothing to switch
    want = 3 if m == "portable" else 1  # MKL_CBWR_COMPATIBLE, MKL_CBWR_BRANCH_OFF
    if get(1) != want and set_(want) != 0:
        raise NumericsError(f"numerics: cannot switch this process to {m}: MKL already computed on branch "
                            f"{_MKL_BRANCHES.get(get(1), get(1))}; call hr.numerics.use() before torch computes, "
                            "or start a fresh process")


@lru_cache(maxsize=1)
def _mkl():
    """MKL's service functions, from torch's library, found without importing torch (0.3 s instead of about
    2 s: a notebook that reads results computes artifact keys, :func:`tag`, and never needs torch itself)."""
    import importlib.util

    spec = importlib.util.find_spec("torch")
    if spec is None or not spec.submodule_search_locations:
        raise OSError("torch is not installed")
    lib = ctypes.CDLL(os.path.join(spec.submodule_search_locations[0], "lib", "libtorch_cpu.so"))
    get, auto, set_ = lib.mkl_serv_cbwr_get, lib.mkl_serv_cbwr_get_auto_branch, lib.mkl_serv_cbwr_set
    get.restype = auto.restype = set_.restype = ctypes.c_int
    get.argtypes = set_.argtypes = [ctypes.c_int]
    return get, auto, set_


def mkl_branch() -> tuple[str, str]:
    """(the branch MKL uses now, the branch it would pick automatically on this CPU)."""
    try:
        get, auto, _ = _mkl()
    except (OSError, AttributeError):  # a torch build without MKL (not x86, or another BLAS)
        return "no MKL", "no MKL"
    return _MKL_BRANCHES.get(get(1), str(get(1))), _MKL_BRANCHES.get(auto(), str(auto()))


def describe() -> dict[str, Any]:
    """What this process computes with: mode, MKL branch in use and this CPU's automatic one, ATen's
    capability, torch threads, and the variables in force."""
    import torch

    branch, auto = mkl_branch()
    return {"mode": "portable" if branch == "COMPATIBLE" else "native", "mkl_cbwr": branch, "mkl_auto_branch": auto,
            "aten_cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "torch_threads": torch.get_num_threads(),
            "env": {k: os.environ[k] for k in (ENV, "MKL_CBWR", "ATEN_CPU_CAPABILITY") if k in os.environ}}


def tag(mode_: str | None = None) -> str:
    """The part of the setting that decides results, as it goes into artifact keys: ``portable`` is the
    same on every x86-64 CPU with AVX2; a native tag names this CPU's MKL branch, so artifacts built on
    other CPUs' paths are never loaded as the same. Computed without running MKL, so ``--plan`` stays fast."""
    m = mode_ or mode()
    check_mode("numerics", m)
    aten = os.environ.get("ATEN_CPU_CAPABILITY", "auto")
    if m == "portable":
        cbwr = os.environ.get("MKL_CBWR", _PORTABLE["MKL_CBWR"]) if mode_ is None else _PORTABLE["MKL_CBWR"]
        if cbwr == _PORTABLE["MKL_CBWR"] and aten == _PORTABLE["ATEN_CPU_CAPABILITY"]:
            return "portable"
        return f"portable:mkl={cbwr}:aten={aten}:{_native_paths()}"
    return f"native:aten={aten}:{_native_paths()}"


@lru_cache(maxsize=1)
def _native_paths() -> str:
    _, auto = mkl_branch()
    return f"mkl-auto={auto}"


def check() -> None:
    """Fail with one line if MKL runs another branch than the environment asks for (MKL was initialized
    before :func:`use` ran: torch computed first in this process)."""
    want = os.environ.get("MKL_CBWR", "")
    if not want:
        return
    branch, _ = mkl_branch()
    if branch != "no MKL" and branch != want.split(",")[0].removeprefix("BRANCH=").upper():
        raise NumericsError(f"MKL_CBWR: this process computes on MKL branch {branch}, not {want}: torch ran a "
                            "matrix product before hr.numerics.use(); call it first (or set MKL_CBWR before "
                            "starting Python)")


ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}  # for libraries a process loads later


def one_thread() -> None:
    """This thread's arithmetic on one thread, and left so: torch's, and numpy's BLAS and OpenMP's (threadpoolctl,
    for the libraries loaded; OpenMP's setting is per thread). With two, idle BLAS and OpenMP threads spin beside a
    rollout's small matrix products and are charged to the CPU clock that configurations are compared on: with
    another job on the other core, the batched fast path at N = 20 measured 0.37 CPU s in 0.29 s wall, 0.14 on one
    thread; a PPO run at N = 10 1.45x the CPU seconds in the same wall time."""
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(1)
