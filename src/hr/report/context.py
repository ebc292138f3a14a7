"""What a notebook (or the driver) works in: a validated profile and its artifact store.

``Context.create(profile, overrides, force)`` is the first thing every notebook calls. It carries the run
state as one object, ``ctx.run`` (:class:`hr.report.runenv.RunSettings`): given by the caller, else what this
process was told by the driver (``RunSettings.from_environment``, read here once). The profile comes from
the notebook's ``profile`` parameter, else the run's (``HR_PROFILE``: the notebook tests set it), else
quick. ``force`` rebuilds every artifact created before this moment; ``run_all.py --force`` instead gives
the start of the whole run (``run.force_since``), so artifacts rebuilt by an earlier notebook of that run
are reused by later ones. ``cache_only`` forbids building: a missing artifact is an error.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from . import paths, profiles
from .runenv import RunSettings
from .store import Store


@dataclass(frozen=True)
class Context:
    cfg: profiles.Profile
    store: Store
    run: RunSettings = RunSettings()
    # the stage results resolved with this context (hr.report.pipeline.build): a notebook asks for several stages,
    # each is resolved once
    results: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def create(cls, profile: str | None = None, overrides: Mapping[str, Any] | None = None,
               force: bool = False, cache_only: bool | None = None, run: RunSettings | None = None) -> "Context":
        """``run``: the run's settings (default: what the driver told this process); ``cache_only``: never
        build (default: the run's)."""
        run = run if run is not None else RunSettings.from_environment()
        cfg = profiles.load(profile or run.profile, overrides)
        force_since = time.time() if force else run.force_since
        if cache_only is None:
            cache_only = run.cache_only
        store = Store(paths.data_dir(cfg.name, run.root), force_since=force_since, cache_only=cache_only)
        return cls(cfg, store, run)

    @property
    def profile(self) -> str:
        return self.cfg.name

    @property
    def tables_dir(self) -> Path:
        return paths.tables_dir(self.profile, self.run.root)

    @property
    def figures_dir(self) -> Path:
        return paths.figures_dir(self.profile, self.run.root)
