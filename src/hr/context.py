"""What a notebook (or the driver) works in: a validated profile and its artifact store.

``Context.create(profile, overrides, force)`` is the first thing every notebook calls. The profile comes
from the notebook's ``profile`` parameter, else ``$HR_PROFILE`` (the notebook tests set it), else quick.
``force`` rebuilds every artifact created before this moment; ``run_all.py --force`` instead sets
``HR_FORCE_SINCE`` to the start of the whole run, so artifacts rebuilt by an earlier notebook of that run
are reused by later ones. ``HR_CACHE_ONLY=1`` forbids building: a missing artifact is an error.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from . import paths, profiles, runenv
from .store import Store


@dataclass(frozen=True)
class Context:
    cfg: profiles.Profile
    store: Store

    @classmethod
    def create(cls, profile: str | None = None, overrides: Mapping[str, Any] | None = None,
               force: bool = False, cache_only: bool | None = None) -> "Context":
        """``cache_only``: never build (default: ``HR_CACHE_ONLY``)."""
        cfg = profiles.load(profile, overrides)
        force_since = time.time() if force else _env_float("HR_FORCE_SINCE")
        if cache_only is None:
            cache_only = runenv.flag("HR_CACHE_ONLY")
        return cls(cfg, Store(paths.data_dir(cfg.name), force_since=force_since, cache_only=cache_only))

    @property
    def profile(self) -> str:
        return self.cfg.name

    @property
    def tables_dir(self) -> Path:
        return paths.tables_dir(self.profile)

    @property
    def figures_dir(self) -> Path:
        return paths.figures_dir(self.profile)


def _env_float(name: str) -> float | None:
    v = runenv.get(name)
    return float(v) if v else None
