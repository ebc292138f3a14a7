"""The world-model section: datasets, world models, one-step validation, drift, imagination-only control.

Artifacts (under ``data/<profile>/``), each keyed by its parameters and upstream artifacts:
    datasets/<controller>-<key>/        transitions.parquet          (upstream: the controller)
    world_models/<controller>-<key>/    model.pt, history.csv        (upstream: the dataset)
    validation/<controller>-<test>-<key>/  one_step.csv | drift.csv | imagination.csv
                                        (upstream: the controller and the world model)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import pandas as pd

from ... import datasets, metrics, rollout
from ...controllers.evaluation import policy_fn
from .. import seeds
from ..context import Context
from ..jobs import GYM_STEP_S, Job, PairJob, Stage, algo_of_controller, by_controller
from ..store import Artifact, Spec, Store

if TYPE_CHECKING:
    from ...world_model import WorldModel

VERSION = 2  # 2: datasets carry the end-effector velocity
STEP_COST_S = 1.2 * GYM_STEP_S  # one simulator step with an SB3 predict, as measured in the quick cold run
WM_SAMPLE_EPOCH_S = 1.0e-5  # world-model training, per transition and epoch, native numerics (quick cold run)


def _algo(controller: str) -> str:
    return algo_of_controller(controller)


def _policy(controller: str, art: Artifact):
    from ...controllers.training import load_model  # here: torch and SB3 load only where a controller runs

    return policy_fn(load_model(_algo(controller), art.file("model.zip")), _algo(controller))


@dataclass(frozen=True)
class Collection:
    """A dataset's collection (:func:`hr.datasets.collect`'s arguments), built from the profile once
    (:func:`dataset_jobs`)."""

    episodes: int
    max_steps: int
    seed: int
    stop_on_success: bool


@dataclass(frozen=True)
class DatasetJob(Job):
    store: Store
    controller: str
    model: Artifact
    params: Collection

    @property
    def spec(self) -> Spec:
        return Spec("datasets", self.controller, dataclasses.asdict(self.params), {"controller": self.model}, VERSION,
                    self.params.seed)

    @property
    def cost(self) -> float:
        return self.params.episodes * self.params.max_steps * STEP_COST_S

    def build(self, folder):
        df = datasets.collect(_policy(self.controller, self.model), **dataclasses.asdict(self.params))
        df.to_parquet(folder / "transitions.parquet", index=False)
        return {"rows": len(df), "episodes": self.params.episodes}


@dataclass(frozen=True)
class Fit:
    """A world model's fit (:func:`hr.world_model.fit`'s arguments), built from the profile once
    (:func:`world_model_jobs`); ``bootstrap``: the ensemble member's index (section 5), None for the
    paper's model and the Markov variant."""

    hidden: tuple[int, ...]
    epochs: int
    batch_size: int
    learning_rate: float
    validation_fraction: float
    seed: int
    inputs: str
    bootstrap: int | None = None

    @property
    def key_params(self) -> dict[str, Any]:
        """The artifact's parameters: the fields, ``bootstrap`` only for an ensemble member (the keys of the
        artifacts built before this class existed)."""
        out = dataclasses.asdict(self)
        if self.bootstrap is None:
            del out["bootstrap"]
        return out


@dataclass(frozen=True)
class WorldModelJob(Job):
    store: Store
    controller: str
    dataset: Artifact
    params: Fit
    numerics: str | None = None  # the fit's numerical mode (world_model.numerics); None: the run's
    simulator_share: ClassVar[float] = 0.0  # a fit: no simulator step (--plan)

    @property
    def label(self) -> str:
        if self.params.bootstrap is not None:  # an ensemble member (section 5)
            return f"{self.controller}-ensemble{self.params.bootstrap}"
        return self.controller if self.params.inputs == "position" else f"{self.controller}-markov"

    @property
    def spec(self) -> Spec:
        return Spec("world_models", self.label, self.params.key_params, {"dataset": self.dataset}, VERSION,
                    self.params.seed, self.numerics)

    @property
    def cost(self) -> float:
        rows = self.dataset.manifest.get("rows") or self.dataset.manifest.get("params", {}).get("episodes", 0) * \
            self.dataset.manifest.get("params", {}).get("max_steps", 0)
        return rows * self.params.epochs * WM_SAMPLE_EPOCH_S

    def build(self, folder):
        from ... import world_model as wm  # here: torch loads only where a world model trains or runs

        df = pd.read_parquet(self.dataset.file("transitions.parquet"))
        p = self.params
        if p.bootstrap is not None:  # an ensemble member: its own bootstrap resample of whole episodes and seed
            df = wm.bootstrap_episodes(df, seed=p.seed + 7919 * (p.bootstrap + 1))
        model, history = wm.fit(df, hidden=p.hidden, epochs=p.epochs, batch_size=p.batch_size,
                                learning_rate=p.learning_rate, validation_fraction=p.validation_fraction, seed=p.seed,
                                controller=self.controller, inputs=p.inputs)
        wm.save(model, folder / "model.pt")
        history.to_csv(folder / "history.csv", index=False)
        return {"train_rows": int(len(df))}


@dataclass(frozen=True)
class OneStep:
    """The one-step test: ``episodes`` fresh episodes of ``steps`` steps (seeds ``seed`` + i)."""

    episodes: int
    steps: int
    seed: int


@dataclass(frozen=True)
class Drift:
    """The open-loop drift test: ``trials`` trials of ``horizon`` imagined steps."""

    trials: int
    horizon: int
    seed: int


@dataclass(frozen=True)
class Imagination:
    """The imagination-only control test: ``trials`` trials at each horizon."""

    trials: int
    horizons: tuple[int, ...]
    seed: int


TESTS = {"one_step": OneStep, "drift": Drift, "imagination": Imagination}


@dataclass(frozen=True)
class ValidationJob(PairJob, stage="validation", version=VERSION, kinds=TESTS):
    """One validation test (``kind``: one_step, drift, imagination) of a controller's world model."""

    @property
    def test(self) -> str:
        return self.kind

    @property
    def cost(self) -> float:
        p = self.params
        if self.test == "one_step":
            return p.episodes * p.steps * STEP_COST_S
        if self.test == "drift":
            return p.trials * p.horizon * STEP_COST_S
        return p.trials * max(p.horizons) * 1.3 * STEP_COST_S  # imagined steps, then the replay

    def build(self, folder):
        job = self
        policy = _policy(job.controller, job.model)
        model = job.load_world_model()
        p = job.params
        if job.test == "one_step":
            df = datasets.collect(policy, p.episodes, p.steps, p.seed, stop_on_success=False)
            pred = model.predict_delta(df[datasets.STATE].to_numpy(), df[datasets.ACTION].to_numpy())
            df[["pred_dx", "pred_dy", "pred_dz"]] = pred
            df.to_csv(folder / "one_step.csv", index=False)
        elif job.test == "drift":
            d = rollout.drift(policy, model, p.trials, p.horizon, p.seed)
            pd.DataFrame(d, columns=[f"step_{t + 1}" for t in range(d.shape[1])]).to_csv(folder / "drift.csv",
                                                                                          index=False)
        else:
            rollout.imagination(policy, model, p.trials, p.horizons, p.seed).to_csv(
                folder / "imagination.csv", index=False)
        return {}


# --- building the section -----------------------------------------------------------------------------


@dataclass
class WorldModels:
    datasets: dict[str, Artifact]
    models: dict[str, Artifact]  # the paper's world models (position + action), used by every rollout
    validation: dict[tuple[str, str], Artifact]
    markov: dict[str, Artifact] = field(default_factory=dict)  # position + velocity + action variants

    def model(self, controller: str) -> WorldModel:
        from ... import world_model as wm

        return wm.load(self.models[controller].file("model.pt"), controller=controller)


def dataset_jobs(ctx: Context, finals: dict[str, Artifact]) -> list[DatasetJob]:
    cfg, d = ctx.cfg, ctx.cfg.datasets
    return [DatasetJob(ctx.store, c, finals[c], Collection(
        episodes=d.grpo_episodes if c == "grpo" else d.episodes, max_steps=d.max_steps,
        seed=seeds.episode_base(cfg, "dataset"), stop_on_success=d.stop_on_success))
        for c in cfg.run.controllers if c in finals]


def world_model_jobs(ctx: Context, data: dict[str, Artifact]) -> list[WorldModelJob]:
    """The paper's world model per controller, then (``world_model.markov_variant``) the Markov variant."""
    w = ctx.cfg.world_model
    fit = Fit(tuple(int(h) for h in w.hidden), w.epochs, w.batch_size, w.learning_rate, w.validation_fraction,
              seeds.training_seed(ctx.cfg), "position")
    jobs = [WorldModelJob(ctx.store, c, a, fit, w.numerics) for c, a in data.items()]
    if w.markov_variant:
        markov = dataclasses.replace(fit, inputs="position_velocity")
        jobs += [WorldModelJob(ctx.store, c, a, markov, w.numerics) for c, a in data.items()]
    return jobs


def ensemble_jobs(ctx: Context, data: dict[str, Artifact]) -> list[WorldModelJob]:
    """E bootstrapped copies of the paper's world model per controller (``fidelity.ensemble_size``):
    member i trains on its own resample of whole episodes, with seed + i."""
    base = world_model_jobs(ctx, data)
    epochs = ctx.cfg.fidelity.ensemble_epochs
    return [WorldModelJob(ctx.store, j.controller, j.dataset,
                          dataclasses.replace(j.params, epochs=epochs, seed=j.params.seed + i, bootstrap=i), j.numerics)
            for j in base if j.params.inputs == "position" for i in range(ctx.cfg.fidelity.ensemble_size)]


def validation_jobs(ctx: Context, finals: dict[str, Artifact], models: dict[str, Artifact]) -> list[ValidationJob]:
    cfg, v = ctx.cfg, ctx.cfg.validation
    params = {
        "one_step": OneStep(v.one_step_episodes, v.one_step_steps, seeds.episode_base(cfg, "one_step")),
        "drift": Drift(v.drift_trials, v.drift_horizon, seeds.episode_base(cfg, "drift")),
        "imagination": Imagination(v.imagination_trials, tuple(sorted(v.imagination_horizons)),
                                   seeds.episode_base(cfg, "imagination")),
    }
    return [ValidationJob(ctx.store, c, t, finals[c], models[c], params[t])
            for t in ("imagination", "drift", "one_step") for c in models]


def split_models(jobs: list[WorldModelJob], arts: list[Artifact]) -> tuple[dict[str, Artifact], dict[str, Artifact]]:
    """(the paper's models, the Markov variants), each by controller."""
    pairs = list(zip(jobs, arts))
    return ({j.controller: a for j, a in pairs if j.params.inputs == "position"},
            {j.controller: a for j, a in pairs if j.params.inputs != "position"})


# --- tables -------------------------------------------------------------------------------------------


def dataset_table(w: WorldModels) -> pd.DataFrame:
    rows = []
    for c, art in w.datasets.items():
        df = pd.read_parquet(art.file("transitions.parquet"))
        rows.append({"controller": c, "episodes": art.manifest["episodes"], "transitions": len(df),
                     "mean_steps_per_episode": len(df) / max(art.manifest["episodes"], 1),
                     "stop_on_success": art.manifest["params"]["stop_on_success"],
                     "mean_abs_delta_m": float(np.abs(df[datasets.DELTA].to_numpy()).mean())})
    return pd.DataFrame(rows)


def training_history(w: WorldModels) -> pd.DataFrame:
    return pd.concat([pd.read_csv(a.file("history.csv")).assign(controller=c) for c, a in w.models.items()],
                     ignore_index=True)


def markov_comparison(w: WorldModels, delta_filter: float) -> pd.DataFrame:
    """One-step R² and MSE of the paper's model (position + action) beside the Markov variant
    (position + velocity + action), on the same one-step transitions."""
    from ... import world_model as wm

    rows = []
    for c, art in w.markov.items():
        df = one_step_frame(w, c)
        keep = np.linalg.norm(df[datasets.DELTA].to_numpy(), axis=1) >= delta_filter
        df = df[keep]
        true = df[datasets.DELTA].to_numpy()
        paper = df[["pred_dx", "pred_dy", "pred_dz"]].to_numpy()
        model = wm.load(art.file("model.pt"), controller=c)
        markov = model.predict_delta(df[datasets.STATE].to_numpy(), df[datasets.ACTION].to_numpy(),
                                     df[datasets.VELOCITY].to_numpy())
        if len(true) < 2:
            continue
        r2p, r2m = metrics.r2_per_axis(true, paper), metrics.r2_per_axis(true, markov)
        msep, msem = metrics.mse_per_axis(true, paper), metrics.mse_per_axis(true, markov)
        for k, axis in enumerate(metrics.AXES):
            rows.append({"controller": c, "axis": axis, "r2_position": float(r2p[k]), "r2_position_velocity": float(r2m[k]),
                         "mse_position": float(msep[k]), "mse_position_velocity": float(msem[k]), "n": int(len(true))})
    return pd.DataFrame(rows)


def model_configuration(ctx: Context) -> pd.DataFrame:
    """Table 1, from the configuration this run used."""
    w = ctx.cfg.world_model
    return pd.DataFrame([
        ("Input", "(" + ", ".join(datasets.FEATURES) + ")"),
        ("Output", "(" + ", ".join(datasets.DELTA) + ")"),
        ("Architecture", "MLP (" + ", ".join(str(h) for h in w.hidden) + ")"),
        ("Activation", "ReLU"),
        ("Loss", "MSE"),
        ("Optimizer", f"Adam ({w.learning_rate:g})"),
        ("Batch Size", str(w.batch_size)),
        ("Epochs", str(w.epochs)),
        ("Input normalization", "dataset mean / std (outputs unnormalized)"),
        ("Validation split", f"{w.validation_fraction:g} of episodes held out"),
    ], columns=["Component", "Specification"])


def one_step_frame(w: WorldModels, controller: str) -> pd.DataFrame:
    return pd.read_csv(w.validation[(controller, "one_step")].file("one_step.csv"))


def _num(v):
    return v if isinstance(v, str) else float(v)


def one_step_table(w: WorldModels, delta_filter: float) -> pd.DataFrame:
    """R² and MSE per axis per controller on transitions with ||delta|| >= delta_filter."""
    rows = []
    for c in w.models:
        df = one_step_frame(w, c)
        keep = np.linalg.norm(df[datasets.DELTA].to_numpy(), axis=1) >= delta_filter
        true = df.loc[keep, datasets.DELTA].to_numpy()
        pred = df.loc[keep, ["pred_dx", "pred_dy", "pred_dz"]].to_numpy()
        if len(true) < 2:
            r2 = mse = [f"not computed: {len(true)} transitions pass the {delta_filter:g} m filter"] * 3
        else:
            r2, mse = metrics.r2_per_axis(true, pred), metrics.mse_per_axis(true, pred)
        for k, axis in enumerate(metrics.AXES):
            rows.append({"controller": c, "axis": axis, "r2": _num(r2[k]), "mse": _num(mse[k]), "n": int(keep.sum()),
                         "delta_filter": delta_filter})
    return pd.DataFrame(rows)


def drift_table(w: WorldModels) -> pd.DataFrame:
    rows = []
    for c in w.models:
        d = pd.read_csv(w.validation[(c, "drift")].file("drift.csv")).to_numpy()
        for t in range(d.shape[1]):
            rows.append({"controller": c, "step": t + 1, "drift_mean": float(d[:, t].mean()),
                         "drift_std": float(d[:, t].std(ddof=0)), "trials": int(d.shape[0])})
    return pd.DataFrame(rows)


def drift_crossings(drift: pd.DataFrame, thresholds=(0.05, 0.10)) -> pd.DataFrame:
    rows = []
    for c, sub in drift.groupby("controller", sort=False):
        row = {"controller": c}
        for th in thresholds:
            step = metrics.first_crossing(sub["drift_mean"].to_numpy(), th)
            row[f"first_step_above_{th:.2f}m"] = step if step is not None else f"never within {int(sub.step.max())} steps"
        row["drift_at_last_step"] = float(sub["drift_mean"].iloc[-1])
        for step in (1, 3):  # the paper's early values
            at = sub[sub.step == step]
            row[f"drift_at_step_{step}"] = (float(at.drift_mean.iloc[0]) if len(at)
                                            else f"not measured: drift horizon {int(sub.step.max())}")
        row["drift_std_at_step_1"] = float(sub.drift_std.iloc[0])
        row["drift_std_at_last_step"] = float(sub.drift_std.iloc[-1])
        rows.append(row)
    return pd.DataFrame(rows)


def imagination_table(w: WorldModels) -> pd.DataFrame:
    rows = []
    for c in w.models:
        df = pd.read_csv(w.validation[(c, "imagination")].file("imagination.csv"))
        for h, sub in df.groupby("horizon"):
            rows.append({"controller": c, "horizon": int(h), "initial_distance": sub.initial_distance.mean(),
                         "final_distance": sub.final_distance.mean(),
                         "reduction": sub.initial_distance.mean() - sub.final_distance.mean(),
                         "success_rate": float(metrics.is_success(sub.final_distance).mean()),
                         "trials": int(len(sub)),
                         "simulator_final_distance": sub.simulator_final_distance.mean(),
                         "simulator_success_rate": float(metrics.is_success(sub.simulator_final_distance).mean())})
    return pd.DataFrame(rows)


def one_step_filter_effect(w: WorldModels, filters=(0.0, 0.005, 0.05)) -> pd.DataFrame:
    """R², the number of kept transitions and the share kept (of the unfiltered count) per axis at each
    small-delta filter, side by side: the evidence for the choice of filter."""
    tables = {f: one_step_table(w, f).set_index(["controller", "axis"]) for f in filters}
    unfiltered = one_step_table(w, 0.0).set_index(["controller", "axis"])["n"]
    out = pd.DataFrame(index=next(iter(tables.values())).index)
    for f, t in tables.items():
        out[f"r2_filter_{f:g}"] = t["r2"]
        out[f"n_filter_{f:g}"] = t["n"]
        out[f"kept_filter_{f:g}"] = t["n"] / unfiltered.where(unfiltered > 0)
    return out.reset_index()


def filter_evidence(effect: pd.DataFrame, filters=(0.005, 0.05)) -> str:
    """One sentence per filter from :func:`one_step_filter_effect`: the share of transitions it keeps
    (range over controllers and axes) and the R² range it gives."""
    parts = []
    for f in filters:
        kept = pd.to_numeric(effect[f"kept_filter_{f:g}"], errors="coerce").dropna()
        r2 = pd.to_numeric(effect[f"r2_filter_{f:g}"], errors="coerce").dropna()
        if kept.empty:
            parts.append(f"a {f:g} m filter: no transitions to count")
            continue
        fit = f" (R² {r2.min():.3f} to {r2.max():.3f})" if len(r2) else " (R² not assessable)"
        parts.append(f"a {f:g} m filter keeps {kept.min():.0%}-{kept.max():.0%} of the transitions{fit}")
    return "Measured in this run: " + "; ".join(parts) + "."


# --- the section's stages (hr.report.pipeline walks them) -----------------------------------------------------------


def _validated(ctx, jobs, arts, up):
    models, markov = up["world_models"]
    return WorldModels(up["datasets"], models, {(j.controller, j.test): a for j, a in zip(jobs, arts)}, markov)


STAGES: tuple[Stage, ...] = (
    Stage("datasets", "02_world_models", "collect datasets", ("controllers",),
          lambda ctx, up: dataset_jobs(ctx, up["controllers"].usable), by_controller),
    Stage("world_models", "02_world_models", "train world models", ("datasets",),
          lambda ctx, up: world_model_jobs(ctx, up["datasets"]),
          lambda ctx, jobs, arts, up: split_models(list(jobs), list(arts))),
    # the section's result (WorldModels): datasets, world models and their validation
    Stage("validation", "02_world_models", "validate world models", ("controllers", "datasets", "world_models"),
          lambda ctx, up: validation_jobs(ctx, up["controllers"].usable, up["world_models"][0]), _validated),
)
