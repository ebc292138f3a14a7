"""The world model: one family of networks from a state and an action to the change of the state's positions
(paper, Table 1, eqs. 8-11), its training and its transitions.

:class:`WorldModel` is every world model hr trains. What it reads is named by ``inputs``:

- ``"position"``: the paper's inputs, the positions and the action (eq. 8; PandaReach: (x, y, z, a_x, a_y, a_z));
- ``"position_velocity"``: this project's Markov variant, the positions, their velocities and the action
  (the arm's response to an action depends on how it is already moving);
- ``"window"``: a GRU over the last :data:`HISTORY` steps of positions and actions, no velocities (the
  paper's future-work proposal; section 9);
- ``"attention"``: a small transformer over the same window (one self-attention layer of one head, a
  feed-forward block, post-layer norms, a learned position embedding, the head on the last step's token;
  the paper's third future-work proposal; section 9).

``context`` extra values per step follow the positions (section 9: the gripper's position relative to the
cube, from which contact follows).

``width`` is how many positions the state has (3: PandaReach's end effector; 6: PandaPush's end effector and
cube); the model predicts one delta per position, in metres. Inputs are normalized by the training set's
mean and standard deviation, and with ``normalize_outputs`` (section 9: the cube's deltas are mostly zero,
normalizing weighs the arm and the cube alike) the outputs by the deltas' standard deviation; both are
buffers, so a saved model carries its normalization. The MLPs are Linear and ReLU layers of ``hidden``
widths; the GRU has one layer of ``hidden[0]`` and a linear head.

One fit loop (:func:`fit`): MSE on the (normalized) deltas, Adam, minibatches, deterministic for a seed (one
torch thread, a seeded generator for initialization and shuffling); a held-out share of whole episodes gives
the validation loss curve. Its data is a :class:`Transitions` (inputs, deltas, episode of each row), built from
a dataset's DataFrame (:meth:`Transitions.from_frame`) or by the caller (section 9's recorded episodes). The
fast loops run a model compiled to numpy, :class:`hr.engine.CompiledWorldModel`.

A world model knows which controller's data it was trained on: pairing it with another controller, or
asking it about a state that is not an end-effector position, is a one-line error.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, Sequence

import numpy as np
import pandas as pd
import torch as th
from torch import nn

from . import guards
from .datasets import DELTA, FEATURES, HISTORY, INPUTS, check_transitions  # noqa: F401 (FEATURES: a public name here too)

MODEL_INPUTS = (*INPUTS, "window", "attention")  # what a world model can read
WINDOWS = ("window", "attention")  # inputs read as windows of HISTORY steps


class DeltaModel(Protocol):
    """What a world model must provide for hr's rollouts: the position delta for a state and an action,
    arrays (3,) or (B, 3) (``velocity`` only for a model that reads it). :class:`WorldModel` is one; any
    object with this method runs on the reference loops (:func:`hr.hybrid_rollout`), and any torch MLP
    or numpy callable runs on the fast ones through :class:`hr.CompiledWorldModel`."""

    def predict_delta(self, state: np.ndarray, action: np.ndarray,
                      velocity: np.ndarray | None = None) -> np.ndarray: ...


def check_inputs(inputs: str, allowed: Sequence[str] = MODEL_INPUTS) -> str:
    if inputs not in allowed:
        raise ValueError(f"inputs: unknown {inputs!r}; allowed: {', '.join(allowed)}")
    return inputs


def features(inputs: str, width: int = 3, context: int = 0, actions: int = 3) -> int:
    """How many values a model of these inputs reads per step: positions, (velocities,) ``context`` extra
    values, the ``actions`` action values."""
    base = {"position": width, "position_velocity": 2 * width, "window": width, "attention": width}
    return base[check_inputs(inputs)] + int(context) + int(actions)


class WindowTransformer(nn.Module):
    """One transformer encoder layer over a window (B, k, features) -> (B, out): a linear embedding plus a
    learned position embedding, single-head self-attention over the whole window, a residual and layer
    norm, a ReLU feed-forward block of twice the width, a residual and layer norm; the head reads the last
    step. Written out (not ``nn.TransformerEncoderLayer``, whose fast path reorders the arithmetic) so that
    :class:`hr.engine.NumpyTransformer` computes it the same way."""

    def __init__(self, in_dim: int, width: int, out_dim: int, k: int):
        super().__init__()
        self.embed = nn.Linear(in_dim, width)
        self.position = nn.Parameter(th.zeros(k, width))
        self.q, self.k, self.v, self.o = (nn.Linear(width, width) for _ in range(4))
        self.norm1, self.norm2 = nn.LayerNorm(width), nn.LayerNorm(width)
        self.ff1, self.ff2 = nn.Linear(width, 2 * width), nn.Linear(2 * width, width)
        self.head = nn.Linear(width, out_dim)
        nn.init.normal_(self.position, std=0.02)

    def forward(self, x: th.Tensor) -> th.Tensor:
        h = self.embed(x) + self.position
        q, k, v = self.q(h), self.k(h), self.v(h)
        w = th.softmax(q @ k.transpose(1, 2) / float(np.sqrt(h.shape[-1])), dim=-1)
        h = self.norm1(h + self.o(w @ v))
        h = self.norm2(h + self.ff2(th.relu(self.ff1(h))))
        return self.head(h[:, -1])


class WorldModel(nn.Module):
    def __init__(self, hidden: Sequence[int] = (256, 256), controller: str = "", inputs: str = "position",
                 width: int = 3, context: int = 0, actions: int = 3):
        super().__init__()
        in_dim, out_dim = features(inputs, width, context, actions), int(width)  # features() refuses unknown inputs
        self.hidden = tuple(int(h) for h in hidden)
        if inputs in WINDOWS and len(self.hidden) != 1:
            raise ValueError(f"hidden: a window model has one layer (GRU or transformer); give one width, got {self.hidden}")
        if inputs == "window":
            self.gru = nn.GRU(in_dim, self.hidden[0], batch_first=True)
            self.head = nn.Linear(self.hidden[0], out_dim)
        elif inputs == "attention":
            self.transformer = WindowTransformer(in_dim, self.hidden[0], out_dim, HISTORY)
        else:
            layers: list[nn.Module] = []
            w = in_dim
            for h in self.hidden:
                layers += [nn.Linear(w, h), nn.ReLU()]
                w = h
            layers.append(nn.Linear(w, out_dim))
            self.net = nn.Sequential(*layers)
        self.controller, self.inputs, self.width, self.context = controller, inputs, int(width), int(context)
        self.actions = int(actions)
        self.register_buffer("input_mean", th.zeros(in_dim))
        self.register_buffer("input_std", th.ones(in_dim))
        self.register_buffer("output_std", th.ones(out_dim))

    def forward(self, inputs: th.Tensor) -> th.Tensor:
        """The normalized deltas (times ``output_std``: metres, :meth:`predict`)."""
        x = (inputs - self.input_mean) / self.input_std
        if self.inputs == "window":
            out, _ = self.gru(x)
            return self.head(out[:, -1])
        if self.inputs == "attention":
            return self.transformer(x)
        return self.net(x)

    @th.inference_mode()
    def predict(self, x: np.ndarray) -> np.ndarray:
        """Deltas in metres, float32 (B, width), for a batch of inputs laid out as :attr:`inputs` names them:
        (B, features) rows [positions, (velocities,) action], or (B, HISTORY, width + 3) windows."""
        x = np.asarray(x, np.float32)
        return (self(th.as_tensor(x if x.flags.writeable else x.copy())) * self.output_std).numpy()

    def predict_delta(self, state: np.ndarray, action: np.ndarray, velocity: np.ndarray | None = None) -> np.ndarray:
        """Eq. 10 for one or many (state, action) pairs: arrays (width,) or (n, width) and (..., actions); the Markov
        variant also needs the velocity."""
        state = np.asarray(state, dtype=np.float32)
        action = np.asarray(action, dtype=np.float32)
        if self.inputs in WINDOWS or self.context:
            raise ValueError("predict_delta: a window or context model needs its history or context; call predict on "
                             "its inputs")
        if state.shape[-1:] != (self.width,) or action.shape != state.shape[:-1] + (self.actions,):
            raise ValueError(f"state, action: need matching (..., {self.width}) arrays (positions) and (..., "
                             f"{self.actions}) (action), got {state.shape} and {action.shape}")
        parts = [state, action]
        if self.inputs == "position_velocity":
            if velocity is None or np.shape(velocity) != state.shape:
                raise ValueError(f"velocity: this world model needs the end-effector velocity, shape {state.shape}")
            parts = [state, np.asarray(velocity, dtype=np.float32), action]
        return self.predict(np.concatenate(parts, axis=-1))

    def check_controller(self, controller: str) -> None:
        if self.controller and controller != self.controller:
            raise ValueError(f"world model: trained on {self.controller} data, cannot be paired with {controller}")


@dataclass(frozen=True)
class Transitions:
    """What a world model is fit on: ``inputs`` (n, features) or (n, HISTORY, features) and ``deltas``
    (n, width), float32, the ``episode`` of every row (the validation split holds out whole episodes), and how
    many of a row's features are the action (``actions``: 3, the end effector's; PandaReachJoints' 7)."""

    inputs: np.ndarray
    deltas: np.ndarray
    episode: np.ndarray
    actions: int = 3

    def __post_init__(self):
        n = len(self.inputs)
        if len(self.deltas) != n or len(self.episode) != n:
            raise ValueError(f"transitions: {n} inputs, {len(self.deltas)} deltas and {len(self.episode)} "
                             "episode numbers; need one of each per row")

    @classmethod
    def from_frame(cls, df: pd.DataFrame, inputs: str = "position", task=None) -> "Transitions":
        """A dataset's transitions (rows of :mod:`hr.datasets`), its columns checked for ``inputs``; ``task``: the
        :class:`hr.tasks.Task` it was collected on (None: PandaReach), whose columns it has (:func:`hr.datasets.columns`)."""
        from .datasets import columns

        check_inputs(inputs, tuple(INPUTS))
        cols = columns(task)
        check_transitions(df, cols.inputs[inputs] + cols.delta)
        return cls(df[cols.inputs[inputs]].to_numpy(np.float32), df[cols.delta].to_numpy(np.float32),
                   df["episode"].to_numpy(), len(cols.action))


def split_episodes(df: pd.DataFrame | np.ndarray, validation_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (train, validation) holding out whole episodes (``df``: a dataset, or its episode column)."""
    episode = df["episode"].to_numpy() if isinstance(df, pd.DataFrame) else np.asarray(df)
    episodes = np.unique(episode)
    rng = np.random.default_rng(seed)
    n_val = max(1, int(round(validation_fraction * len(episodes)))) if len(episodes) > 1 else 0
    held = rng.permutation(episodes)[:n_val]
    val = np.isin(episode, held)
    return ~val, val


def bootstrap_episodes(df: pd.DataFrame, seed: int) -> pd.DataFrame:
    """A bootstrap resample of whole episodes (drawn with replacement, renumbered), for ensemble members."""
    episodes = np.unique(df["episode"].to_numpy())
    drawn = np.random.default_rng(seed).choice(episodes, size=len(episodes), replace=True)
    groups = {e: g for e, g in df.groupby("episode")}
    return pd.concat([groups[e].assign(episode=i) for i, e in enumerate(drawn)], ignore_index=True)


def fit(data: pd.DataFrame | Transitions, hidden: Sequence[int] = (256, 256), epochs: int = 50, batch_size: int = 256,
        learning_rate: float = 1e-3, validation_fraction: float | None = 0.1, seed: int = 0, controller: str = "",
        inputs: str = "position", normalize_outputs: bool = False, context: int = 0,
        task=None) -> tuple[WorldModel, pd.DataFrame]:
    """Train a world model on transitions (a dataset's DataFrame or :class:`Transitions`); returns it and the
    per-epoch train / validation MSE. The defaults are the paper's (two hidden layers of 256, 50 epochs,
    batch 256, Adam at 1e-3) and the report's 10% of episodes held out for the validation loss
    (``validation_fraction=None``: none held out, every transition trains, no validation curve). The model's
    width is the deltas' (3: PandaReach's end effector); ``normalize_outputs``: train on the deltas divided
    by their standard deviation (the model multiplies it back); ``context``: extra input values per step
    after the positions (:class:`WorldModel`); ``task``: the :class:`hr.tasks.Task` a DataFrame was collected on
    (its columns and action width; None: PandaReach's).

    A training loss that turns NaN or infinite (a learning rate far too large) stops training with a
    one-line :class:`hr.guards.NonFiniteError` naming the epoch: no NaN model is ever returned."""
    check_inputs(inputs)
    epochs = guards.positive_int("epochs", epochs)
    batch_size = guards.positive_int("batch_size", batch_size)
    learning_rate = guards.finite_float("learning_rate", learning_rate, low=0.0, low_open=True)
    if validation_fraction is not None:
        validation_fraction = guards.finite_float("validation_fraction", validation_fraction, low=0.0, high=1.0,
                                                  high_open=True)
    seed = guards.positive_int("seed", seed, minimum=0)
    if isinstance(hidden, (int, str)) or not len(hidden):
        raise ValueError(f"hidden: need a non-empty list of layer widths, got {hidden!r}")
    for h in hidden:
        guards.positive_int("hidden entry", h)
    if isinstance(data, pd.DataFrame):
        data = Transitions.from_frame(data, inputs, task)
    width, actions = data.deltas.shape[-1], data.actions
    context = guards.positive_int("context", context, minimum=0)
    per_step = features(inputs, width, context, actions)
    shape = (HISTORY, per_step) if inputs in WINDOWS else (per_step,)
    if data.inputs.shape[1:] != shape:
        raise ValueError(f"transitions: inputs of shape {data.inputs.shape[1:]} per row, but a {inputs!r} model of "
                         f"width {width} reads {shape}")
    th.set_num_threads(1)
    gen = th.Generator().manual_seed(seed)
    th.manual_seed(seed)
    x, y = th.tensor(np.asarray(data.inputs, np.float32)), th.tensor(np.asarray(data.deltas, np.float32))
    if validation_fraction is None:
        xt, yt, xv, yv = x, y, x[:0], y[:0]
    else:
        train_mask, val_mask = (th.from_numpy(m.copy()) for m in split_episodes(data.episode, validation_fraction, seed))
        xt, yt, xv, yv = x[train_mask], y[train_mask], x[val_mask], y[val_mask]
    if len(xt) < 2:
        raise ValueError(f"validation_fraction: {validation_fraction} leaves {len(xt)} training transition(s) "
                         f"of {len(x)}; lower it or give more episodes")
    model = WorldModel(hidden, controller=controller, inputs=inputs, width=width, context=context, actions=actions)
    flat = xt.reshape(-1, xt.shape[-1])  # a window's every step counts
    model.input_mean.copy_(flat.mean(0))
    model.input_std.copy_(flat.std(0).clamp_min(1e-6))
    if normalize_outputs:
        model.output_std.copy_(yt.std(0).clamp_min(1e-6))
    yt, yv = yt / model.output_std, yv / model.output_std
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
             "inputs": model.inputs, "width": model.width, "context": model.context, "actions": model.actions}, path)


def load(path: Path, controller: str | None = None) -> WorldModel:
    """Load a saved world model; with ``controller``, refuse one trained on another controller's data. A file
    saved before the family had output normalization and widths (PandaReach, outputs in metres) loads as
    the same model."""
    try:
        blob = th.load(path, map_location="cpu", weights_only=True)
        width = int(blob.get("width", 3))
        model = WorldModel(blob["hidden"], controller=blob["controller"], inputs=blob.get("inputs", "position"),
                           width=width, context=int(blob.get("context", 0)), actions=int(blob.get("actions", 3)))
        state = dict(blob["state_dict"])
        state.setdefault("output_std", th.ones(width))
        model.load_state_dict(state)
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
