"""One seeding helper: every stage takes its seeds from here, so seed ranges never overlap.

Training runs use ``run.seed``. Episode i of an evaluation is reset with ``base(purpose) + i``, where the
base separates the final evaluation protocol from checkpoint selection, sweep scoring and probes, so that
no checkpoint or configuration is selected on the episodes it is finally reported on. Purposes are
``SPACING`` apart; :func:`extents` says how many seeds a profile draws from each, and
:func:`check_disjoint` refuses a profile whose counts would reach the next purpose's seeds.
"""

from __future__ import annotations

from typing import Any

Profile = Any  # a hr.report.profiles.Profile (not imported: the profiles check their seed ranges with this module)

SPACING = 100_000
_OFFSETS = {"evaluation": 0, "checkpoint": 100_000, "sweep": 200_000, "probe": 300_000, "dataset": 400_000,
            "one_step": 500_000, "drift": 600_000, "imagination": 700_000, "hybrid": 800_000, "timing": 900_000,
            "frame_skip": 1_000_000, "engine": 1_100_000, "contact_controller": 1_200_000,
            "contact_dataset": 1_300_000, "contact_benchmark": 1_400_000, "margin": 1_500_000,
            "contact_decision": 1_600_000, "contact_choice": 1_700_000,
            "simulators_dataset": 1_800_000, "simulators_benchmark": 1_900_000, "simulators_checkpoint": 2_000_000}
PURPOSES = tuple(_OFFSETS)


def training_seed(cfg: Profile) -> int:
    return cfg.run.seed


def episode_base(cfg: Profile, purpose: str) -> int:
    if purpose not in _OFFSETS:
        raise ValueError(f"purpose: unknown {purpose!r}; allowed: {', '.join(PURPOSES)}")
    return cfg.evaluation.seed + _OFFSETS[purpose]


def extents(cfg: Profile) -> dict[str, tuple[int, int, str]]:
    """Per purpose, (first seed, one past the last seed, the parameter that sets the count) this profile
    draws: the largest count over the stages that use the purpose."""
    h, c = cfg.hybrid, cfg.contact
    counts = {
        "evaluation": (cfg.evaluation.episodes, "evaluation.episodes"),
        "checkpoint": max((getattr(cfg, a).eval_episodes, f"{a}.eval_episodes") for a in ("ppo", "sac", "grpo")),
        "sweep": max((getattr(cfg, a).sweep_eval_episodes, f"{a}.sweep_eval_episodes") for a in ("ppo", "sac")),
        "probe": (cfg.grpo.penalty_probe_episodes, "grpo.penalty_probe_episodes"),
        "dataset": max((cfg.datasets.episodes, "datasets.episodes"), (cfg.datasets.grpo_episodes, "datasets.grpo_episodes")),
        "one_step": (cfg.validation.one_step_episodes, "validation.one_step_episodes"),
        "drift": (cfg.validation.drift_trials, "validation.drift_trials"),
        "imagination": (cfg.validation.imagination_trials, "validation.imagination_trials"),
        "hybrid": max((h.success_episodes, "hybrid.success_episodes"), (h.curve_episodes, "hybrid.curve_episodes"),
                      (cfg.engine.accuracy_episodes, "engine.accuracy_episodes"),
                      (cfg.fidelity.episodes, "fidelity.episodes")),
        "timing": (h.timing_runs + h.statistics_runs, "hybrid.timing_runs + hybrid.statistics_runs"),
        "frame_skip": max((h.frame_skip_episodes, "hybrid.frame_skip_episodes"),
                          (h.success_episodes, "hybrid.success_episodes (Table 2's frame skip)")),
        "engine": (cfg.engine.timing_runs + 1, "engine.timing_runs"),
        "contact_controller": (c.controller_episodes, "contact.controller_episodes"),
        "contact_dataset": (c.dataset_episodes + c.validation_episodes,
                            "contact.dataset_episodes + contact.validation_episodes"),
        "contact_benchmark": (c.episodes, "contact.episodes"),
        "contact_decision": (max(c.decision_episodes, c.decision_episodes_max), "contact.decision_episodes_max"),
        "contact_choice": (c.choice_episodes, "contact.choice_episodes"),
        "simulators_dataset": (cfg.simulators.dataset_episodes + cfg.simulators.validation_episodes,
                               "simulators.dataset_episodes + simulators.validation_episodes"),
        "simulators_benchmark": (max(cfg.simulators.episodes, cfg.simulators.faithful_episodes),
                                 "simulators.episodes"),
        "simulators_checkpoint": (cfg.simulators.sac_her_eval_episodes, "simulators.sac_her_eval_episodes"),
        "margin": (0, "python -m hr.report.bench margin --episodes"),  # no stage: the benchmark's fresh episodes
    }
    return {p: (episode_base(cfg, p), episode_base(cfg, p) + n, name) for p, (n, name) in counts.items()}


def check_disjoint(cfg: Profile) -> str | None:
    """Why this profile's seed ranges would overlap (a count of SPACING or more), else None."""
    ranges = sorted(extents(cfg).items(), key=lambda kv: kv[1][0])
    for (p, (lo, hi, name)), (q, (lo2, _, _)) in zip(ranges, ranges[1:]):
        if hi > lo2:
            return (f"{name}: {hi - lo} seeds from the {p} purpose would reach the {q} purpose's seeds "
                    f"(purposes are {SPACING:,} apart); at most {lo2 - lo}")
    return None
