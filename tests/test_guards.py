"""hr.guards: each check's verdict and its one-line message, word for word (the messages are the interface a
user reads), and where a record's first non-finite step is."""

import numpy as np
import pytest

from hr import guards
from hr.guards import NonFiniteError


def test_check_finite_names_the_step_the_quantity_the_value_and_what_happens():
    guards.check_finite("action", np.array([1.0, 2.0]))  # finite: nothing
    guards.check_finite("count", np.array([1, 2]))  # integers cannot be non-finite
    guards.check_finite("x", 3.0, step=4)
    with pytest.raises(NonFiniteError, match=r"^step 7: action is not finite \(nan\); the rollout stops here$"):
        guards.check_finite("action", np.array([0.0, np.nan, np.inf]), step=7)
    with pytest.raises(NonFiniteError, match=r"^world model is not finite \(inf\); training stops$"):
        guards.check_finite("world model", [1.0, np.inf], then="training stops")
    with pytest.raises(NonFiniteError, match=r"^step 0: x is not finite \(-inf\)"):
        guards.check_finite("x", -np.inf, step=0)  # step 0 is a step, not "no step"
    with pytest.raises(NonFiniteError, match=r"^z is not finite \(\(nan\+1j\)\)"):
        guards.check_finite("z", np.array([complex(np.nan, 1.0)]))
    with pytest.raises(NonFiniteError, match=r"^goal is not finite \(nan\)"):  # a missing value is read as NaN, not skipped
        guards.check_finite("goal", [0.1, None, 0.3])


def test_first_non_finite_is_the_first_step_along_the_second_to_last_axis():
    record = np.zeros((2, 5, 3))  # (B, T, d)
    assert guards.first_non_finite(record) is None
    record[1, 3, 2] = np.nan
    record[0, 4, 0] = np.inf
    assert guards.first_non_finite(record) == 3
    record[0, 1, 1] = -np.inf
    assert guards.first_non_finite(record) == 1
    assert guards.first_non_finite(np.array([[0.0, 0.0], [np.nan, 0.0]])) == 1  # (T, d), no batch axis
    assert guards.first_non_finite(np.array([[np.nan, 0.0], [0.0, 0.0]])) == 0


def test_check_record_names_whichever_came_first_the_action_or_the_observed_state():
    actions, observed = np.zeros((2, 4, 3)), np.zeros((2, 5, 3))
    guards.check_record(actions, observed)
    observed[0, 0] = np.nan  # the reset row is not the rollout's: never blamed
    guards.check_record(actions, observed)
    observed[1, 3] = np.nan  # observed row 3 is the state after step 2
    with pytest.raises(NonFiniteError, match=r"^step 2: the observed state \(world-model prediction\) is not finite; "
                                             r"the rollout's results are discarded$"):
        guards.check_record(actions, observed)
    actions[0, 2] = np.nan  # the same step: the action is blamed (it came first within the step)
    with pytest.raises(NonFiniteError, match=r"^step 2: action is not finite; the rollout's results are discarded$"):
        guards.check_record(actions, observed)
    actions[0, 2], actions[1, 3] = 0.0, np.inf  # an action after the state went bad: the state is blamed
    with pytest.raises(NonFiniteError, match=r"^step 2: the observed state"):
        guards.check_record(actions, observed)
    observed[1, 3] = 0.0
    with pytest.raises(NonFiniteError, match=r"^step 3: action is not finite"):
        guards.check_record(actions, observed)


def test_a_poisoned_environment_is_refused_with_its_reason():
    class Env:
        pass

    env = Env()
    env.unwrapped = Env()
    guards.check_usable(env)
    guards.poison(env, "step 3: the observation is not finite")
    assert getattr(env.unwrapped, guards.POISONED) == "step 3: the observation is not finite"
    with pytest.raises(NonFiniteError, match=r"^environment: its simulator state became non-finite \(step 3: the "
                                             r"observation is not finite\); it cannot be reset back to a valid state: "
                                             r"make a new one with hr.envs.make_env$"):
        guards.check_usable(env)
    guards.poison(env, "")  # no reason: not poisoned
    guards.check_usable(env)


@pytest.mark.parametrize("value, minimum, ok", [(1, 1, True), (0, 1, False), (0, 0, True), (-1, 0, False),
                                                (np.int64(5), 1, True), (5, 6, False), (True, 1, False),
                                                (2.0, 1, False), ("3", 1, False), (None, 1, False)])
def test_positive_int(value, minimum, ok):
    if ok:
        out = guards.positive_int("n", value, minimum=minimum)
        assert out == value and type(out) is int
    else:
        with pytest.raises(ValueError, match=rf"^n: must be an integer >= {minimum}, got {value!r}$"):
            guards.positive_int("n", value, minimum=minimum)


def test_positive_int_defaults_to_one():
    with pytest.raises(ValueError, match=r"^steps: must be an integer >= 1, got 0$"):
        guards.positive_int("steps", 0)


@pytest.mark.parametrize("kwargs, value, message", [
    ({}, float("nan"), "must be a finite number"),
    ({}, float("inf"), "must be a finite number"),
    ({}, True, "must be a finite number"),
    ({}, "1.0", "must be a finite number"),
    ({}, None, "must be a finite number"),
    ({"low": 0.0}, -0.5, "must be >= 0"),
    ({"low": 0.0, "low_open": True}, 0.0, "must be > 0"),
    ({"high": 1.0}, 1.5, "must be <= 1"),
    ({"high": 1.0, "high_open": True}, 1.0, "must be < 1"),
    ({"low": 0.0, "high": 1.0}, 2.0, "must be in [0, 1]"),
    ({"low": 0.0, "high": 1.0}, -1.0, "must be in [0, 1]"),
    ({"low": 0.0, "high": 1.0, "low_open": True}, 0.0, "must be in (0, 1]"),
    ({"low": 0.0, "high": 1.0, "high_open": True}, 1.0, "must be in [0, 1)"),
    ({"low": 0.5, "high": 2.5, "low_open": True, "high_open": True}, 2.5, "must be in (0.5, 2.5)"),
])
def test_finite_float_refuses_with_the_bounds_written_as_allowed(kwargs, value, message):
    with pytest.raises(ValueError) as info:
        guards.finite_float("rate", value, **kwargs)
    assert str(info.value) == f"rate: {message}, got {value!r}"


@pytest.mark.parametrize("kwargs, value", [({}, 3), ({}, -2.5), ({}, np.float32(0.25)), ({}, np.int64(4)),
                                           ({"low": 0.0}, 0.0), ({"high": 1.0}, 1.0), ({"low": 0.0, "high": 1.0}, 0.5),
                                           ({"low": 0.0, "low_open": True}, 1e-12),
                                           ({"high": 1.0, "high_open": True}, 0.999)])
def test_finite_float_returns_the_value_as_a_float_at_and_inside_its_bounds(kwargs, value):
    out = guards.finite_float("rate", value, **kwargs)
    assert out == float(value) and type(out) is float
