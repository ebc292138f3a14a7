"""The world model: an MLP from (x, y, z, a_x, a_y, a_z) to (dx, dy, dz) (paper, Table 1, eqs. 8-11).

Inputs are normalized by the training set's mean and standard deviation (stored in the model as buffers,
so a saved model carries its normalization); outputs are deltas in metres, unnormalized. Trained with
MSE, Adam and minibatches; a held-out share of whole episodes gives the validation loss curve. Training is
deterministic for a seed (one torch thread, a seeded generator for initialization and shuffling).

``inputs="position_velocity"`` is this project's Markov variant: the observation's end-effector velocity
joins the inputs, since the arm's response to an action depends on how it is already moving.

A world model knows which controller's data it was trained on: pairing it with another controller, or
asking it about a state that is not an end-effector position, is a one-line error.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, Sequence

import numpy as np
import pandas as pd
import torch as th
from torch import nn

from . import guards
from .datasets import ACTION, DELTA, STATE, VELOCITY, check_transitions

FEATURES = STATE + ACTION  # the paper's inputs, eq. 8


class DeltaModel(Protocol):
    """What a world model must provide for hr's rollouts: the position delta for a state and an action,
    arrays (3,) or (B, 3) (``velocity`` only for a model that reads it). :class:`WorldModel` is one; any
    object with this method runs on the reference loops (:func:`hr.hybrid_rollout`), and any torch MLP
    or numpy callable runs on the fast ones through :class:`hr.CompiledWorldModel`."""

    def predict_delta(self, state: np.ndarray, action: np.ndarray,
                      velocity: np.ndarray | None = None) -> np.ndarray: ...
INPUTS = {"position": FEATURES, "position_velocity": STATE + VELOCITY + ACTION}


class WorldModel(nn.Module):
    def __init__(self, hidden: Sequence[int] = (256, 256), controller: str = "", inputs: str = "position"):
        super().__init__()
        if inputs not in INPUTS:
            raise ValueError(f"inputs: unknown {inputs!r}; allowed: {', '.join(INPUTS)}")
        in_dim, out_dim = len(INPUTS[inputs]), 3
        layers: list[nn.Module] = []
        width = in_dim
        for h in hidden:
            layers += [nn.Linear(width, int(h)), nn.ReLU()]
            width = int(h)
        layers.append(nn.Linear(width, out_dim))
        self.net = nn.Sequential(*layers)
        self.hidden = tuple(int(h) for h in hidden)
        self.controller = controller
        self.inputs = inputs
        self.register_buffer("input_mean", th.zeros(in_dim))
        self.register_buffer("input_std", th.ones(in_dim))

    def forward(self, inputs: th.Tensor) -> th.Tensor:
        return self.net((inputs - self.input_mean) / self.input_std)

    @th.inference_mode()
    def predict_delta(self, state: np.ndarray, action: np.ndarray, velocity: np.ndarray | None = None) -> np.ndarray:
        """Eq. 10 for one or many (state, action) pairs: arrays (3,) or (n, 3); the Markov variant also
        needs the end-effector velocity."""
        state = np.asarray(state, dtype=np.float32)
        action = np.asarray(action, dtype=np.float32)
        if state.shape[-1:] != (3,) or action.shape != state.shape:
            raise ValueError(f"state, action: need matching (..., 3) arrays (end-effector xyz and action), "
                             f"got {state.shape} and {action.shape}")
        parts = [state, action]
        if self.inputs == "position_velocity":
            if velocity is None or np.shape(velocity) != state.shape:
                raise ValueError(f"velocity: this world model needs the end-effector velocity, shape {state.shape}")
            parts = [state, np.asarray(velocity, dtype=np.float32), action]
        return self(th.from_numpy(np.concatenate(parts, axis=-1))).numpy()

    def check_controller(self, controller: str) -> None:
        if self.controller and controller != self.controller:
            raise ValueError(f"world model: trained on {self.controller} data, cannot be paired with {controller}")


def split_episodes(df: pd.DataFrame, validation_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (train, validation) holding out whole episodes."""
    episodes = np.unique(df["episode"].to_numpy())
    rng = np.random.default_rng(seed)
    n_val = max(1, int(round(validation_fraction * len(episodes)))) if len(episodes) > 1 else 0
    held = rng.permutation(episodes)[:n_val]
    val = df["episode"].isin(held).to_numpy()
    return ~val, val


def bootstrap_episodes(df: pd.DataFrame, seed: int) -> pd.DataFrame:
    """A bootstrap resample of whole episodes (drawn with replacement, renumbered), for ensemble members."""
    episodes = np.unique(df["episode"].to_numpy())
    drawn = np.random.default_rng(seed).choice(episodes, size=len(episodes), replace=True)
    groups = {e: g for e, g in df.groupby("episode")}
    return pd.concat([groups[e].assign(episode=i) for i, e in enumerate(drawn)], ignore_index=True)


def fit(df: pd.DataFrame, hidden: Sequence[int] = (256, 256), epochs: int = 50, batch_size: int = 256,
        learning_rate: float = 1e-3, validation_fraction: float = 0.1, seed: int = 0, controller: str = "",
        inputs: str = "position") -> tuple[WorldModel, pd.DataFrame]:
    """Train a world model on transitions; returns it and the per-epoch train / validation MSE. The defaults
    are the paper's (two hidden layers of 256, 50 epochs, batch 256, Adam at 1e-3) and the report's 10% of
    episodes held out for the validation loss.

    A training loss that turns NaN or infinite (a learning rate far too large) stops training with a
    one-line :class:`hr.guards.NonFiniteError` naming the epoch: no NaN model is ever returned."""
    if inputs not in INPUTS:
        raise ValueError(f"inputs: unknown {inputs!r}; allowed: {', '.join(INPUTS)}")
    epochs = guards.positive_int("epochs", epochs)
    batch_size = guards.positive_int("batch_size", batch_size)
    learning_rate = guards.finite_float("learning_rate", learning_rate, low=0.0, low_open=True)
    validation_fraction = guards.finite_float("validation_fraction", validation_fraction, low=0.0, high=1.0,
                                              high_open=True)
    seed = guards.positive_int("seed", seed, minimum=0)
    if isinstance(hidden, (int, str)) or not len(hidden):
        raise ValueError(f"hidden: need a non-empty list of layer widths, got {hidden!r}")
    for h in hidden:
        guards.positive_int("hidden entry", h)
    check_transitions(df, INPUTS[inputs] + DELTA)
    th.set_num_threads(1)
    gen = th.Generator().manual_seed(seed)
    th.manual_seed(seed)
    train_mask, val_mask = split_episodes(df, validation_fraction, seed)
    x = th.tensor(df[INPUTS[inputs]].to_numpy(np.float32))
    y = th.tensor(df[DELTA].to_numpy(np.float32))
    train_mask, val_mask = th.from_numpy(train_mask.copy()), th.from_numpy(val_mask.copy())
    xt, yt = x[train_mask], y[train_mask]
    xv, yv = x[val_mask], y[val_mask]
    if len(xt) < 2:
        raise ValueError(f"validation_fraction: {validation_fraction} leaves {len(xt)} training transition(s) "
                         f"of {len(x)}; lower it or give more episodes")
    model = WorldModel(hidden, controller=controller, inputs=inputs)
    model.input_mean.copy_(xt.mean(0))
    model.input_std.copy_(xt.std(0).clamp_min(1e-6))
    opt = th.optim.Adam(model.parameters(), lr=learning_rate)
    loss_fn = nn.MSELoss()
    history = []
    for epoch in range(1, epochs + 1):
        model.train()
        perm = th.randperm(len(xt), generator=gen)
        total = 0.0
        for start in range(0, len(xt), batch_size):
            idx = perm[start:start + batch_size]
            opt.zero_grad()
            loss = loss_fn(model(xt[idx]), yt[idx])
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        model.eval()
        with th.inference_mode():
            val_loss = float(loss_fn(model(xv), yv)) if len(xv) else float("nan")
        guards.check_finite(f"world_model.fit: the training loss at epoch {epoch} (learning_rate = "
                            f"{learning_rate:g})", total, then="training stops, nothing is saved")
        history.append({"epoch": epoch, "train_mse": total / len(xt), "validation_mse": val_loss})
    return model, pd.DataFrame(history)


def save(model: WorldModel, path: Path) -> None:
    th.save({"state_dict": model.state_dict(), "hidden": list(model.hidden), "controller": model.controller,
             "inputs": model.inputs}, path)


def load(path: Path, controller: str | None = None) -> WorldModel:
    """Load a saved world model; with ``controller``, refuse one trained on another controller's data."""
    try:
        blob = th.load(path, map_location="cpu", weights_only=True)
        model = WorldModel(blob["hidden"], controller=blob["controller"], inputs=blob.get("inputs", "position"))
        model.load_state_dict(blob["state_dict"])
    except Exception as e:  # wrong file, wrong shapes
        raise ValueError(f"world model file {path}: cannot be loaded ({type(e).__name__}: {str(e).splitlines()[0]})") from None
    bad = [name for name, t in model.state_dict().items() if t.is_floating_point() and not t.isfinite().all()]
    if bad:
        raise ValueError(f"world model file {path}: {len(bad)} tensor(s) hold NaN or infinite values "
                         f"(first: {bad[0]}); refused")
    model.eval()
    if controller is not None:
        model.check_controller(controller)
    return model
