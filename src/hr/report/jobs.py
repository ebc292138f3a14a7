"""The one shape of every unit of work: a job builds one cached artifact.

A job is a frozen dataclass whose first field is its :class:`hr.report.store.Store`. It says what identifies its
artifact (:attr:`Job.spec`), what it costs (:attr:`Job.cost`, estimated core-seconds, for ``--plan``),
what is wrong with it before anything runs (:meth:`Job.check`) and how to build it (:meth:`Job.build`:
write files into a folder, return extra manifest entries). :meth:`Job.run` loads the artifact or builds
it; :func:`run_job` is the same as a plain function, for :func:`hr.report.executor.map_trials`.

:class:`PairJob` is the shape of the jobs that measure a trained controller with its world model
(validation, hybrid rollout, fast engine): artifact ``<stage>/<controller>-<kind>``.

:class:`Stage` is the shape of a step of the report: each section declares its own (``STAGES`` in its
module of :mod:`hr.report.sections`); :mod:`hr.report.pipeline` walks them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Mapping, Sequence

from .store import Artifact, Spec, Store

if TYPE_CHECKING:
    from .context import Context

# What the cost estimates (``Job.cost``, for --plan) price a step at, measured on a 2-core machine:
GYM_STEP_S = 1.5e-3  # a gym PandaReach step with an SB3 predict (the paper-faithful path)
DIRECT_STEP_S = 1.2e-3  # a PyBullet step through the robot directly, compiled policy (the fast loops)
MODEL_STEP_S = 0.4e-3  # an imagined step of the paper-faithful path (SB3 predict, a batch-1 torch model call)
BATCHED_STEP_S = 0.03e-3  # a member's share of one batched-engine step besides the simulator (B = 8)
# hr.report.costs.compute_unit_s on the reference machine, which --plan scales a job's non-simulator share by:
# calibrated on the 5de94fa cold run (quick, AMD EPYC, 2 cores), where a first version of the probe read 10.3 ms and
# the least-squares factor of those shares over the 11 built stages' CPU seconds (simulator shares scaled by its
# 0.63 ms step) was 0.58; the probe as shipped reads 0.90 of that first version (measured side by side), and the
# 4cd9d35 run checked it as shipped: every stage 0.77-1.05 of its estimate
COMPUTE_UNIT_S = 17.8e-3


class Job:
    store: Store
    # the share of its cost that is simulator steps, on the machine the constants above were measured on: --plan
    # scales that share by this machine's simulator step (hr.report.costs.estimate) and the rest (gradient steps,
    # model fits, the Python around them) by its compute probe
    simulator_share: ClassVar[float] = 0.85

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
    """A measurement of the controller ``model`` with its world model: ``kind`` must be one of ``KINDS``,
    ``params`` an instance of that kind's frozen dataclass (its fields are the measurement's keyword
    arguments, built from the profile once; one of them is ``seed``)."""

    store: Store
    controller: str
    kind: str
    model: Artifact
    world_model: Artifact
    params: Any

    STAGE: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1
    KINDS: ClassVar[Mapping[str, type]] = {}

    def __init_subclass__(cls, stage: str = "", version: int = 1, kinds: Mapping[str, type] | None = None, **kwargs):
        """``class HybridJob(PairJob, stage="hybrid", version=3, kinds=KINDS)``: the artifact's stage, its code
        version (part of the key) and the allowed kinds with their parameter classes."""
        super().__init_subclass__(**kwargs)
        cls.STAGE, cls.VERSION, cls.KINDS = stage or cls.STAGE, version, dict(kinds or cls.KINDS)

    @property
    def spec(self) -> Spec:
        return Spec(self.STAGE, f"{self.controller}-{self.kind}", dataclasses.asdict(self.params),
                    {"controller": self.model, "world_model": self.world_model}, self.VERSION, self.params.seed)

    @property
    def arguments(self) -> dict[str, Any]:
        """The parameters as the measurement's keyword arguments (the fields, not copied)."""
        return {f.name: getattr(self.params, f.name) for f in dataclasses.fields(self.params)}

    @property
    def algo(self) -> str:
        return algo_of_controller(self.controller)

    @classmethod
    def factory(cls, ctx, finals: Mapping[str, Artifact], models: Mapping[str, Artifact]):
        """(the run's controllers that have a world model, in profile order; ``job(controller, kind, params)``)."""
        names = [c for c in ctx.cfg.run.controllers if c in models]
        return names, lambda c, kind, params: cls(ctx.store, c, kind, finals[c], models[c], params)

    def check(self) -> None:
        if self.kind not in self.KINDS:
            raise ValueError(f"kind: unknown {self.kind!r} for {self.STAGE}; allowed: {', '.join(self.KINDS)}")
        if not isinstance(self.params, self.KINDS[self.kind]):
            raise TypeError(f"params: a {self.kind} job of {self.STAGE} takes {self.KINDS[self.kind].__name__}, "
                            f"got {type(self.params).__name__}")

    def load_sb3(self):
        """The trained SB3 controller."""
        from ..controllers import load_model

        return load_model(self.algo, self.model.file("model.zip"))

    def load_world_model(self):
        from .. import world_model as wm

        return wm.load(self.world_model.file("model.pt"), controller=self.controller)


@dataclass
class PairResults:
    """The artifacts of a section's (controller, kind) jobs, read back as tables (``<kind>.csv``)."""

    artifacts: dict[tuple[str, str], Artifact]

    def frame(self, controller: str, kind: str):
        import pandas as pd

        return pd.read_csv(self.artifacts[(controller, kind)].file(f"{kind}.csv"))

    @property
    def controllers(self) -> list[str]:
        return list(dict.fromkeys(c for c, _ in self.artifacts))

    def frames(self, kind: str) -> dict:
        """{controller: table} for every controller with a ``kind`` artifact."""
        return {c: self.frame(c, kind) for c in self.controllers if (c, kind) in self.artifacts}


@dataclass(frozen=True)
class Stage:
    """A step of the report: the report section (notebook) it belongs to, the stages whose results it needs,
    how to make its jobs from the run's context and those results, and how to turn the jobs' artifacts into
    the result later stages and the notebooks use."""

    name: str
    section: str  # the notebook whose artifacts these are
    label: str  # the progress label
    needs: tuple[str, ...]
    jobs: Callable[[Context, Mapping[str, Any]], Sequence]  # (ctx, results of ``needs``) -> jobs
    collect: Callable[[Context, Sequence, Sequence[Artifact], Mapping[str, Any]], Any]  # -> the stage's result
    longest_first: bool = False


def by_controller(_ctx, jobs: Sequence, arts: Sequence[Artifact], _up) -> dict[str, Artifact]:
    """A stage's result: its artifacts by the jobs' controller."""
    return {j.controller: a for j, a in zip(jobs, arts)}


def by_pair(_ctx, jobs: Sequence, arts: Sequence[Artifact], _up) -> dict[tuple[str, str], Artifact]:
    """A stage's result: its artifacts by the jobs' (controller, kind)."""
    return {(j.controller, j.kind): a for j, a in zip(jobs, arts)}


def study_from(cls, section: Any, **derived: Any):
    """A study dataclass ``cls`` (what a section runs on each task) from the profile section's fields of the same
    names, with the ``derived`` ones (its seeds) given."""
    return cls(**{f.name: getattr(section, f.name) for f in dataclasses.fields(cls) if f.name not in derived}, **derived)


@dataclass
class TaskResults:
    """A stage's artifacts by task; :meth:`frames` concatenates one CSV of every task's artifact."""

    artifacts: dict[str, Artifact]

    def frames(self, name: str):
        import pandas as pd

        return pd.concat([pd.read_csv(a.file(f"{name}.csv")) for a in self.artifacts.values()], ignore_index=True)
