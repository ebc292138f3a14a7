"""The one shape of every unit of work: a job builds one cached artifact.

A job is a frozen dataclass whose first field is its :class:`hr.store.Store`. It says what identifies its
artifact (:attr:`Job.spec`), what it costs (:attr:`Job.cost`, estimated core-seconds, for ``--plan``),
what is wrong with it before anything runs (:meth:`Job.check`) and how to build it (:meth:`Job.build`:
write files into a folder, return extra manifest entries). :meth:`Job.run` loads the artifact or builds
it; :func:`run_job` is the same as a plain function, for :func:`hr.executor.map_trials`.

:class:`PairJob` is the shape of the jobs that measure a trained controller with its world model
(validation, hybrid rollout, fast engine): artifact ``<stage>/<controller>-<kind>``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Mapping

from .store import Artifact, Spec, Store


class Job:
    store: Store

    @property
    def spec(self) -> Spec:  # pragma: no cover - every job defines it
        raise NotImplementedError

    @property
    def cost(self) -> float:
        return 0.0

    def check(self) -> None:
        """Refuse a job that cannot be built, with one line, before anything runs."""

    def build(self, folder: Path) -> Mapping[str, Any] | None:  # pragma: no cover - every job defines it
        raise NotImplementedError

    def run(self) -> Artifact:
        self.check()
        return self.store.build_spec(self.spec, self.build)


def run_job(job: Job) -> Artifact:
    """Load or build ``job``'s artifact (a picklable function for the executor)."""
    return job.run()


def algo_of_controller(controller: str) -> str:
    """The algorithm behind a controller's table name (``grpo_untrained`` -> ``grpo``)."""
    return controller.split("_")[0]


@dataclass(frozen=True)
class PairJob(Job):
    """A measurement of the controller ``model`` with its world model: ``kind`` must be one of ``KINDS``."""

    store: Store
    controller: str
    kind: str
    model: Artifact
    world_model: Artifact
    params: dict[str, Any] = field(default_factory=dict)

    STAGE: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1
    KINDS: ClassVar[tuple[str, ...]] = ()

    @property
    def spec(self) -> Spec:
        return Spec(self.STAGE, f"{self.controller}-{self.kind}", self.params,
                    {"controller": self.model, "world_model": self.world_model}, self.VERSION, self.params.get("seed"))

    @property
    def algo(self) -> str:
        return algo_of_controller(self.controller)

    def check(self) -> None:
        if self.kind not in self.KINDS:
            raise ValueError(f"kind: unknown {self.kind!r} for {self.STAGE}; allowed: {', '.join(self.KINDS)}")

    def load_sb3(self):
        """The trained SB3 controller."""
        from .controllers import load_model

        return load_model(self.algo, self.model.file("model.zip"))

    def load_world_model(self):
        from . import world_model as wm

        return wm.load(self.world_model.file("model.pt"), controller=self.controller)
