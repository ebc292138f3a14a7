"""Cached, resumable artifacts.

An artifact is a folder ``data/<profile>/<stage>/<label>-<key>/`` holding the files a stage wrote and a
``manifest.json``: the stage's parameters, seed, the keys of its upstream artifacts, package versions,
the git revision, the numerical setting (:mod:`hr.numerics`), the wall time and the sha256 of every file.
The key is a hash of the stage name, its code version, its parameters, its upstream keys and the
numerical setting's tag, so the same inputs load what was built before and a
changed parameter rebuilds that artifact and whatever depends on it, nothing else.

Writes are atomic: a stage builds into a temporary folder beside the final one and the folder is renamed
into place only after the manifest is written. An artifact whose manifest is missing or whose files do
not match their recorded hashes (a truncated or corrupt file) is detected on load and rebuilt. A lock file
per key makes concurrent runs on one profile build each artifact once.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
import platform
import shutil
import subprocess
import time
import uuid
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Mapping

from .. import numerics
from . import housekeeping, paths, progress

MANIFEST = "manifest.json"
TRACKED_PACKAGES = ("hr", "torch", "stable-baselines3", "gymnasium", "panda-gym", "pybullet", "numpy", "pandas")


class ArtifactMissing(RuntimeError):
    """A needed artifact is not in the store and building was not allowed (cache-only mode)."""


@dataclass(frozen=True)
class Artifact:
    path: Path
    key: str
    manifest: dict

    def file(self, name: str) -> Path:
        return self.path / name

    @property
    def wall_time_s(self) -> float:
        return float(self.manifest.get("wall_time_s", 0.0))

    @property
    def cpu_time_s(self) -> float:
        """CPU seconds its build took in the process that built it (NaN for artifacts built before this was
        recorded)."""
        return float(self.manifest.get("cpu_time_s", float("nan")))


@dataclass(frozen=True)
class Spec:
    """What identifies an artifact: its stage, label, parameters, upstream artifacts and code version."""

    stage: str
    label: str
    params: Mapping[str, Any]
    upstream: Mapping[str, "Artifact"]
    version: int = 1
    seed: int | None = None
    numerics: str | None = None  # the job's numerical mode, None: the process's (hr.numerics)

    @property
    def key(self) -> str:
        return artifact_key(self.stage, self.version, self.params, {n: a.key for n, a in self.upstream.items()},
                            self.numerics)


def _canonical(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _canonical(v) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if isinstance(obj, float):
        return float(repr(obj))
    if isinstance(obj, (str, int, bool)) or obj is None:
        return obj
    if hasattr(obj, "item"):  # numpy scalars
        return _canonical(obj.item())
    raise TypeError(f"cannot key a {type(obj).__name__} ({obj!r}); use plain values")


def artifact_key(stage: str, version: int, params: Mapping[str, Any], upstream: Mapping[str, str],
                 numerics_mode: str | None = None) -> str:
    """The key of an artifact: its stage, code version, parameters, upstream keys and numerical setting
    (``numerics_mode``: the job's own mode, default this process's; :func:`hr.numerics.tag`)."""
    blob = json.dumps(
        {"stage": stage, "version": version, "params": _canonical(params), "upstream": _canonical(upstream),
         "numerics": numerics.tag(numerics_mode)},
        sort_keys=True,
        separators=(",", ":"),
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in TRACKED_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


_GIT_REV: str | None = None


def git_revision() -> str:
    global _GIT_REV
    if _GIT_REV is None:
        try:
            rev = subprocess.run(
                ["git", "-C", str(paths.REPO_ROOT), "rev-parse", "--short=12", "HEAD"],
                capture_output=True, text=True, timeout=10, check=True,
            ).stdout.strip()
            dirty = subprocess.run(
                ["git", "-C", str(paths.REPO_ROOT), "status", "--porcelain", "--untracked-files=no"],
                capture_output=True, text=True, timeout=10,
            ).stdout.strip()
            _GIT_REV = rev + ("-dirty" if dirty else "")
        except (OSError, subprocess.SubprocessError):
            _GIT_REV = "unknown"
    return _GIT_REV


@contextlib.contextmanager
def _locked(lock_path: Path):
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_path, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


class Store:
    """The artifacts of one profile.

    :param root: the profile's data folder (``paths.data_dir(profile)``)
    :param force_since: rebuild any artifact created before this unix time (``--force``: the run's start,
        so that what this run rebuilt is reused by its later stages)
    :param cache_only: never build; a missing artifact raises :class:`ArtifactMissing`
    """

    def __init__(self, root: Path, force_since: float | None = None, cache_only: bool = False):
        self.root = Path(root)
        self.force_since = force_since
        self.cache_only = cache_only

    def __repr__(self) -> str:
        return f"Store({str(self.root)!r})"

    def get(
        self,
        stage: str,
        label: str,
        params: Mapping[str, Any],
        build: Callable[[Path], Mapping[str, Any] | None],
        upstream: Mapping[str, Artifact] | None = None,
        seed: int | None = None,
        version: int = 1,
        numerics_mode: str | None = None,
    ) -> Artifact:
        """Load the artifact for these inputs, or build it with ``build(folder)`` and store it.

        ``build`` writes its files into the folder it is given and may return extra manifest entries.
        """
        upstream_keys = {name: a.key for name, a in (upstream or {}).items()}
        key = artifact_key(stage, version, params, upstream_keys, numerics_mode)
        final = self.root / stage / f"{label}-{key}"
        with _locked(self.root / ".locks" / f"{key}.lock"):
            found, problem = self._load_valid(final)
            if found is not None:
                return found
            if numerics_mode is not None and numerics.describe()["mode"] != numerics_mode:
                raise numerics.NumericsError(
                    f"{stage}/{label}: needs numerics {numerics_mode}, this process computes "
                    f"{numerics.describe()['mode']}; run it through hr.report.executor.map_trials (a worker of that mode)")
            if self.cache_only:  # never builds, never removes
                state = f"unusable at {final} ({problem})" if problem else f"not in the cache at {final}"
                raise ArtifactMissing(f"{stage}/{label}: {state} and HR_CACHE_ONLY is set; run its stage first")
            if problem:
                progress.notice(f"hr.report.store: rebuilding {final.parent.name}/{final.name}: {problem} "
                                "(the old copy stays until the new one is ready)")
            return self._build(final, stage, label, key, params, upstream_keys, seed, build)

    def build_spec(self, spec: Spec, build: Callable[[Path], Mapping[str, Any] | None]) -> Artifact:
        return self.get(spec.stage, spec.label, spec.params, build, upstream=spec.upstream, seed=spec.seed,
                        version=spec.version, numerics_mode=spec.numerics)

    def put_files(self, rel: str, files: Mapping[str, bytes]) -> Artifact:
        """Store an artifact built elsewhere (a Ray worker on a node that shares no disk with this one): ``rel``, its
        folder under the store (``<stage>/<label>-<key>``), ``files``, its files as bytes, manifest included. The
        files are checked against the manifest's sizes and hashes and moved into place as a build here is (a
        temporary folder, renamed; an old copy replaced only once the new one is in place); a valid copy already
        there (built meanwhile by another run) is kept. The manifest's ``created_unix`` is this machine's clock at
        the write (``--force`` compares it with the run's start, on this clock), the worker's as ``built_unix``."""
        relpath = Path(rel)
        if relpath.is_absolute() or ".." in relpath.parts or len(relpath.parts) != 2 or MANIFEST not in files:
            raise ValueError(f"put_files: {rel!r} is not <stage>/<label>-<key> with a manifest")
        manifest = json.loads(files[MANIFEST])
        key = manifest.get("key") if isinstance(manifest, dict) else None
        if not isinstance(key, str) or not relpath.name.endswith(f"-{key}"):
            raise ValueError(f"put_files: the manifest of {rel} does not name its key")
        listed = manifest.get("files") or {}
        if set(listed) != set(files) - {MANIFEST}:
            raise ValueError(f"put_files: {rel}: the files sent are not the manifest's")
        final = self.root / relpath
        with _locked(self.root / ".locks" / f"{key}.lock"):
            found, _ = self._load_valid(final)
            if found is not None:
                return found
            final.parent.mkdir(parents=True, exist_ok=True)
            tmp = final.parent / f".tmp-{final.name}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
            tmp.mkdir()
            try:
                for name, info in listed.items():
                    data = files[name]
                    if len(data) != info["bytes"] or hashlib.sha256(data).hexdigest() != info["sha256"]:
                        raise ValueError(f"put_files: {rel}/{name} does not match its manifest (damaged on its way)")
                    path = tmp / name
                    path.parent.mkdir(parents=True, exist_ok=True)
                    path.write_bytes(data)
                now = time.time()
                manifest = {**manifest, "built_unix": manifest.get("created_unix"), "created_unix": now,
                            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(now))}
                _write_json_atomic(tmp / MANIFEST, manifest)
                _swap_in(tmp, final)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
        return Artifact(final, key, manifest)

    def lookup(self, spec: Spec) -> Artifact | None:
        """The valid cached artifact for ``spec``, or None; never builds, never moves anything."""
        final = self.root / spec.stage / f"{spec.label}-{spec.key}"
        if final.exists() and verify(final) is None:
            manifest = json.loads((final / MANIFEST).read_text())
            if self.force_since is None or manifest.get("created_unix", 0) >= self.force_since:
                return Artifact(final, manifest["key"], manifest)
        return None

    def planned(self, spec: Spec) -> Artifact:
        """The cached artifact for ``spec`` if there is one, else a placeholder with its future key and path
        (so that the keys of everything downstream can be computed without building anything)."""
        return self.lookup(spec) or Artifact(self.root / spec.stage / f"{spec.label}-{spec.key}", spec.key,
                                             {"planned": True, "params": _canonical(spec.params)})

    # -- internals ---------------------------------------------------------------------------------

    def _load_valid(self, final: Path) -> tuple[Artifact | None, str]:
        """(the valid artifact at ``final`` or None, why it cannot be used). Nothing is moved or removed
        here: a damaged or outdated artifact stays where it is until its replacement is ready."""
        if not final.exists():
            return None, ""
        problem = verify(final)
        if problem is None:
            manifest = json.loads((final / MANIFEST).read_text())
            if self.force_since is None or manifest.get("created_unix", 0) >= self.force_since:
                return Artifact(final, manifest["key"], manifest), ""
            problem = "older than --force"
        return None, problem

    def _build(self, final, stage, label, key, params, upstream_keys, seed, build) -> Artifact:
        final.parent.mkdir(parents=True, exist_ok=True)
        for stale in final.parent.glob(f".tmp-{final.name}-*"):  # left by a killed run (not a live one)
            pid = housekeeping.owner(stale.name)
            if pid is not None and not housekeeping.alive(pid):
                shutil.rmtree(stale, ignore_errors=True)
        tmp = final.parent / f".tmp-{final.name}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        tmp.mkdir()
        try:
            t0, cpu0, rss0 = time.perf_counter(), _cpu_seconds(), _peak_rss_mb()
            extra = build(tmp) or {}
            wall, cpu, rss = time.perf_counter() - t0, _cpu_seconds() - cpu0, _peak_rss_mb()
            files = {
                p.relative_to(tmp).as_posix(): {"sha256": sha256_file(p), "bytes": p.stat().st_size}
                for p in sorted(tmp.rglob("*")) if p.is_file()
            }
            if not files:
                raise RuntimeError(f"{stage}/{label}: the build wrote no files")
            now = time.time()
            manifest = {
                "stage": stage,
                "label": label,
                "key": key,
                "params": _canonical(params),
                "seed": seed,
                "upstream": upstream_keys,
                "versions": package_versions(),
                "numerics": numerics.describe(),
                "git_revision": git_revision(),
                "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(now)),
                "created_unix": now,
                "wall_time_s": round(wall, 3),
                "cpu_time_s": round(cpu, 3),
                # the building process's peak resident memory after the build, and how much this build raised it
                # (a pool worker keeps its peak from earlier jobs: the job that raised it is the one to look at)
                "peak_rss_mb": rss, "peak_rss_raised_mb": round(rss - rss0, 1),
                "files": files,
                **_canonical(dict(extra)),
            }
            _write_json_atomic(tmp / MANIFEST, manifest)
            _swap_in(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return Artifact(final, key, manifest)


def _peak_rss_mb() -> float:
    """This process's peak resident set so far, in MB (``ru_maxrss``: KB on Linux)."""
    import resource

    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)


def _cpu_seconds() -> float:
    """CPU seconds of this process (every thread) and of its children that ended, so far."""
    import resource

    child = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + child.ru_utime + child.ru_stime


def _swap_in(ready: Path, final: Path) -> None:
    """Move the finished folder ``ready`` to ``final``; an old artifact there is set aside first and removed
    only once the new one is in place (a crash in between leaves the old copy, named with this process's id,
    for :mod:`hr.report.housekeeping`)."""
    if not final.exists():
        os.replace(ready, final)
        return
    aside = final.parent / f".stale-{final.name}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    os.replace(final, aside)
    try:
        os.replace(ready, final)
    except BaseException:
        os.replace(aside, final)
        raise
    shutil.rmtree(aside, ignore_errors=True)


def _manifest_problem(manifest: Any, folder: Path) -> str | None:
    """What is wrong with the shape of a parsed manifest (the schema every artifact's manifest follows)."""
    if not isinstance(manifest, dict):
        return f"manifest is a {type(manifest).__name__}, not a mapping"
    for name, types in (("key", str), ("stage", str), ("label", str), ("files", dict), ("created_unix", (int, float))):
        if name not in manifest:
            return f"manifest has no {name!r}"
        if not isinstance(manifest[name], types) or isinstance(manifest[name], bool):
            return f"manifest {name!r} is a {type(manifest[name]).__name__}"
    if not math.isfinite(manifest["created_unix"]):
        return "manifest 'created_unix' is not a finite number"
    if not folder.name.endswith(f"-{manifest['key']}"):
        return f"manifest key {manifest['key']!r} does not match the folder name"
    if not manifest["files"]:
        return "manifest lists no files"
    for name, info in manifest["files"].items():
        if not isinstance(info, dict):
            return f"manifest entry for {name!r} is not a mapping"
        if not isinstance(info.get("bytes"), int) or isinstance(info.get("bytes"), bool) or info["bytes"] < 0:
            return f"manifest entry for {name!r} has no valid 'bytes'"
        if not isinstance(info.get("sha256"), str) or len(info["sha256"]) != 64:
            return f"manifest entry for {name!r} has no valid 'sha256'"
        if name.startswith("/") or ".." in Path(name).parts:
            return f"manifest entry {name!r} points outside the artifact"
    return None


def verify(folder: Path) -> str | None:
    """None if the artifact folder is complete and intact, else what is wrong (a missing, unreadable or
    wrongly shaped manifest, a missing, truncated or corrupt file)."""
    mpath = folder / MANIFEST
    if not mpath.is_file():
        return "no manifest"
    try:
        manifest = json.loads(mpath.read_text())
    except (ValueError, UnicodeDecodeError) as e:
        return f"unreadable manifest ({type(e).__name__})"
    shape = _manifest_problem(manifest, folder)
    if shape:
        return shape
    for name, info in manifest["files"].items():
        p = folder / name
        if not p.is_file():
            return f"missing file {name}"
        if p.stat().st_size != info["bytes"]:
            return f"{name} has {p.stat().st_size} bytes, manifest says {info['bytes']} (truncated?)"
        if sha256_file(p) != info["sha256"]:
            return f"{name} does not match its sha256 (corrupt)"
    return None


def _write_json_atomic(path: Path, obj: Any) -> None:
    write_bytes_atomic(path, json.dumps(obj, indent=2, sort_keys=False).encode())


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write a file so that readers see the old or the new content, never a partial one (the one way this
    project writes a file in place; the temporary name carries the process id, :mod:`hr.report.housekeeping`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.part")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: Path, text: str) -> None:
    write_bytes_atomic(path, text.encode())


def cached(job) -> Artifact | None:
    """A job's artifact if it is already in its store (for ``map_trials(..., cached=cached)``)."""
    return job.store.lookup(job.spec)
