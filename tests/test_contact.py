"""Contact (hr.push, hr.contact, report section 9): the scripted controller, the three model families,
and the hybrid loop on PandaPush."""

import numpy as np
import pytest

from hr import contact
from hr.push import make_push_env, scripted_push


def test_the_scripted_push_controller_solves_fresh_episodes():
    successes = []
    for seed in range(7000, 7020):  # seeds no other test or profile uses
        env = make_push_env(50)
        obs, _ = env.reset(seed=seed)
        done, info = False, {}
        while not done:
            obs, _, terminated, truncated, info = env.step(scripted_push(obs))
            done = terminated or truncated
        successes.append(info["is_success"])
        env.close()
    assert np.mean(successes) >= 0.9, successes


def test_n1_is_the_plain_simulator_on_push():
    t = contact.task("push")
    rec = contact.rollout(t, None, "mlp", 1, 30, [7100, 7101])
    for b, seed in enumerate((7100, 7101)):
        env = make_push_env(30)
        obs, _ = env.reset(seed=seed)
        for s in range(30):
            obs, *_ = env.step(scripted_push(obs))
            np.testing.assert_array_equal(rec.simulator[b, s + 1], obs["observation"][[0, 1, 2, 6, 7, 8]])
    np.testing.assert_array_equal(rec.observed, rec.simulator)
    assert rec.real.all()


@pytest.fixture(scope="module")
def push_data():
    return contact.collect(contact.task("push"), 4, 12, 0, 0.3)


@pytest.mark.parametrize("family", contact.FAMILIES)
def test_every_family_has_the_states_shape_and_compiles_exactly(push_data, family):
    model = contact.fit(family, push_data, 16, 2, 64, 1e-3, 0)
    x = contact.inputs(family, push_data)
    width = {"mlp": 9, "markov": 15, "gru": 9}[family]
    assert x.shape == ((4 * 12, contact.HISTORY, width) if family == "gru" else (4 * 12, width))
    torch_out, numpy_out = contact.TorchStep(model)(x[:8]), contact.CompiledContactModel(model)(x[:8])
    assert torch_out.shape == numpy_out.shape == (8, 6)  # arm and cube deltas
    np.testing.assert_allclose(numpy_out, torch_out, rtol=1e-4, atol=1e-7)
    rec = contact.rollout(contact.task("push"), contact.CompiledContactModel(model), family, 4, 12, [7200, 7201],
                          mode="teleport")
    assert rec.real[:, ::4].all() and not rec.real[:, 1::4].any()
    assert len(rec.summaries(contact.task("push"))) == 2


def test_the_gru_window_repeats_the_first_state_before_the_start():
    pos = np.arange(2 * 4 * 3, dtype=float).reshape(2, 4, 3)
    act = np.ones((2, 3, 3))
    w = contact.windows(pos, act, k=3)
    assert w.shape == (2, 3, 3, 6)
    np.testing.assert_array_equal(w[0, 0, 0, :3], pos[0, 0])  # padding: the first position, zero action
    np.testing.assert_array_equal(w[0, 0, 0, 3:], 0.0)
    np.testing.assert_array_equal(w[1, 2, :, :3], pos[1, :3])  # the last window: steps 0, 1, 2
    np.testing.assert_array_equal(w[1, 2, -1, 3:], 1.0)


def test_bad_contact_input_is_refused_on_one_line(push_data):
    with pytest.raises(ValueError, match="task: unknown 'slide'; allowed: reach, push"):
        contact.task("slide")
    with pytest.raises(ValueError, match="family: unknown 'lstm'"):
        contact.inputs("lstm", push_data)
    with pytest.raises(ValueError, match="mode: unknown sync mode 'ik'"):
        contact.rollout(contact.task("reach"), None, "mlp", 1, 5, [0], mode="ik")
    with pytest.raises(ValueError, match="step: a world model is needed for N > 1"):
        contact.rollout(contact.task("reach"), None, "mlp", 5, 5, [0])
