"""Refusing non-finite numbers in rollouts, and the argument checks every public function shares.

A NaN action or world-model output makes every distance NaN, and PandaReach's sparse reward of a NaN
distance is 0.0, the best possible: a silent NaN would score as success. Every rollout therefore stops
with a one-line :class:`NonFiniteError` naming the step and the quantity. A simulator that was handed or
produced a non-finite state is marked poisoned (PyBullet keeps NaN even after ``reset(seed)``) and
refuses to be used again (:class:`hr.envs.FiniteSteps`).

Where the checks run: the reference loops (:mod:`hr.rollout`) and every environment made by
:func:`hr.envs.make_env` check each step; the batched loops of :mod:`hr.engine` and :mod:`hr.sync`
check the actions before each simulator step (so no NaN ever reaches PyBullet) and the whole record at
the end, naming the first step where a non-finite value appeared (a check per imagined step would cost
the compiled path about 10 % at B = 1).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

POISONED = "_hr_poisoned"  # attribute on env.unwrapped: why the simulator may not be used again


class NonFiniteError(ValueError):
    """A NaN or infinite value where a number is needed (the message is one line)."""


def _where(step: int | None) -> str:
    return "" if step is None else f"step {step}: "


def check_finite(quantity: str, value: Any, step: int | None = None, then: str = "the rollout stops here") -> None:
    """Raise :class:`NonFiniteError` if ``value`` (a number or an array) holds a NaN or an infinity."""
    a = np.asarray(value, dtype=np.float64) if not isinstance(value, np.ndarray) else value
    if a.dtype.kind in "fc" and not np.isfinite(a).all():
        bad = a[~np.isfinite(a)].ravel()[0]
        raise NonFiniteError(f"{_where(step)}{quantity} is not finite ({bad}); {then}")


def first_non_finite(steps: np.ndarray) -> int | None:
    """The first index along axis -2 (steps of a (..., T, d) record) holding a non-finite value, or None."""
    bad = ~np.isfinite(steps)
    if not bad.any():
        return None
    per_step = bad.reshape(-1, *bad.shape[-2:]).any(axis=(0, 2))
    return int(np.flatnonzero(per_step)[0])


def check_record(actions: np.ndarray, observed: np.ndarray) -> None:
    """After a batched rollout: actions (..., T, 3), observed states (..., T + 1, 3); names the first step."""
    t_act, t_obs = first_non_finite(actions), first_non_finite(observed[..., 1:, :])
    if t_act is None and t_obs is None:
        return
    if t_obs is not None and (t_act is None or t_obs < t_act):
        raise NonFiniteError(f"step {t_obs}: the observed state (world-model prediction) is not finite; "
                             "the rollout's results are discarded")
    raise NonFiniteError(f"step {t_act}: action is not finite; the rollout's results are discarded")


def poison(env, why: str) -> None:
    """Mark a simulator unusable (its PyBullet state is no longer finite)."""
    setattr(env.unwrapped, POISONED, why)


def check_usable(env) -> None:
    why = getattr(env.unwrapped, POISONED, None)
    if why:
        raise NonFiniteError(f"environment: its simulator state became non-finite ({why}); it cannot be reset "
                             "back to a valid state: make a new one with hr.envs.make_env")


# --- argument checks shared by the public functions ------------------------------------------------------


def positive_int(name: str, value: Any, minimum: int = 1) -> int:
    """An integer >= ``minimum``, else a one-line ValueError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}: must be an integer >= {minimum}, got {value!r}")
    return int(value)


def finite_float(name: str, value: Any, low: float | None = None, high: float | None = None,
                 low_open: bool = False, high_open: bool = False) -> float:
    """A finite real number within the given bounds, else a one-line ValueError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(value)):
        raise ValueError(f"{name}: must be a finite number, got {value!r}")
    v = float(value)
    lo_bad = low is not None and (v <= low if low_open else v < low)
    hi_bad = high is not None and (v >= high if high_open else v > high)
    if lo_bad or hi_bad:
        lo = "" if low is None else ("(" if low_open else "[") + f"{low:g}"
        hi = "" if high is None else f"{high:g}" + (")" if high_open else "]")
        rng = f"in {lo}, {hi}" if low is not None and high is not None else (f">{'' if low_open else '='} {low:g}"
                                                                           if low is not None else
                                                                           f"<{'' if high_open else '='} {high:g}")
        raise ValueError(f"{name}: must be {rng}, got {value!r}")
    return v
