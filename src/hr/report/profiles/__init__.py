"""Profiles: one typed source of truth for every stage's parameters.

The package reads in three parts: :mod:`~hr.report.profiles.schema` (the parameters, their defaults and
constraints), :mod:`~hr.report.profiles.changes` (how each profile differs from the paper's protocol, with its
reason) and :mod:`~hr.report.profiles.coercion` (command-line text into typed values); this module loads a
profile from them and checks the constraints that tie parameters together.

Three profiles share one schema:

- ``paper``: the paper's protocol to the letter (sweep budgets 200k, final PPO/SAC 500k, GRPO 100k,
  300 evaluation episodes, the full 3x3x3 grids).
- ``quick`` (the default): the same protocol with budgets sized so that PPO and SAC still reach 100%
  success, and sub-grids for the sweeps, so that the whole report runs on a 2-core machine.
- ``smoke``: minutes end to end, for the tests only; its numbers mean nothing.

A parameter is named ``section.field`` (``ppo.final_timesteps``). ``python run_all.py --show-profile
NAME`` prints them all; ``-p name=value`` (or a notebook's ``overrides`` parameter) changes one. Every
value is checked here, before any work starts, and a bad one raises :class:`ProfileError` whose message
is one line naming the parameter and what is allowed.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, Mapping

from .changes import CHANGES
from .coercion import coerce, parse_assignment
from .schema import (
    CONTROLLERS,
    DEFAULT_PROFILE,
    EPISODE_SEED_MAX,
    INT_MAX,
    PAPER_SYNC_INTERVALS,
    PROFILE_NAMES,
    SEED_MAX,
    TRAIN_SEED_MAX,
    Profile,
    ProfileError,
    _format,
    _sections,
)

__all__ = ["CONTROLLERS", "DEFAULT_PROFILE", "EPISODE_SEED_MAX", "INT_MAX", "PAPER_SYNC_INTERVALS", "PROFILE_NAMES",
           "SEED_MAX", "TRAIN_SEED_MAX", "Profile", "ProfileError", "load", "parse_assignment", "resolve_name"]


# --- loading, overrides, validation -------------------------------------------------------------------


def resolve_name(profile: str | None) -> str:
    """The profile to use: the given name, else the default (quick)."""
    name = profile or DEFAULT_PROFILE
    if name not in PROFILE_NAMES:
        raise ProfileError(f"profile: unknown profile {name!r}; allowed: {', '.join(PROFILE_NAMES)}")
    return name


def load(profile: str | None = None, overrides: Mapping[str, Any] | None = None) -> Profile:
    """The named profile with ``overrides`` ({dotted name: value or string}) applied and validated."""
    name = resolve_name(profile)
    values = dict(CHANGES[name])
    for key, raw in (overrides or {}).items():
        values[key] = raw
    return _build(name, values)


def _build(name: str, values: Mapping[str, Any]) -> Profile:
    known = {}
    hints_by_section = {}
    for sec in _sections():
        hints_by_section[sec.name] = typing.get_type_hints(sec.type_)
        for f in dataclasses.fields(sec.type_):
            known[f"{sec.name}.{f.name}"] = (sec, f)
    per_section: dict[str, dict[str, Any]] = {}
    for key, raw in values.items():
        if key not in known:
            close = [k for k in known if k.split(".")[-1] == key.split(".")[-1]]
            hint = f"; did you mean {close[0]}?" if close else "; see run_all.py --show-profile"
            raise ProfileError(f"{key}: unknown parameter{hint}")
        sec, f = known[key]
        value = coerce(key, raw, hints_by_section[sec.name][f.name])
        check = f.metadata.get("check")
        err = check(value) if check else None
        if err:
            raise ProfileError(f"{key}: {err}, got {_format(value)}")
        per_section.setdefault(sec.name, {})[f.name] = value
    kwargs = {sec.name: sec.type_(**per_section.get(sec.name, {})) for sec in _sections()}
    profile = Profile(name=name, **kwargs)
    _check_consistency(profile)
    return profile


_BASELINE_GRIDS = (
    ("hybrid.sync_intervals", "the pure-simulator baseline"),
    ("hybrid.success_sync_intervals", "the pure-simulator baseline"),
    ("hybrid.frame_skips", "the plain rollout"),
    ("engine.sync_intervals", "the pure-simulator baseline"),
    ("engine.accuracy_intervals", "the pure-simulator baseline"),
    ("fidelity.sync_intervals", "the pure-simulator estimate"),
    ("hybrid_training.sync_intervals", "plain simulation, the baseline"),
    ("contact.sync_intervals", "the pure simulator"),
    ("simulators.sync_intervals", "the pure simulator"),
)


def _check_consistency(p: Profile) -> None:
    h = p.hybrid
    for name, why in _BASELINE_GRIDS:  # every grid whose N = 1 (or k = 1) is what the rest is compared with
        values = getattr(getattr(p, name.split(".")[0]), name.split(".")[1])
        if 1 not in values:
            raise ProfileError(f"{name}: must contain 1 ({why}), got {_format(values)}")
    if h.reference_horizon not in h.success_horizons:
        raise ProfileError(f"hybrid.reference_horizon: must be one of hybrid.success_horizons "
                           f"{_format(h.success_horizons)}, got {h.reference_horizon}")
    for name, n in (("hybrid.comparison_interval", h.comparison_interval),
                    ("hybrid.statistics_interval", h.statistics_interval)):
        if n not in h.success_sync_intervals:
            raise ProfileError(f"{name}: must be one of hybrid.success_sync_intervals "
                               f"{_format(h.success_sync_intervals)}, got {n}")
    if p.fidelity.ensemble_size < 2:
        raise ProfileError(f"fidelity.ensemble_size: must be >= 2 (disagreement needs two models), "
                           f"got {p.fidelity.ensemble_size}")
    if p.grpo.top_k > p.grpo.group_size:
        raise ProfileError(f"grpo.top_k: must be <= grpo.group_size ({p.grpo.group_size}), got {p.grpo.top_k}")
    e = p.engine
    largest = (p.evaluation.seed + 1_200_000 + max(p.hybrid.timing_runs, p.engine.timing_runs)) * e.batch_size
    if largest > SEED_MAX:
        raise ProfileError(f"engine.batch_size: {e.batch_size} rollouts per timing run with evaluation.seed = "
                           f"{p.evaluation.seed} derive seeds up to {largest}, above numpy's {SEED_MAX}")
    if "grpo" in p.run.controllers and p.grpo.n_steps < 2:
        raise ProfileError(f"grpo.n_steps: must be >= 2, got {p.grpo.n_steps}")
    for n_steps in (p.ppo.n_steps, *p.ppo.sweep_n_steps):
        if n_steps % p.ppo.n_envs:
            raise ProfileError(f"ppo.n_envs: must divide ppo.n_steps and every ppo.sweep_n_steps (the rollout is "
                               f"split over the environments), got {p.ppo.n_envs} for n_steps {n_steps}")
    from .. import seeds

    overlap = seeds.check_disjoint(p)
    if overlap:
        raise ProfileError(overlap)
    if p.contact.drift_horizon > p.contact.steps:
        raise ProfileError(f"contact.drift_horizon: must be <= contact.steps ({p.contact.steps}), "
                           f"got {p.contact.drift_horizon}")
    # an eval_freq above the budget is allowed: every final training is also evaluated at its end, which is
    # what selection and the gate read (e.g. -p ppo.final_timesteps=2048 to force PPO below the gate)
