"""Section 10 (beyond the paper): does hybrid rollout generalize beyond one simulator, and where does it pay?

One job per task (:data:`hr.tasks.ROLLOUT_TASKS`: PandaReach-v3 on panda-gym / PyBullet, FetchReach-v4 on
gymnasium-robotics / MuJoCo), run side by side, each through the same library paths (:class:`hr.tasks.Task`):

1. **data and model**: ``dataset_episodes`` episodes of the task's scripted controller with Gaussian action
   noise (:func:`hr.datasets.collect`), and the paper's world model (position and action in, the end
   effector's delta out, two hidden layers) trained on them;
2. **component costs** side by side in one process: the simulator's step, the world model's call and the
   policy's, on the batched path (:func:`hr.cost_model.component_costs`, a batch of ``batch``) and on the
   paper-faithful path (one ``env.step``, one batch-1 torch call, one policy call), medians of interleaved rounds;
3. **speedup and fidelity**: ``episodes`` episodes at every N of ``sync_intervals`` (reset sync), in runs of
   ``batch`` rollouts advanced together (:func:`hr.fast_rollout` with the task), every N interleaved within
   each run on the same seeds. The speedup is the median over runs of the CPU seconds per episode at N = 1
   over that at N, beside the speedup :func:`hr.cost_model.implied_speedup` predicts from the costs of step 2;
   the hybrid estimate of final-state success is decided against the pure simulator's on the same episodes as
   section 5 decides it (a 95% interval of the paired difference, within 0.05 only where it all lies at or
   below 0.05). The paper-faithful path (:func:`hr.hybrid_rollout` with the task, batch 1) is timed on
   ``faithful_episodes`` of the same seeds.

Besides the scripted controller, each task of ``sac_her_tasks`` (FetchReach-v4) runs the same study with a
**trained** controller: SAC with hindsight relabelling (SB3's ``HerReplayBuffer``, the RL Zoo's FetchReach recipe:
:data:`SAC_HER`), trained on ``sac_her_seeds`` and checkpointed on the pure simulator, the best seed kept and gated
as section 1 keeps and gates its controllers (:func:`hr.report.sections.controllers.seed_table`, ``gate_table``;
``evaluation.min_success``). Its world model learns from its own noisy episodes, and its rollouts run SB3's own
network (one stacked call a step at every N, so N = 1 and N > 1 time the same arithmetic). A controller below the
gate is left out loudly, as section 1 leaves one out.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pandas as pd

from ... import cost_model
from ...datasets import as_index
from ...engine import CompiledWorldModel
from .. import seeds
from ..context import Context
from ..jobs import DIRECT_STEP_S, Job, Stage, TaskResults, study_from
from ..store import Artifact, Spec, Store
from .controllers import Checkpoints, TrainJob, gate_table, seed_table

VERSION = 3  # 2: a controller column (the scripted one, or the trained SAC with HER); 3: one_step has positions and r2_min
TOLERANCE = 0.05  # the margin of the fidelity decision (section 5's)
SIMULATOR = {"PandaReach-v3": "PyBullet, panda-gym", "PandaReachJoints-v3": "PyBullet, panda-gym",
             "FetchReach-v4": "MuJoCo, gymnasium-robotics"}
SCRIPTED, TRAINED = "scripted", "sac_her"  # the study's controller: the task's slow scripted reach, or SAC with HER
# the RL Zoo's SAC + HER for FetchReach (hyperparams/her.yml, without its observation normalization and time feature)
SAC_HER = {"learning_rate": 1e-3, "gamma": 0.95, "batch_size": 256, "buffer_size": 1_000_000, "learning_starts": 1000,
           "her": {"n_sampled_goal": 4, "goal_selection_strategy": "future"}, "net_arch": [64, 64], "n_critics": 1}


@dataclass(frozen=True)
class SimulatorStudy:
    """What section 10 runs on one task, built from the profile once (:func:`simulator_jobs`)."""

    dataset_episodes: int
    validation_episodes: int
    controller_speed: float
    action_noise: float
    steps: int
    hidden: int
    epochs: int
    batch_size: int
    learning_rate: float
    sync_intervals: tuple[int, ...]
    sync_modes: tuple[str, ...]
    episodes: int
    batch: int
    faithful_episodes: int
    seed: int  # the dataset's episodes
    bench_seed: int  # the benchmark's episodes
    train_seed: int = 0  # run.seed: added to ``seed`` for the world model's fit


@dataclass(frozen=True)
class SimulatorJob(Job):
    store: Store
    task: str
    params: SimulatorStudy
    controller: str = SCRIPTED  # or TRAINED, with its artifact in ``model``
    model: Artifact | None = None  # the trained controller (section 10's gated SAC with HER)
    simulator_share: ClassVar[float] = 0.8

    @property
    def label(self) -> str:
        return self.task if self.controller == SCRIPTED else f"{self.task}-{self.controller}"

    @property
    def spec(self) -> Spec:
        return Spec("simulators", self.label, {"task": self.task, "controller": self.controller,
                                               **dataclasses.asdict(self.params)},
                    {"model": self.model} if self.model is not None else {}, VERSION, self.params.seed)

    @property
    def cost(self) -> float:
        p = self.params
        grid = _grid(p)
        real = sum(-(-p.steps // n) for _, n in grid)  # a rollout's real steps, summed over the grid
        imagined = len(grid) * p.steps - real
        teleports = sum(-(-p.steps // n) - 1 for m, n in grid if m == "teleport")
        faithful = sum(-(-p.steps // n) for n in p.sync_intervals)
        # a real step: the simulator's (MuJoCo's Fetch step about 0.8 of PyBullet's, joint control's 1.2: its 14 joint
        # reads; measured side by side) and 0.3 ms
        # of the loop around it; an imagined one 0.05 ms, a teleport 0.2 ms (PyBullet's IK); the fit; x0.9: the 85f3623
        # cold quick run's 96 CPU s for both against 52 planned at x0.5
        sim = DIRECT_STEP_S * (0.8 if self.task.startswith("Fetch") else 1.2 if "Joints" in self.task else 1.0)
        steps = (p.dataset_episodes + p.validation_episodes) * p.steps + p.episodes * real + p.faithful_episodes * faithful
        policy = 0.0
        if self.controller != SCRIPTED:  # SB3's network: 0.3 ms a call, once a step of a batch (a row on the faithful path)
            policy = 0.3e-3 * ((p.dataset_episodes + p.validation_episodes + p.faithful_episodes * len(p.sync_intervals))
                               * p.steps + -(-p.episodes // p.batch) * len(grid) * p.steps)
        return 0.9 * (steps * (sim + 0.3e-3) + p.episodes * (imagined * 0.05e-3 + teleports * 0.2e-3) +
                      p.epochs * p.dataset_episodes * p.steps * 4e-5) + policy

    def build(self, folder):
        import torch
        from threadpoolctl import threadpool_limits

        from ... import world_model as wm

        torch.set_num_threads(1)
        sb3 = None
        if self.model is not None:
            from ...controllers.training import load_model
            from ...tasks import task

            sb3 = load_model("sac", self.model.file("model.zip"), env=task(self.task).make(self.params.steps))
        with threadpool_limits(limits=1):
            frames, model = study(self.task, self.params, sb3, self.controller)
        for name, df in frames.items():
            df.to_csv(folder / f"{name}.csv", index=False)
        wm.save(model, folder / "world_model.pt")
        return {}


def study(task_name: str, p: SimulatorStudy, sb3=None, label: str = SCRIPTED) -> tuple[dict[str, pd.DataFrame], object]:
    """Everything section 10 measures on one task (module docstring): frames ``costs``, ``runs`` (CPU seconds
    per episode, per run and N), ``episodes`` (per episode and N: the hybrid estimate and the simulator's
    success), ``faithful`` (the paper-faithful path's CPU seconds per episode), and the world model. ``sb3``: a
    trained SB3 controller of the task (its rollouts in SB3's arithmetic at every N), else the scripted one;
    ``label``: the frames' ``controller``."""
    from ... import datasets, sync, tasks
    from ... import world_model as wm
    from ...policies import as_callable
    from ...rollout import hybrid_rollout

    t = tasks.task(task_name)
    policy = controller(t, p.controller_speed) if sb3 is None else sb3  # what the batched loop takes
    act = policy.predict if sb3 is None else as_callable(sb3, t)  # observation -> the end effector's action
    arithmetic = "auto" if sb3 is None else "compiled"  # SB3's stacked call at every N: one clock for N = 1 and N
    rng = np.random.default_rng(p.seed)

    def noisy(obs):
        return np.clip(act(obs) + rng.normal(0.0, p.action_noise, t.actions), -1.0, 1.0)

    data = datasets.collect(noisy, p.dataset_episodes + p.validation_episodes, p.steps, p.seed, stop_on_success=False,
                            task=t)
    cols = datasets.columns(t)
    train, val = data[data.episode < p.dataset_episodes], data[data.episode >= p.dataset_episodes]
    # the deltas are millimetres (a step moves the arm at most 2.5 mm): trained on them raw, the paper's model stays
    # far off (one-step R² below 0 here), so its outputs are normalized (WorldModel's normalize_outputs)
    model, _ = wm.fit(train, hidden=(p.hidden, p.hidden), epochs=p.epochs, batch_size=p.batch_size,
                      learning_rate=p.learning_rate, validation_fraction=None, seed=p.seed + p.train_seed,
                      controller=f"{label} {task_name}", normalize_outputs=True, task=t)
    compiled = CompiledWorldModel(model)
    predicted = compiled.delta(val[cols.state].to_numpy(), val[cols.velocity].to_numpy(), val[cols.action].to_numpy())
    truth = val[cols.delta].to_numpy()
    r2 = 1.0 - ((predicted - truth) ** 2).sum(axis=0) / ((truth - truth.mean(axis=0)) ** 2).sum(axis=0)
    ee = slice(0, 3)  # the end effector's (every reach task's first 3 positions); its error in mm
    one_step = pd.DataFrame([{"validation_episodes": p.validation_episodes, "transitions": len(val),
                              **{f"r2_{a}": float(v) for a, v in zip("xyz", r2[ee])},
                              "positions": len(r2), "r2_min": float(r2.min()),
                              "delta_std_mm": float(truth[:, ee].std(axis=0).mean() * 1e3),
                              "error_mm_mean": float(np.linalg.norm(predicted[:, ee] - truth[:, ee], axis=1).mean() * 1e3)}])
    envs = [t.make(p.steps) for _ in range(p.batch)]
    bench = [p.bench_seed + i for i in range(p.episodes)]
    costs = cost_model.component_costs(envs, policy, compiled, p.steps, bench[:p.batch], task=t)
    faithful_costs = _faithful_costs(t, act, model, p.steps, bench[0])
    cost_rows = [{"path": "batched", "batch": p.batch, **costs}, {"path": "paper-faithful", "batch": 1, **faithful_costs}]
    runs, episodes = [], []
    for r, lo in enumerate(range(0, p.episodes, p.batch)):
        seeds_ = bench[lo:lo + p.batch]
        members = envs[:len(seeds_)]
        for mode, n in _grid(p):  # interleaved within the run: a neighbour slows every configuration alike
            starts = [e.reset(seed=s)[0] for e, s in zip(members, seeds_)]
            c0 = time.process_time()
            rec = sync.fast_rollout(members, policy, compiled, n, p.steps, seeds_, mode=mode, starts=starts, task=t,
                                    arithmetic=arithmetic)
            cpu = time.process_time() - c0
            runs.append({"run": r, "sync_mode": mode, "sync_interval": n, "rollouts": len(seeds_),
                         "cpu_s_per_episode": cpu / len(seeds_), "teleports": len(rec.placement_error or ()),
                         "placement_error_mm_max": 1e3 * max(rec.placement_error or [0.0])})
            for b, s in enumerate(seeds_):
                m = rec.member(b).summary()
                sim_d = float(np.linalg.norm(rec.simulator[b, -1, slice(*t.goal_of)] - rec.goal[b]))
                episodes.append({"seed": s, "sync_mode": mode, "sync_interval": n,
                                 "final_state_success": m["final_state_success"], "any_time_success": m["any_time_success"],
                                 "simulator_final_state_success": sim_d < t.threshold})
    faithful = []
    env = t.make(p.steps)
    for i in range(min(p.faithful_episodes, p.episodes)):
        for n in p.sync_intervals:
            start = env.reset(seed=bench[i])[0]
            c0 = time.process_time()
            hybrid_rollout(env, act, model, n, p.steps, bench[i], record=False, start=start, task=t)
            faithful.append({"episode": i, "sync_interval": n, "cpu_s_per_episode": time.process_time() - c0})
    frames = {"costs": pd.DataFrame(cost_rows), "runs": pd.DataFrame(runs), "episodes": pd.DataFrame(episodes),
              "faithful": pd.DataFrame(faithful), "one_step": one_step}
    return {k: v.assign(task=task_name, controller=label) for k, v in frames.items()}, model


def _grid(p: SimulatorStudy) -> list[tuple[str, int]]:
    """(sync mode, N) of the benchmark: N = 1 once (every step real: the pure simulator), each mode at every N > 1."""
    return [("reset", 1)] * (1 in p.sync_intervals) + [(m, n) for m in p.sync_modes for n in p.sync_intervals if n > 1]


def controller(t, speed: float):
    """Section 10's controller on task ``t``: its scripted reach, every action value at most ``speed``."""
    return t.policy.slowed(speed)


def _faithful_costs(t, act, model, horizon: int, seed: int, rounds: int = 3) -> dict[str, float]:
    """The paper-faithful path's components (ms): one ``env.step`` of the task's action, one batch-1 torch world-model
    call, one policy call on an observation dictionary; medians of ``rounds`` interleaved rounds of ``horizon``. The
    policy is timed on the reset observation and the simulator replays those actions (a call's cost does not depend
    on the observation; the slow controller's actions are saturated, as in the rollouts)."""
    env = t.make(horizon)
    out: dict[str, list[float]] = {"policy_ms": [], "world_model_ms": [], "simulator_ms": []}
    for _ in range(rounds):
        obs = env.reset(seed=seed)[0]
        actions, states = [], []
        c0 = time.perf_counter()
        for _ in range(horizon):
            actions.append(act(obs))
        c1 = time.perf_counter()
        for a in actions:
            obs = env.step(t.env_action(a))[0]
            states.append(np.asarray(obs["observation"][as_index(t.layout.positions)], np.float64))
        c2 = time.perf_counter()
        for s, a in zip(states, actions):
            model.predict_delta(s, a)
        c3 = time.perf_counter()
        out["policy_ms"].append((c1 - c0) / horizon * 1e3)
        out["simulator_ms"].append((c2 - c1) / horizon * 1e3)
        out["world_model_ms"].append((c3 - c2) / horizon * 1e3)
    return {k: float(np.median(v)) for k, v in out.items()}


@dataclass(frozen=True)
class StepCostJob(Job):
    """One step of every task (:data:`hr.tasks.TASK_NAMES`: the push tasks too), side by side in one process
    (:func:`hr.cost_model.step_costs`)."""

    store: Store
    tasks: tuple[str, ...]
    steps: int
    rounds: int = 5
    simulator_share: ClassVar[float] = 0.9

    @property
    def spec(self) -> Spec:
        return Spec("simulators", "step-costs", {"tasks": list(self.tasks), "steps": self.steps, "rounds": self.rounds},
                    {}, VERSION)

    @property
    def cost(self) -> float:
        return 2 * self.rounds * len(self.tasks) * (self.steps * (DIRECT_STEP_S + 0.3e-3) + 0.05)

    def build(self, folder):
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1):
            pd.DataFrame(cost_model.step_costs(self.tasks, self.steps, self.rounds)).to_csv(folder / "steps.csv",
                                                                                             index=False)
        return {}


def step_cost_jobs(ctx: Context) -> list[StepCostJob]:
    from ...tasks import TASK_NAMES

    return [StepCostJob(ctx.store, TASK_NAMES, ctx.cfg.simulators.steps)]


def step_table(art) -> pd.DataFrame:
    """``simulators_steps``: one step of every task, ``env.step`` and the batched loop's direct step (ms), measured
    side by side in one process, and each against PandaReach's."""
    df = pd.read_csv(art.file("steps.csv"))
    df["simulator"] = df.task.map({**SIMULATOR, "PandaPush-v3": SIMULATOR["PandaReach-v3"],
                                   "FetchPush-v4": SIMULATOR["FetchReach-v4"]})
    reach = df.set_index("task").loc["PandaReach-v3"]
    df["env_step_vs_panda_reach"] = df.env_step_ms / reach.env_step_ms
    df["direct_step_vs_panda_reach"] = df.direct_step_ms / reach.direct_step_ms
    return df


def _study(ctx: Context) -> SimulatorStudy:
    """What every section 10 study runs, from the profile."""
    return study_from(SimulatorStudy, ctx.cfg.simulators, seed=seeds.episode_base(ctx.cfg, "simulators_dataset"),
                      bench_seed=seeds.episode_base(ctx.cfg, "simulators_benchmark"),
                      train_seed=seeds.training_seed(ctx.cfg))


def simulator_jobs(ctx: Context) -> list[SimulatorJob]:
    """The scripted controller's study on every task of ``simulators.tasks``."""
    return [SimulatorJob(ctx.store, task, _study(ctx)) for task in ctx.cfg.simulators.tasks]


def trained_controller_jobs(ctx: Context) -> list[TrainJob]:
    """SAC with HER (:data:`SAC_HER`) on every task of ``simulators.sac_her_tasks``, one training per seed of
    ``sac_her_seeds``, checkpointed on the pure simulator (``simulators_checkpoint`` episodes): section 1's final
    training, on another task."""
    s = ctx.cfg.simulators
    checkpoint = Checkpoints(s.sac_her_eval_freq, s.sac_her_eval_episodes, seeds.episode_base(ctx.cfg, "simulators_checkpoint"),
                             "deterministic", s.sac_her_stop_after_perfect)
    return [TrainJob(ctx.store, "simulators", f"{TRAINED}-{task}-s{seed}", "sac", SAC_HER, s.sac_her_timesteps, seed,
                     checkpoint=checkpoint, max_episode_steps=s.steps, numerics=ctx.cfg.sac.numerics, task=task)
            for task in s.sac_her_tasks for seed in s.sac_her_seeds]


@dataclass
class TrainedControllers:
    """Section 10's trained controllers: every seed's checkpoint record (``selection``, section 1's
    :func:`~hr.report.sections.controllers.seed_table`), the kept seed of each task against the gate (``gate``), and the
    kept controllers that passed it, by task (``kept``)."""

    selection: pd.DataFrame
    gate: pd.DataFrame
    kept: dict[str, Artifact]

    @property
    def failed(self) -> dict[str, str]:
        return {r.controller: r.reason for r in self.gate.itertuples() if not r.passed} if len(self.gate) else {}


def controller_name(task: str) -> str:
    """The name of a task's trained controller in the selection and gate tables."""
    return f"{TRAINED}-{task}"


def collect_trained(ctx: Context, jobs: list[TrainJob], arts: list[Artifact]) -> TrainedControllers:
    """The best seed of each task's trainings (checkpoint success, then reward, then the lowest seed) and the gate
    (``evaluation.min_success``), as section 1 selects and gates; a task below it is announced and left out. Planned
    artifacts (``--plan``): the first seed stands in."""
    from .. import progress

    per: dict[str, list[tuple[int, Artifact]]] = {}
    for j, a in zip(jobs, arts):
        per.setdefault(j.task, []).append((j.seed, a))
    if any(a.manifest.get("planned") for a in arts):
        return TrainedControllers(pd.DataFrame(), pd.DataFrame(), {task: runs[0][1] for task, runs in per.items()})
    if not per:
        return TrainedControllers(pd.DataFrame(), pd.DataFrame(), {})
    selection = seed_table({controller_name(task): runs for task, runs in per.items()})
    gate = gate_table(selection, ctx.cfg.evaluation.min_success)
    kept = {}
    for task, runs in per.items():
        row = gate[gate.controller == controller_name(task)].iloc[0]
        if row.passed:
            kept[task] = dict(runs)[int(row.selected_seed)]
        else:
            progress.notice(f"GATE: {row.reason}; section 10 leaves its trained-controller study out")
    return TrainedControllers(selection, gate, kept)


def trained_simulator_jobs(ctx: Context, trained: TrainedControllers) -> list[SimulatorJob]:
    """Section 10's study with each task's trained controller that passed the gate."""
    return [SimulatorJob(ctx.store, task, _study(ctx), TRAINED, art) for task, art in trained.kept.items()]


class SimulatorResults(TaskResults):
    """Section 10's artifacts by study (the task, and ``<task>-sac_her`` for a trained controller's)."""


def cost_table(res: SimulatorResults) -> pd.DataFrame:
    """``simulators_costs``: per task and path, the components (ms a step, for the path's batch) and the ratio
    of the simulator's step to the rest of an imagined step (policy and world model), and the speedup the cost
    model gives as N grows without bound."""
    df = res.frames("costs")
    df.insert(1, "simulator", df.task.map(SIMULATOR))
    df["simulator_to_model_ratio"] = df.simulator_ms / (df.policy_ms + df.world_model_ms)
    df["speedup_cap"] = [cost_model.speedup_cap(r) for r in df.to_dict("records")]
    return df[["task", "controller", "simulator", "path", "batch", "simulator_ms", "world_model_ms", "policy_ms",
               "simulator_to_model_ratio", "speedup_cap"]]


def speedup_table(res: SimulatorResults, steps: int) -> pd.DataFrame:
    """``simulators_speedup``: per task, path, sync mode and N, the measured speedup (median over runs of the CPU
    seconds per episode at N = 1 over that at N; the paper-faithful path, reset sync only: the ratio of the
    medians over episodes) beside the cost model's, and on the batched path the hybrid estimate of final-state
    success decided against the pure simulator's on the same episodes (module docstring), with the teleports'
    largest placement error."""
    from .contact import verdict
    from .fidelity import paired_error_interval

    costs = res.frames("costs").set_index(["task", "controller", "path"])
    runs, eps, faithful = res.frames("runs"), res.frames("episodes"), res.frames("faithful")
    rows = []
    for task, ctrl in runs[["task", "controller"]].drop_duplicates().itertuples(index=False):
        r = runs[(runs.task == task) & (runs.controller == ctrl)]
        base = r[r.sync_interval == 1].set_index("run").cpu_s_per_episode
        e = eps[(eps.task == task) & (eps.controller == ctrl)]
        truth = e[e.sync_interval == 1].set_index("seed").simulator_final_state_success.astype(bool)
        c = costs.loc[(task, ctrl, "batched")].to_dict()
        for (mode, n), g in r.groupby(["sync_mode", "sync_interval"], sort=False):
            g = g.set_index("run")
            mine = e[(e.sync_mode == mode) & (e.sync_interval == n)].set_index("seed").final_state_success.astype(bool)
            mine = mine.reindex(truth.index)
            low, high = paired_error_interval(mine.to_numpy(), truth.to_numpy())
            speed = float(np.median(base.reindex(g.index) / g.cpu_s_per_episode))
            implied = cost_model.implied_speedup(c, steps, int(n))
            rows.append({"task": task, "controller": ctrl, "simulator": SIMULATOR[task], "path": "batched", "sync_mode": mode,
                         "sync_interval": int(n), "speedup": speed, "implied_speedup": implied,
                         "measured_over_implied": speed / implied, "runs": int(len(g)), "episodes": int(len(mine)),
                         "pure_simulator_final_state_success": float(truth.mean()),
                         "final_state_success": float(mine.mean()),
                         "final_state_error": abs(float(mine.mean()) - float(truth.mean())),
                         "final_state_error_low": low, "final_state_error_high": high,
                         "estimate_verdict": verdict(low, high, len(mine), TOLERANCE),
                         "teleports": int(g.teleports.sum()), "placement_error_mm_max": float(g.placement_error_mm_max.max()),
                         "note": "the estimate decided against the pure simulator on the same episodes"})
        f = faithful[(faithful.task == task) & (faithful.controller == ctrl)].pivot(
            index="episode", columns="sync_interval", values="cpu_s_per_episode")
        c = costs.loc[(task, ctrl, "paper-faithful")].to_dict()
        for n in f.columns:
            speed, implied = float(np.median(f[1]) / np.median(f[n])), cost_model.implied_speedup(c, steps, int(n))
            rows.append({"task": task, "controller": ctrl, "simulator": SIMULATOR[task], "path": "paper-faithful",
                         "sync_mode": "reset",
                         "sync_interval": int(n), "speedup": speed, "implied_speedup": implied,
                         "measured_over_implied": speed / implied, "runs": int(len(f)),
                         "note": "timed only: the estimate is the batched path's rows (the same loop's semantics)"})
    return pd.DataFrame(rows)


def pays_up_to(speed: pd.DataFrame, steps: int) -> pd.DataFrame:
    """``simulators_pays_up_to``: per task, the largest measured speedup (batched path) at which the hybrid
    estimate is shown within the margin with the simulator still synchronizing (N < T: a real step after the
    first), its sync mode and N, and apart from it the same for imagination alone (N >= T: only the first step
    is real, so the sync mode does nothing); where none is, says so."""
    rows = []
    for (task, ctrl), g in speed[speed.path == "batched"].groupby(["task", "controller"], sort=False):
        row = {"task": task, "controller": ctrl, "simulator": g.simulator.iloc[0], "episodes": int(g.episodes.iloc[0])}
        for kind, part in (("synced", g[(g.sync_interval > 1) & (g.sync_interval < steps)]),
                           ("imagined", g[g.sync_interval >= steps])):
            ok = part[part.estimate_verdict == "within"]
            best = ok.loc[ok.speedup.idxmax()] if len(ok) else None
            none = ("no N of the grid reaches T" if not len(part) else
                    f"no {'1 < N < T' if kind == 'synced' else 'N >= T'} shown within 0.05")
            row.update({f"{kind}_speedup_within": None if best is None else float(best.speedup),
                        f"{kind}_speedup_within_text": "" if best is not None else none,
                        f"{kind}_sync_mode": None if best is None else best.sync_mode,
                        f"{kind}_sync_interval": None if best is None else int(best.sync_interval),
                        f"{kind}_error_high": None if best is None else float(best.final_state_error_high)})
        row["note"] = "; ".join(row[f"{k}_speedup_within_text"] for k in ("synced", "imagined")
                                if row[f"{k}_speedup_within_text"]) or "both shown within 0.05"
        rows.append(row)
    return pd.DataFrame(rows)


def break_even(gains: pd.DataFrame, step_s: float) -> pd.DataFrame:
    """``simulators_break_even``: section 8's hybrid training against N = 1, priced as C = S c + R (CPU seconds to
    0.95 = simulator steps to it x a simulator step's cost c, plus the rest R: the learner, the imagined steps, the
    model fits, the evaluations). With c measured (``step_s``: in section 8's own runs, :func:`training_step_cost_s`, so
    that S c and C are read off one clock), R follows for each run, and the break-even step
    cost c* = (R_N - R_1) / (S_1 - S_N): above it, training at N costs fewer CPU seconds than at N = 1. Rows
    where section 8 did not decide the crossing (a seed short of 0.95) say so."""
    rows = []
    for algo, g in gains.groupby("algo", sort=False):
        base = g[g.sync_interval == 1]
        for r in g[g.sync_interval > 1].itertuples():
            row = {"algo": algo, "sync_interval": int(r.sync_interval), "model": r.model,
                   "step_ms_measured": step_s * 1e3}
            if not len(base) or pd.isna(r.median_cpu_s_to_095) or pd.isna(base.median_cpu_s_to_095.iloc[0]):
                rows.append({**row, "note": "not decided: a seed short of 0.95 in section 8"})
                continue
            if not np.isfinite(step_s):
                rows.append({**row, "note": "not priced: section 8's runs did not record their simulator steps' CPU "
                                            "time (an artifact before hybrid_training version 3)"})
                continue
            b = base.iloc[0]
            s1, sn = float(b.median_simulator_steps_to_095), float(r.median_simulator_steps_to_095)
            c1, cn = float(b.median_cpu_s_to_095), float(r.median_cpu_s_to_095)
            r1, rn = c1 - s1 * step_s, cn - sn * step_s
            row.update({"simulator_steps_n1": s1, "simulator_steps": sn, "cpu_s_n1": c1, "cpu_s": cn,
                        "rest_cpu_s_n1": r1, "rest_cpu_s": rn})
            if s1 <= sn:
                row["note"] = "never: as many simulator steps as at N = 1"
            else:
                star = (rn - r1) / (s1 - sn)
                row.update({"break_even_step_ms": max(star, 0.0) * 1e3, "break_even_over_measured": max(star, 0.0) / step_s,
                            "saves_cpu_now": bool(cn < c1), "note": "priced from section 8's medians over seeds"})
            rows.append(row)
    return pd.DataFrame(rows)


def training_gains(res) -> pd.DataFrame:
    """Section 8's gains table (:func:`hr.report.sections.hybrid_training.gains_table`) from its stage's result."""
    from .hybrid_training import gains_table, summary_table

    return gains_table(summary_table(res))


def training_step_cost_s(res) -> float:
    """The simulator step's CPU seconds in section 8's own runs (:func:`hr.report.sections.hybrid_training.step_cost_s`):
    the c that :func:`break_even` prices them with, measured on their clock."""
    from .hybrid_training import step_cost_s as measured
    from .hybrid_training import summary_table

    return measured(summary_table(res))


def predicted_ratio(row, extra_s: float) -> float:
    """The CPU-seconds ratio to N = 1 that :func:`break_even`'s prices give with every simulator step ``extra_s``
    dearer: (C_N + S_N e) / (C_1 + S_1 e)."""
    return (row["cpu_s"] + row["simulator_steps"] * extra_s) / (row["cpu_s_n1"] + row["simulator_steps_n1"] * extra_s)


def answer(speed: pd.DataFrame, costs: pd.DataFrame, pays: pd.DataFrame) -> str:
    """This run's answer, from the tables (at most 120 words)."""
    parts = []
    for _, p in pays.iterrows():
        mine = (costs.task == p.task) & (costs.controller == p.controller)
        c = costs[mine & (costs.path == "batched")].iloc[0]
        g = speed[(speed.task == p.task) & (speed.controller == p.controller) & (speed.path == "batched") &
                  (speed.sync_mode == "reset")]
        top = g.sort_values("sync_interval").iloc[-1]
        if pd.isna(p.synced_speedup_within):
            keep = "with the simulator synchronizing, the estimate is not shown within 0.05 at any N > 1"
        else:
            keep = (f"the estimate stays within 0.05 up to {p.synced_speedup_within:.1f}x ({p.synced_sync_mode}, "
                    f"N = {int(p.synced_sync_interval)})")
        synced = g[(g.sync_interval > 1) & (g.sync_interval < g.sync_interval.max())]
        failed = synced[synced.estimate_verdict != "within"]
        if len(failed):
            keep += (f"; under reset sync it is not within at {len(failed)} of the {len(synced)} N from "
                     f"{int(synced.sync_interval.min())} to {int(synced.sync_interval.max())}")
        who = "" if p.controller == SCRIPTED else ", its trained SAC with HER"
        parts.append(f"**{p.task}**{who} ({p.simulator}): a step costs {c.simulator_ms / c.batch:.2f} ms, "
                     f"{c.simulator_to_model_ratio:.0f}x the policy and model; at N = {int(top.sync_interval)} "
                     f"{top.speedup:.1f}x measured, {top.implied_speedup:.1f}x predicted; {keep}.")
    return "**This run's answer.** " + " ".join(parts)


STAGES: tuple[Stage, ...] = (
    # one job per task (data, model, costs, speedup and fidelity), side by side
    Stage("simulators", "10_simulators", "simulators", (), lambda ctx, up: simulator_jobs(ctx),
          lambda ctx, jobs, arts, up: SimulatorResults({j.label: a for j, a in zip(jobs, arts)}), longest_first=True),
    # the trained controllers (SAC with HER), one training per seed, then selected and gated as section 1's
    Stage("simulator_controllers", "10_simulators", "simulator controllers", (),
          lambda ctx, up: trained_controller_jobs(ctx), lambda ctx, jobs, arts, up: collect_trained(ctx, jobs, arts),
          longest_first=True),
    # the same study with each trained controller that passed the gate
    Stage("simulators_trained", "10_simulators", "simulators (trained controllers)", ("simulator_controllers",),
          lambda ctx, up: trained_simulator_jobs(ctx, up["simulator_controllers"]),
          lambda ctx, jobs, arts, up: SimulatorResults({j.label: a for j, a in zip(jobs, arts)})),
    # one step of every task, the push tasks too, side by side in one job
    Stage("simulator_steps", "10_simulators", "simulator steps", (), lambda ctx, up: step_cost_jobs(ctx),
          lambda ctx, jobs, arts, up: arts[0]),
)
