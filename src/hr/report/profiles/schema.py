"""The profile schema: every parameter of every stage, its type, default (the paper's protocol), meaning
and constraint; and the :class:`Profile` that holds one value for each. Constraints return an error text
or None; :mod:`hr.report.profiles` turns it into a one-line :class:`ProfileError`."""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Any, Callable

PROFILE_NAMES = ("smoke", "quick", "paper")
DEFAULT_PROFILE = "quick"
CONTROLLERS = ("ppo", "sac", "grpo")


class ProfileError(ValueError):
    """A profile name, parameter name or value that is not allowed (the message is one line)."""


# --- constraints --------------------------------------------------------------------------------------
# Each field carries a check (value -> error text or None) and a one-line doc in its metadata.


def _positive(v: Any) -> str | None:
    return None if v > 0 else "must be > 0"


def _non_negative(v: Any) -> str | None:
    return None if v >= 0 else "must be >= 0"


def _unit_open(v: Any) -> str | None:
    return None if 0 < v <= 1 else "must be in (0, 1]"


def _fraction(v: Any) -> str | None:
    return None if 0 < v < 1 else "must be in (0, 1)"


SEED_MAX = 2**32 - 1  # numpy's and torch's seed range
TRAIN_SEED_MAX = 2**31 - 1  # training seeds: room for the seeds derived from them (world-model members: + 7919 k)
EPISODE_SEED_MAX = 10**7  # evaluation.seed: episode seeds add purpose offsets up to 1.9 million and an index
INT_MAX = 2**63 - 1  # any integer setting must fit numpy's int64


def _seed(v: Any) -> str | None:
    return None if 0 <= v <= TRAIN_SEED_MAX else (
        f"must be a seed in [0, {TRAIN_SEED_MAX}] (numpy accepts up to {SEED_MAX}; the rest is room for the "
        "seeds derived from it)")


def _episode_seed(v: Any) -> str | None:
    return None if 0 <= v <= EPISODE_SEED_MAX else (
        f"must be in [0, {EPISODE_SEED_MAX}] (episode seeds add offsets of up to 1.9 million and the episode "
        f"index, and must stay below numpy's {SEED_MAX})")


def _seeds(values: tuple) -> str | None:
    if len(values) == 0:
        return "must not be empty"
    for v in values:
        if _seed(v):
            return f"every entry {_seed(v)} (got {v!r})"
    if len(set(values)) != len(values):
        return "must not repeat an entry"
    return None


def _rate(v: Any) -> str | None:
    return None if 0 <= v <= 1 else "must be in [0, 1]"


def _numerics(v: Any) -> str | None:
    return None if v in ("portable", "native") else "must be portable or native"


def _each(check: Callable[[Any], str | None]) -> Callable[[Any], str | None]:
    def run(values: tuple) -> str | None:
        if len(values) == 0:
            return "must not be empty"
        for v in values:
            err = check(v)
            if err:
                return f"every entry {err} (got {v!r})"
        return None

    return run


def _choices(allowed: tuple[str, ...]) -> Callable[[Any], str | None]:
    def run(values: tuple) -> str | None:
        if len(values) == 0:
            return f"must not be empty; allowed: {', '.join(allowed)}"
        bad = [v for v in values if v not in allowed]
        if bad:
            return f"unknown {bad[0]!r}; allowed: {', '.join(allowed)}"
        if len(set(values)) != len(values):
            return "must not repeat an entry"
        return None

    return run


def _p(default: Any, doc: str, check: Callable[[Any], str | None] | None = None) -> Any:
    return field(default=default, metadata={"doc": doc, "check": check})


# --- the schema ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Run:
    seed: int = _p(0, "base seed: training seed of the sweeps and of the untrained control, and added to section 9's "
                   "world models' seeds; each final controller trains once per entry of <controller>.final_seeds", _seed)
    workers: int = _p(0, "parallel worker processes for independent trials (0 = all cores)", _non_negative)
    controllers: tuple[str, ...] = _p(CONTROLLERS, "controllers to build and report", _choices(CONTROLLERS))


@dataclass(frozen=True)
class _Sweep:
    """The sweep grid fields PPO and SAC share (each adds its third axis)."""

    sweep_learning_rates: tuple[float, ...] = _p((1e-4, 3e-4, 1e-3), "sweep grid: learning rate", _each(_positive))
    sweep_gammas: tuple[float, ...] = _p((0.95, 0.98, 0.99), "sweep grid: discount factor", _each(_unit_open))
    sweep_timesteps: int = _p(200_000, "training budget of one sweep configuration", _positive)
    sweep_eval_episodes: int = _p(100, "evaluation episodes per sweep configuration (paper: not stated)", _positive)


@dataclass(frozen=True)
class _FinalTraining:
    """How every final controller trains: its seeds, checkpoints, early stop and numerical setting."""

    final_seeds: tuple[int, ...] = _p((0, 1, 2, 3, 4), "training seeds of the final controller, one independent "
                                      "training each; the seed with the best checkpoint success is used (the paper: "
                                      "one run)", _seeds)
    eval_freq: int = _p(10_000, "checkpoint evaluation every this many steps and at the end; the best is kept "
                        "(0 = at the end only; GRPO: the paper's)", _non_negative)
    eval_episodes: int = _p(25, "episodes per checkpoint evaluation (GRPO: the paper's)", _positive)
    stop_after_perfect: int = _p(0, "stop a final training once this many checkpoints in a row solved every checkpoint "
                                 "episode (0 = train the whole budget, as the paper)", _non_negative)
    numerics: str = _p("portable", "numerical setting of its trainings (hr.numerics): portable, the same "
                       "weights on every x86-64 CPU, at no measured cost for PPO and GRPO", _numerics)


@dataclass(frozen=True)
class PPOConfig(_FinalTraining, _Sweep):
    sweep_n_steps: tuple[int, ...] = _p((1024, 2048, 4096), "sweep grid: rollout length n_steps", _each(_positive))
    learning_rate: float = _p(3e-4, "final configuration: learning rate", _positive)
    gamma: float = _p(0.98, "final configuration: discount factor", _unit_open)
    n_steps: int = _p(1024, "final configuration: rollout length", _positive)
    batch_size: int = _p(64, "minibatch size (SB3 default; the paper does not state it)", _positive)
    n_envs: int = _p(8, "environments collected side by side, n_steps split over them (the same rollout size; "
                        "the paper does not state it); section 8 trains with the same", _positive)
    final_timesteps: int = _p(500_000, "training budget of the final controller", _positive)


@dataclass(frozen=True)
class SACConfig(_FinalTraining, _Sweep):
    sweep_batch_sizes: tuple[int, ...] = _p((128, 256, 512), "sweep grid: batch size", _each(_positive))
    learning_rate: float = _p(1e-3, "final configuration: learning rate", _positive)
    gamma: float = _p(0.98, "final configuration: discount factor", _unit_open)
    batch_size: int = _p(256, "final configuration: batch size", _positive)
    learning_starts: int = _p(100, "steps of random actions before learning (SB3 default)", _non_negative)
    final_timesteps: int = _p(500_000, "training budget of the final controller", _positive)
    numerics: str = _p("native", "numerical setting of its trainings (hr.numerics): native, since the "
                       "portable MKL branch halves SAC's speed (python -m hr.report.bench numerics)", _numerics)


@dataclass(frozen=True)
class GRPOConfig(_FinalTraining):
    learning_rate: float = _p(1e-4, "learning rate (paper, final GRPO configuration)", _positive)
    n_steps: int = _p(4096, "rollout length (paper)", _positive)
    batch_size: int = _p(512, "minibatch size (paper)", _positive)
    n_epochs: int = _p(10, "PPO epochs per update (paper)", _positive)
    gamma: float = _p(0.98, "discount factor (paper)", _unit_open)
    gae_lambda: float = _p(0.95, "GAE lambda (paper)", _unit_open)
    ent_coef: float = _p(0.01, "entropy coefficient (paper)", _non_negative)
    clip_range: float = _p(0.2, "PPO clip range (paper)", _positive)
    vf_coef: float = _p(0.5, "value-function coefficient (paper)", _non_negative)
    group_size: int = _p(16, "K: candidate actions sampled per decision (paper)", _positive)
    top_k: int = _p(3, "k: one action is drawn at random among the k best candidates (paper)", _positive)
    step_scale: float = _p(0.05, "STEP_SCALE of the first-order next-state estimate, eq. 6 (paper)", _positive)
    action_penalty: float = _p(0.01, "lambda of eq. 5 (paper: not stated; chosen by the probe in 01_controllers)",
                               _non_negative)
    penalty_probe_grid: tuple[float, ...] = _p((0.0, 0.01, 0.05, 0.1, 0.5), "lambda values of the probe",
                                               _each(_non_negative))
    penalty_probe_episodes: int = _p(100, "episodes per lambda value in the probe", _positive)
    final_timesteps: int = _p(100_000, "training budget (paper)", _positive)


@dataclass(frozen=True)
class EvaluationConfig:
    episodes: int = _p(300, "episodes of the controller evaluation protocol (paper)", _positive)
    max_episode_steps: int = _p(50, "episode time limit (PandaReach-v3 default)", _positive)
    seed: int = _p(10_000, "episode i of an evaluation is reset with seed + i (disjoint from training)",
                   _episode_seed)
    min_success: float = _p(0.9, "gate: a selected controller whose checkpoint-episode success is below this is "
                            "reported as failed and left out of every later section", _rate)


@dataclass(frozen=True)
class DatasetConfig:
    episodes: int = _p(1000, "rollout episodes of the PPO and SAC datasets (paper)", _positive)
    grpo_episodes: int = _p(300, "rollout episodes of the GRPO dataset (paper)", _positive)
    max_steps: int = _p(125, "steps per dataset episode at most (paper)", _positive)
    stop_on_success: bool = _p(False, "end a dataset episode on success (paper: unstated; see 02_world_models)")


@dataclass(frozen=True)
class WorldModelConfig:
    hidden: tuple[int, ...] = _p((256, 256), "hidden layer sizes of the MLP (paper: 256, 256)", _each(_positive))
    epochs: int = _p(50, "training epochs (paper)", _positive)
    batch_size: int = _p(256, "minibatch size (paper)", _positive)
    learning_rate: float = _p(1e-3, "Adam learning rate (paper)", _positive)
    validation_fraction: float = _p(0.1, "share of dataset episodes held out for the validation loss", _fraction)
    markov_variant: bool = _p(True, "also train the position + velocity + action variant (beyond the paper)")
    numerics: str = _p("native", "numerical setting of its trainings and the ensembles' (hr.numerics): native, "
                       "since the portable MKL branch takes 1.8x as long here; their weights are then the same "
                       "only on CPUs that take the same MKL path", _numerics)


@dataclass(frozen=True)
class ValidationConfig:
    one_step_episodes: int = _p(250, "episodes of the one-step test (paper)", _positive)
    one_step_steps: int = _p(5, "steps per one-step test episode (paper)", _positive)
    delta_filter: float = _p(0.005, "one-step test keeps transitions with |delta| >= this (protocol: 0.005, text: 0.05)",
                             _non_negative)
    drift_trials: int = _p(100, "trials of the drift test (paper)", _positive)
    drift_horizon: int = _p(30, "steps of the drift test (paper)", _positive)
    imagination_trials: int = _p(1000, "trials of the imagination-only test (paper)", _positive)
    imagination_horizons: tuple[int, ...] = _p((5, 10, 20, 30), "horizons H of the imagination-only test (paper)",
                                               _each(_positive))


PAPER_SYNC_INTERVALS = (1, 2) + tuple(range(5, 101, 5))  # the paper's "1, 2, 5, 10, ..., 100"


@dataclass(frozen=True)
class HybridConfig:
    sync_intervals: tuple[int, ...] = _p(PAPER_SYNC_INTERVALS, "sync intervals N of the runtime benchmark (paper)",
                                         _each(_positive))
    timing_horizons: tuple[int, ...] = _p((50, 100, 200, 500), "rollout lengths T of the runtime benchmark (paper)",
                                          _each(_positive))
    timing_runs: int = _p(10, "independent timing runs per configuration (paper)", _positive)
    success_sync_intervals: tuple[int, ...] = _p(PAPER_SYNC_INTERVALS, "sync intervals N of the success benchmark",
                                                 _each(_positive))
    success_horizons: tuple[int, ...] = _p((50, 100, 200, 500), "rollout lengths T of the success benchmark",
                                           _each(_positive))
    reference_horizon: int = _p(100, "T of Tables 2 and 5, the frame-skip baseline and the statistics "
                                     "(paper: not stated)", _positive)
    success_episodes: int = _p(300, "episodes per success configuration at every T up to reference_horizon "
                                    "(Table 5, the statistics, section 5's fidelity baseline; paper: 300)", _positive)
    curve_episodes: int = _p(300, "episodes per success configuration at the T above reference_horizon "
                                  "(Figure 13's longer curves; the first of the success episodes, run longer)", _positive)
    trajectory_intervals: tuple[int, ...] = _p((1, 10, 100), "N of the trajectory figures (section 6; those <= "
                                               "reference_horizon are drawn)", _each(_positive))
    trajectory_episodes: int = _p(3, "episodes drawn per N in the trajectory figures", _positive)
    timeline_interval: int = _p(10, "N of Figure 2's synchronization timeline (capped at reference_horizon)", _positive)
    frame_skips: tuple[int, ...] = _p((1, 2, 5, 10, 20), "frame skips k of the coarse-timestep baseline (paper)",
                                      _each(_positive))
    frame_skip_episodes: int = _p(300, "episodes per frame skip k (on the batched engine; Table 2's k, "
                                  "hybrid.comparison_interval, runs at least hybrid.success_episodes)", _positive)
    comparison_interval: int = _p(20, "N of the hybrid rows of Table 2 (paper)", _positive)
    statistics_interval: int = _p(100, "N of the statistical comparison (paper)", _positive)
    statistics_runs: int = _p(30, "timing runs at N = statistics_interval and the longest timing T for the Welch "
                                  "test (beside the timing runs)", _positive)
    step_cost_samples: int = _p(2000, "calls per component in the per-step cost measurement", _positive)


@dataclass(frozen=True)
class EngineConfig:
    sync_intervals: tuple[int, ...] = _p((1, 2, 5, 10, 20, 50, 100), "sync intervals N of the fast-engine benchmark",
                                         _each(_positive))
    horizon: int = _p(500, "rollout length T of the fast-engine benchmark", _positive)
    batch_size: int = _p(64, "rollouts B advanced together on the batched path", _positive)
    timing_runs: int = _p(5, "independent timing runs per path and N", _positive)
    accuracy_intervals: tuple[int, ...] = _p((1, 10, 100), "N of the accuracy check (every path, same seeds)",
                                             _each(_positive))
    accuracy_episodes: int = _p(300, "episodes per N of the accuracy check, at hybrid.reference_horizon", _positive)


@dataclass(frozen=True)
class FidelityConfig:
    sync_intervals: tuple[int, ...] = _p((1, 2, 5, 10, 20, 50, 100), "fixed N of the fidelity study (both sync "
                                         "modes, both world models)", _each(_positive))
    taus: tuple[float, ...] = _p((0.005, 0.01, 0.02, 0.05, 0.1, 0.2),
                                 "adaptive sync: thresholds tau (m) on the accumulated ensemble disagreement",
                                 _each(_non_negative))
    max_interval: int = _p(100, "adaptive sync: N_max, a simulator step at the latest after N_max - 1 imagined ones",
                           _positive)
    ensemble_size: int = _p(5, "E bootstrapped world models per controller (adaptive sync)", _positive)
    ensemble_epochs: int = _p(50, "training epochs of each ensemble member (the paper's model: 50)", _positive)
    episodes: int = _p(323, "episodes per configuration (the same seeds for every configuration; from 323 the "
                            "goal's interval is at most its 0.05 margin wide for every share of disagreeing "
                            "episodes up to the margin)", _positive)


def _choices_each(allowed: tuple[str, ...]) -> Callable[[Any], str | None]:
    def check(values: tuple) -> str | None:
        bad = [v for v in values if v not in allowed]
        if bad:
            return f"unknown {bad[0]!r}; allowed: {', '.join(allowed)}"
        return None if values else "need at least one entry"
    return check


@dataclass(frozen=True)
class HybridTrainingConfig:
    algos: tuple[str, ...] = _p(("ppo", "sac"), "learners trained in the hybrid environment (ppo, sac)", _choices_each(("ppo", "sac")))
    sync_intervals: tuple[int, ...] = _p((1, 2, 5, 10), "N of the training environment (1 = plain simulation)",
                                         _each(_positive))
    models: tuple[str, ...] = _p(("position", "position_velocity"), "world-model inputs: position (the paper's) "
                                 "and position_velocity (the Markov variant)", _choices_each(("position", "position_velocity")))
    seeds: tuple[int, ...] = _p((0, 1, 2), "training seeds of every configuration (each seed's runs at every N, "
                                "N = 1 included, train in turns in one job; budgets, environments, checkpoints and "
                                "the stop rule: the learner's own ppo.* / sac.* settings)", _seeds)
    warmup: int = _p(2000, "real transitions before the first world-model fit (every step is real until then)",
                     _positive)
    refresh_every: int = _p(5000, "refit the world model after this many more real transitions", _positive)
    fit_epochs: int = _p(20, "epochs of each world-model fit (the other settings: world_model.*)", _positive)


@dataclass(frozen=True)
class ContactConfig:
    tasks: tuple[str, ...] = _p(("reach", "push"), "tasks: reach (PandaReach-v3, no contact), push (PandaPush-v3)",
                                _choices_each(("reach", "push")))
    models: tuple[str, ...] = _p(("mlp", "markov", "gru", "transformer"), "world-model families: mlp (positions, action), "
                                 "markov (positions, velocities, action), gru and transformer (the last 4 steps of "
                                 "positions and actions); on push each also reads the gripper relative to the cube",
                                 _choices_each(("mlp", "markov", "gru", "transformer")))
    dataset_episodes: int = _p(300, "episodes of the scripted controller collected for the world models", _positive)
    validation_episodes: int = _p(50, "further episodes held out for validation", _positive)
    action_noise: float = _p(0.3, "std of the Gaussian noise added to the scripted actions while collecting",
                             _non_negative)
    steps: int = _p(50, "steps per episode (the tasks' time limit)", _positive)
    hidden: int = _p(128, "hidden width of every family (two layers for the MLPs, one GRU layer)", _positive)
    epochs: int = _p(30, "training epochs of every model", _positive)
    batch_size: int = _p(256, "minibatch size", _positive)
    learning_rate: float = _p(1e-3, "Adam learning rate", _positive)
    drift_horizon: int = _p(30, "open-loop drift over this many steps (validation episodes)", _positive)
    sync_intervals: tuple[int, ...] = _p((1, 2, 5, 10, 20), "N of the hybrid benchmark on contact", _each(_positive))
    sync_modes: tuple[str, ...] = _p(("reset", "teleport"), "sync modes (teleport places the cube as well as the arm)",
                                     _choices_each(("reset", "teleport")))
    contact_intervals: tuple[int, ...] = _p((3, 5), "the contact schedule's interval M where contact is predicted "
                                            "(push, teleport; N of sync_intervals in free motion, every N > M)",
                                            _each(_positive))
    contact_margin: float = _p(0.03, "the contact trigger fires this far (m) before the arm can touch the cube",
                               _non_negative)
    placement_tolerance: float = _p(0.01, "a teleport whose arm would land farther (m) from the imagined end "
                                    "effector falls back to the simulator's own state", _positive)
    episodes: int = _p(300, "episodes per configuration of the hybrid benchmark, the selection set (the same seeds "
                       "for all)", _positive)
    decision_episodes: int = _p(323, "fresh episodes on which the chosen configuration is decided, and every push "
                                "controller ranked under it (push)", _positive)
    decision_episodes_max: int = _p(2000, "the most fresh episodes the decision is sized to (from the choice's "
                                    "disagreements, for 80% power at the margin)", _positive)
    candidates: int = _p(4, "configurations of the selection grid measured again on the choice episodes, of which "
                         "the one to decide is chosen (push)", _positive)
    choice_episodes: int = _p(323, "episodes of the choice: the pure simulator and each candidate (push)", _positive)
    batch: int = _p(25, "rollouts advanced together (the compiled path)", _positive)
    controller_episodes: int = _p(300, "episodes of the scripted controllers' evaluation protocol", _positive)
    faithful_episodes: int = _p(20, "episodes of the paper-faithful path's timing (batch-1 torch calls), N of "
                                "the grid, reset sync", _positive)


SIMULATOR_TASKS = ("PandaReach-v3", "PandaReachJoints-v3", "FetchReach-v4")  # hr.tasks.ROLLOUT_TASKS (not imported: the
# profiles load no simulator)


@dataclass(frozen=True)
class SimulatorsConfig:
    tasks: tuple[str, ...] = _p(SIMULATOR_TASKS, "tasks of section 10: PandaReach-v3 and PandaReachJoints-v3 (joint "
                                "control: 7 actions, 10 positions; panda-gym, PyBullet), FetchReach-v4 (gymnasium-robotics, "
                                "MuJoCo)", _choices_each(SIMULATOR_TASKS))
    dataset_episodes: int = _p(200, "episodes of the task's scripted controller, with action noise, that the world model "
                               "learns from", _positive)
    validation_episodes: int = _p(30, "further episodes held out for the model's one-step accuracy", _positive)
    controller_speed: float = _p(0.05, "the scripted reach controller's largest action value (0.05: 2.5 mm a step on "
                                 "either arm; goals beyond reach within the horizon fail, so success is not 1 and the "
                                 "estimate has something to get wrong)", _unit_open)
    action_noise: float = _p(0.02, "std of the Gaussian noise added to the controller's actions while collecting (the "
                             "dataset aligned to the controller, as the paper's)", _non_negative)
    steps: int = _p(50, "horizon T of every rollout (both tasks' time limit)", _positive)
    hidden: int = _p(256, "hidden width of the paper's world model (two layers)", _positive)
    epochs: int = _p(30, "world-model training epochs", _positive)
    batch_size: int = _p(256, "minibatch size", _positive)
    learning_rate: float = _p(1e-3, "Adam learning rate", _positive)
    sync_intervals: tuple[int, ...] = _p((1, 2, 5, 10, 20, 50), "N of the speedup and fidelity grid", _each(_positive))
    sync_modes: tuple[str, ...] = _p(("reset", "teleport"), "sync modes at every N > 1 (teleport: PyBullet by IK, "
                                     "MuJoCo written exactly)", _choices_each(("reset", "teleport")))
    episodes: int = _p(323, "episodes per N, the same seeds for all: the fidelity decision at the margin", _positive)
    batch: int = _p(25, "rollouts advanced together on the batched path (one timing run)", _positive)
    faithful_episodes: int = _p(20, "episodes per N of the paper-faithful path's timing (batch 1, torch model)",
                                _positive)
    sac_her_tasks: tuple[str, ...] = _p(("FetchReach-v4",), "tasks that also run with a trained controller: SAC with "
                                        "hindsight relabelling (HER, the RL Zoo's FetchReach recipe), through section "
                                        "1's seed selection and gate; () for none", _choices_each(("FetchReach-v4",)))
    sac_her_timesteps: int = _p(20_000, "SAC with HER's training budget (the RL Zoo's for FetchReach)", _positive)
    sac_her_seeds: tuple[int, ...] = _p((0, 1, 2), "training seeds of the trained controller; the best on its "
                                        "checkpoint episodes is kept (section 1's selection)", _seeds)
    sac_her_eval_freq: int = _p(2_000, "learner steps between its checkpoint evaluations (pure simulator)", _positive)
    sac_her_eval_episodes: int = _p(100, "checkpoint episodes of every evaluation (simulators_checkpoint seeds)",
                                    _positive)
    sac_her_stop_after_perfect: int = _p(0, "stop a training after this many checkpoints in a row solved every "
                                         "episode (0: train the whole budget)", _non_negative)


@dataclass(frozen=True)
class Profile:
    name: str
    run: Run = field(default_factory=Run)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    grpo: GRPOConfig = field(default_factory=GRPOConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    datasets: DatasetConfig = field(default_factory=DatasetConfig)
    world_model: WorldModelConfig = field(default_factory=WorldModelConfig)
    validation: ValidationConfig = field(default_factory=ValidationConfig)
    hybrid: HybridConfig = field(default_factory=HybridConfig)
    engine: EngineConfig = field(default_factory=EngineConfig)
    fidelity: FidelityConfig = field(default_factory=FidelityConfig)
    hybrid_training: HybridTrainingConfig = field(default_factory=HybridTrainingConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    simulators: SimulatorsConfig = field(default_factory=SimulatorsConfig)

    def items(self) -> list[tuple[str, Any]]:
        """Every parameter as (dotted name, value), in schema order."""
        out = []
        for sec in _sections():
            obj = getattr(self, sec.name)
            for f in dataclasses.fields(obj):
                out.append((f"{sec.name}.{f.name}", getattr(obj, f.name)))
        return out

    def as_dict(self) -> dict[str, Any]:
        return dict(self.items())

    def describe(self) -> str:
        """``name = value`` one a line, as ``--show-profile`` prints it."""
        lines = [f"profile = {self.name}"]
        lines += [f"{k} = {_format(v)}" for k, v in self.items()]
        return "\n".join(lines)



def _sections():
    hints = typing.get_type_hints(Profile)
    for f in dataclasses.fields(Profile):
        if f.name == "name":
            continue
        yield _Section(f.name, hints[f.name])


@dataclass(frozen=True)
class _Section:
    name: str
    type_: type


def _format(v: Any) -> str:
    if isinstance(v, tuple):
        return "[" + ", ".join(_format(x) for x in v) + "]"
    if isinstance(v, str):
        return v
    return repr(v)
