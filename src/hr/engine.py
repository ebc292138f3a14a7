"""The fast engine's parts: compiled policies, a compiled world model, and the batch helpers of its loop.

The loop itself is :func:`hr.sync.fast_rollout` (B rollouts advanced together); the step-cost model is
:mod:`hr.cost_model`.

The paper's pipeline pays, on every step, for SB3's ``predict`` (observation dictionaries, tensors, module
mode switches), a batch-1 torch call of the world model and Python around them, so its speedup stalls at
2.4-3.3x however large N is. Here the same networks run as plain numpy, B rollouts advance together (one
policy call and one model call per step for the whole batch) and the simulator is stepped through
panda-gym's robot and simulation directly (``robot.set_action``, ``sim.step``, ``robot.get_obs``: the same
physics as ``env.step`` without its reward, dictionaries and wrappers).

The semantics are those of :func:`hr.rollout.hybrid_rollout`, member by member: step t is a simulator
step when t mod N == 0, else a world-model step; the observed position is replaced, the velocity stays
the last real one (a Markov world model gets its finite-difference velocity, :mod:`hr.sync`), the goal
never changes; the position accumulates in float64, the networks run in float32 like SB3's and the world
model's torch code, actions are handed to panda-gym as float32.
Deterministic controllers follow the reference engine's trajectories to float rounding (tested; panda-gym's
iterative IK can grow a 1e-7 action difference to ~1e-5 m). Where every step is real (N = 1, the coarse-timestep
baseline) the loop runs a deterministic controller's own SB3 network one row at a time instead (:func:`arithmetic`):
the simulator's step dominates there, and a closed loop of simulator steps grows that rounding into changed success
verdicts (SAC: 21 of 1,500 episodes at N = 1 with the compiled actor, ``python -m hr.report.bench verdicts``), so
those rollouts are the reference engine's bit for bit.
GRPO's grouped selection draws its candidates from a numpy generator per rollout, seeded with the rollout's seed,
so it matches the reference in distribution, and a batch member repeats the single rollout of its seed.

Compilation:

- :class:`CompiledPolicy`: the SB3 actor as numpy float32 matrices, biases folded into the weights. The observation parts are folded
  into the first layer (the position enters twice, as ``observation[:3]`` and ``achieved_goal``), the goal
  term becomes a per-rollout bias. PPO/GRPO: tanh MLP, mean action; SAC: ReLU MLP, tanh of the mean.
  GRPO grouped: K candidates from N(mean, exp(log_std)), clipped, scored by eq. 5, one drawn among the top k.
- :class:`CompiledWorldModel`: any of the one world-model family (the MLPs, the GRU window), its input
  normalization folded into the first layer where that costs no accuracy, else applied as torch does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from .envs import SUCCESS_THRESHOLD
from .guards import NonFiniteError, check_usable, poison
from .records import HybridRecord

F32 = np.float32  # panda-gym's observations
DT = np.float32  # the policy's precision: float32, as SB3 computes
try:  # the clip ufunc itself, without np.clip's Python wrapper (1 us against 3 us at batch 1)
    from numpy._core.umath import clip
except ImportError:  # pragma: no cover - other numpy layouts
    clip = np.clip


def _weights(weight, bias) -> tuple[np.ndarray, np.ndarray]:
    """A torch weight and bias as (W^T, b) float32 numpy arrays, so that y = x @ W^T + b."""
    return (weight.detach().cpu().numpy().astype(DT).T.copy(), bias.detach().cpu().numpy().astype(DT).copy())


def _linear(module) -> tuple[np.ndarray, np.ndarray]:
    """A torch Linear as (W^T, b)."""
    return _weights(module.weight, module.bias)


def _activation(module):
    """A torch activation module as ``f(x, out)`` writing into ``out``, or None if it is not one we compile."""
    from torch import nn

    if isinstance(module, nn.Tanh):
        return np.tanh
    if isinstance(module, nn.ReLU):
        return _relu
    if isinstance(module, nn.ELU):
        alpha = float(module.alpha)
        return lambda x, out: np.copyto(out, np.where(x > 0, x, alpha * np.expm1(np.minimum(x, 0))))
    if isinstance(module, nn.LeakyReLU):
        slope = float(module.negative_slope)
        return lambda x, out: np.copyto(out, np.where(x > 0, x, slope * x))
    return None


def mlp_layers(sequential, what: str = "policy") -> list[tuple[np.ndarray, np.ndarray, Any]]:
    """An MLP (Linear and activation modules, in order) as [(W^T, b, activation or None)]. Activations:
    Tanh, ReLU, ELU, LeakyReLU; anything else is refused with one line."""
    from torch import nn

    layers: list[list] = []
    for m in sequential:
        if isinstance(m, nn.Linear):
            layers.append([*_linear(m), None])
        elif _activation(m) is not None:
            if not layers or layers[-1][2] is not None:
                raise ValueError(f"{what}: cannot compile {type(m).__name__} without a Linear before it")
            layers[-1][2] = _activation(m)
        elif isinstance(m, (nn.Identity, nn.Flatten)):
            continue
        else:
            raise ValueError(f"{what}: cannot compile a {type(m).__name__} layer (Linear, Tanh, ReLU, ELU, "
                             "LeakyReLU only)")
    return [tuple(layer) for layer in layers]


class NumpyMLP:
    """Linear layers with their biases folded into the weights: each layer's input lives in a buffer
    whose last column is 1, and each activation writes straight into the next layer's buffer."""

    def __init__(self, layers, dtype=DT, what: str = "policy"):
        self.dtype = dtype
        if not layers:
            raise ValueError(f"{what}: no Linear layer to compile")
        self.weights = [np.vstack([w, b[None]]).astype(dtype) for w, b, _ in layers]
        self.acts = [a for _, _, a in layers]
        if self.acts[-1] is not None:
            raise ValueError(f"{what}: the last layer must be linear (no activation after it)")
        self.widths = [w.shape[0] - 1 for w in self.weights]
        self._buffers: dict[int, list[np.ndarray]] = {}

    def buffers(self, batch: int) -> list[np.ndarray]:
        """Per batch size: one (batch, width + 1) input buffer per layer, last column 1."""
        if batch not in self._buffers:
            self._buffers[batch] = [np.ones((batch, w + 1), self.dtype) for w in self.widths]
        return self._buffers[batch]

    def run(self, buffers: list[np.ndarray]) -> np.ndarray:
        """The output for the input already written into ``buffers[0][:, :-1]``."""
        for i, act in enumerate(self.acts[:-1]):
            act(buffers[i] @ self.weights[i], out=buffers[i + 1][:, :-1])
        return buffers[-1] @ self.weights[-1]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        bufs = self.buffers(x.shape[0])
        bufs[0][:, :-1] = x
        return self.run(bufs)


def _relu(x: np.ndarray, out: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0, out=out)


@dataclass
class GroupedSelection:
    """GRPO's grouped candidate selection (eqs. 5-6), vectorized over the batch."""

    std: np.ndarray  # (3,) exp(log_std)
    group_size: int
    top_k: int
    step_scale: float
    action_penalty: float

    def draws(self, rng: np.random.Generator, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """One rollout's random numbers for ``steps`` decisions: the candidates' offsets from the mean,
        std * N(0, 1), shape (steps, K, 3), and the picks among the top k, shape (steps,). The picks come
        from a stream of their own (spawned from ``rng``), so the first t decisions' numbers do not depend
        on ``steps``: a shorter rollout is the start of a longer one."""
        picker = rng.spawn(1)[0]
        return (self.std * rng.standard_normal((steps, self.group_size, 3), dtype=DT),
                picker.integers(self.top_k, size=steps))

    def select(self, mean: np.ndarray, position: np.ndarray, goal: np.ndarray, offsets: np.ndarray,
               pick: np.ndarray) -> np.ndarray:
        """mean, position, goal (B, 3); offsets (K, B, 3); pick (B,) -> the chosen (unclipped) actions (B, 3)."""
        candidates = mean[None] + offsets
        executed = clip(candidates, -1.0, 1.0)
        if not self.action_penalty:  # squared distance: the order of eq. 5 when lambda = 0
            moved = (position - goal)[None] + self.step_scale * executed
            cost = np.add.reduce(moved * moved, axis=-1)
        else:  # both norms of eq. 5 in one pass: [x + s a - g, lambda a], squared, summed, square-rooted
            parts = self._buffer(executed.shape)
            np.multiply(self.step_scale, executed, out=parts[0])
            parts[0] += (position - goal)[None]
            np.multiply(self.action_penalty, executed, out=parts[1])
            norms = np.sqrt(np.add.reduce(parts * parts, axis=-1))
            cost = norms[0] + norms[1]
        order = cost.argsort(axis=0, kind="stable")  # (K, B), best first as torch.topk
        if len(pick) == 1:  # one rollout: plain integer indexing, a third of the fancy-indexing cost
            return candidates[order[pick[0], 0]]
        cols = _columns(mean.shape[0])
        return candidates[order[pick, cols], cols]


    def _buffer(self, shape: tuple[int, ...]) -> np.ndarray:
        buffers = self.__dict__.setdefault("_buffers", {})
        if shape not in buffers:
            buffers[shape] = np.empty((2, *shape), DT)
        return buffers[shape]


_COLS: dict[int, np.ndarray] = {}


def _columns(batch: int) -> np.ndarray:
    if batch not in _COLS:
        _COLS[batch] = np.arange(batch)
    return _COLS[batch]


# Where each column of an observation comes from, per observation part of PandaReach-like tasks: the
# end-effector position and velocity (robot.get_obs()) and the goal.
_PARTS = {("observation", 6): (("position", 3), ("velocity", 3)), ("observation", 3): (("position", 3),),
          ("achieved_goal", 3): (("position", 3),), ("desired_goal", 3): (("goal", 3),)}
# gymnasium's FlattenObservation of PandaReach's Dict (keys sorted): achieved_goal, desired_goal, observation
_FLAT_12 = (("position", 3), ("goal", 3), ("position", 3), ("velocity", 3))


def algo_of(model) -> str:
    """The controller family of an SB3 model, from its class: ``grpo`` (hr's grouped PPO), ``ppo`` (any
    on-policy actor-critic: PPO, A2C), ``sac``; anything else is refused with one line."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.policies import ActorCriticPolicy

    from .controllers.grpo import GRPO

    if isinstance(model, GRPO):
        return "grpo"
    if isinstance(model, SAC):
        return "sac"
    if isinstance(getattr(model, "policy", None), ActorCriticPolicy):
        return "ppo"
    raise ValueError(f"model: cannot compile a {type(model).__name__} (PPO, A2C, SAC or hr's GRPO only)")


def _layout(model, extractor) -> list[tuple[str, int]]:
    """The observation's columns in the order the actor's first layer reads them, as (source, width)."""
    from gymnasium import spaces
    from stable_baselines3.common.torch_layers import CombinedExtractor, FlattenExtractor

    space = model.observation_space
    if isinstance(space, spaces.Dict) and isinstance(extractor, CombinedExtractor):
        layout = []
        for key, sub in extractor.extractors.items():  # the order CombinedExtractor concatenates in
            size = int(np.prod(space[key].shape))
            if not isinstance(sub, __import__("torch").nn.Flatten) or (key, size) not in _PARTS:
                raise ValueError(f"policy: cannot compile the observation part {key!r} of size {size} "
                                 f"(allowed: {', '.join(f'{k} ({n})' for k, n in _PARTS)})")
            layout += _PARTS[(key, size)]
        return layout
    if isinstance(space, spaces.Box) and isinstance(extractor, FlattenExtractor) and space.shape == (12,):
        return list(_FLAT_12)
    raise ValueError(f"policy: cannot compile observations of {space} with a {type(extractor).__name__} (a Dict of "
                     "observation / achieved_goal / desired_goal, or their 12-value flattening)")


class CompiledPolicy:
    """An SB3 actor (PPO, A2C, SAC, hr's GRPO) as numpy. Call :meth:`goal_bias` once per rollout, then
    :meth:`mean` (or :meth:`predict` on observation dictionaries)."""

    def __init__(self, first: tuple[np.ndarray, np.ndarray, np.ndarray, Any], rest, squash: bool,
                 grouped: GroupedSelection | None, algo: str):
        self.w_pv, self.w_goal, self.b1, self.act1 = first
        self.rest = NumpyMLP(rest) if rest else None
        if (self.act1 is None) != (self.rest is None):
            raise ValueError("policy: a hidden layer needs an activation")
        self.squash, self.grouped, self.algo = squash, grouped, algo
        self.sb3 = None  # the deterministic SB3 controller it was compiled from (from_sb3): fast_rollout's exact rows

    @classmethod
    def from_sb3(cls, model, algo: str | None = None, grouped: bool | None = None) -> "CompiledPolicy":
        """Compile a trained SB3 model: the family from its class (:func:`algo_of`; ``algo``, if given, must
        agree), the observation layout from its observation space, any MLP actor of Linear and Tanh / ReLU
        / ELU / LeakyReLU layers, shared or separate features extractors. ``grouped``: GRPO only (default
        True, as the pipeline acts). What cannot be compiled is refused with one line."""
        found = algo_of(model)
        if algo is not None and algo != found:
            raise ValueError(f"algo: {algo!r} given, but the model is a {type(model).__name__} ({found})")
        if found in ("ppo", "grpo"):
            policy = model.policy
            if getattr(policy, "use_sde", False):
                raise ValueError("policy: an actor with gSDE cannot be compiled")
            extractor = policy.pi_features_extractor if policy.pi_features_extractor is not None \
                else policy.features_extractor
            layers = mlp_layers(policy.mlp_extractor.policy_net) + [(*_linear(policy.action_net), None)]
            squash = False
            from gymnasium import spaces

            if not isinstance(model.action_space, spaces.Box):
                raise ValueError(f"policy: needs a continuous (Box) action space, got {model.action_space}")
        else:
            actor = model.actor
            if getattr(actor, "use_sde", False):
                raise ValueError("policy: SAC with gSDE cannot be compiled")
            extractor = actor.features_extractor
            layers = mlp_layers(actor.latent_pi) + [(*_linear(actor.mu), None)]
            squash = True
        if layers[-1][0].shape[1] != 3:
            raise ValueError(f"policy: needs 3 actions (end-effector displacement), the actor gives {layers[-1][0].shape[1]}")
        w, b, act = layers[0]
        layout = _layout(model, extractor)
        if sum(n for _, n in layout) != w.shape[0]:
            raise ValueError(f"policy: the first layer reads {w.shape[0]} values, the observation has "
                             f"{sum(n for _, n in layout)}")
        w_pv, w_goal = np.zeros((6, w.shape[1]), DT), np.zeros((3, w.shape[1]), DT)
        at = 0
        for source, n in layout:  # fold every part into (position, velocity) and goal weights
            target = {"position": w_pv[:3], "velocity": w_pv[3:6], "goal": w_goal}[source]
            target += w[at:at + n]
            at += n
        selection = None
        if found == "grpo" and (grouped is None or grouped):
            p = model.policy
            selection = GroupedSelection(np.exp(p.log_std.detach().cpu().numpy().astype(DT)), p.group_size,
                                         p.top_k, p.step_scale, p.action_penalty)
        compiled = cls((w_pv, w_goal, b, act), layers[1:], squash, selection, found)
        if found != "grpo":  # SB3's own deterministic predict acts as this policy does (SB3BatchPolicy)
            compiled.sb3 = model
        return compiled

    def goal_bias(self, goal: np.ndarray) -> np.ndarray:
        """The first layer's goal term plus its bias, (B, H), constant over a rollout."""
        return np.asarray(goal, DT) @ self.w_goal + self.b1

    def mean(self, pv: np.ndarray, bias: np.ndarray) -> np.ndarray:
        """The deterministic action before clipping for observations ``pv`` (B, 6: position, velocity)."""
        x = pv @ self.w_pv
        x += bias
        if self.rest is not None:
            bufs = self.rest.buffers(len(pv))
            self.act1(x, out=bufs[0][:, :-1])
            x = self.rest.run(bufs)
        return np.tanh(x) if self.squash else x

    def predict(self, obs: dict) -> np.ndarray:
        """SB3-style deterministic ``predict`` on (a batch of) observation dictionaries, for checks."""
        position = np.asarray(obs["observation"], DT).reshape(-1, 6)
        goal = np.asarray(obs["desired_goal"], DT).reshape(-1, 3)
        if not np.array_equal(np.asarray(obs["achieved_goal"], DT).reshape(-1, 3), position[:, :3]):
            raise ValueError("obs: a compiled policy needs achieved_goal equal to observation[:3] (PandaReach)")
        return clip(self.mean(position, self.goal_bias(goal)), -1.0, 1.0)


class SB3BatchPolicy(CompiledPolicy):
    """SB3's own network as the batched loop's policy: its deterministic ``predict``. ``rows=False``: on the batch's
    stacked observations, as SB3's ``evaluate_policy`` acts on a VecEnv (one torch call a step, for checks): at
    B > 1 it shows the rounding torch itself adds between batch sizes (a row of a matrix product is not rounded
    alike in a batch of 1 and of 8), without any compiled arithmetic. ``rows=True``: one row at a time, each a batch
    of one as the paper path calls it, so every member of a batch equals the paper path bit for bit (the stepper
    reads the simulator's state as panda-gym's observation gives it): what :func:`hr.sync.fast_rollout` runs where
    every step is real (:func:`arithmetic`). PPO, A2C and SAC; GRPO's grouped selection draws from per-rollout
    streams that SB3's ``predict`` does not keep: refused. The observation row is the task's (PandaReach's 6
    values, FetchReach's 10; the achieved goal is its first 3). ``blocked_gripper``: the actor also gives a 4th
    action, a gripper the task's simulator holds shut (gymnasium-robotics' FetchReach and FetchPush ignore it),
    which is dropped: the loop acts with the end effector's 3."""

    def __init__(self, model, rows: bool = False, blocked_gripper: bool = False, actions: int = 3):
        algo = algo_of(model)
        if algo == "grpo":
            raise ValueError("policy: SB3BatchPolicy acts deterministically; GRPO's grouped selection runs compiled "
                             "(CompiledPolicy.from_sb3)")
        width = int(np.prod(getattr(model.action_space, "shape", None) or (0,)))
        if width != actions + bool(blocked_gripper):
            raise ValueError(f"policy: the actor gives {width} actions; the loop takes {actions} (the task's: the end "
                             f"effector's displacement, or PandaReachJoints' 7 joints), or {actions + 1} where the last "
                             "is a blocked gripper's (blocked_gripper=True)")
        self.model, self.algo, self.grouped = model, algo, None  # CompiledPolicy's weights: none, SB3's own run
        self.actions = int(actions)
        self.sb3, self.rows, self.blocked_gripper, self._width = None, bool(rows), bool(blocked_gripper), width
        if self.rows:  # the modules SB3's deterministic predict runs, without its per-call checks and copies
            from gymnasium import spaces

            policy = model.policy
            if not isinstance(policy.action_space, spaces.Box):
                raise ValueError(f"policy: needs a continuous (Box) action space, got {policy.action_space}")
            if algo == "sac":  # Actor: latent_pi, mu, then the squashed Gaussian's mode, tanh
                actor = model.actor
                self._modules = (actor.features_extractor, actor.latent_pi, actor.mu)
            else:  # ActorCriticPolicy: mlp_extractor.forward_actor, action_net; the Gaussian's mode is its mean
                extractor = policy.pi_features_extractor if policy.pi_features_extractor is not None \
                    else policy.features_extractor
                self._modules = (extractor, policy.mlp_extractor.policy_net, policy.action_net)
            self._squash, self._box = algo == "sac", policy.action_space

    def goal_bias(self, goal: np.ndarray) -> np.ndarray:
        """The goals themselves (B, 3): SB3 reads them with every observation."""
        return np.array(goal, DT)

    def mean(self, pv: np.ndarray, bias: np.ndarray) -> np.ndarray:
        """SB3's deterministic actions for the observations ``pv`` (B, 6) and goals ``bias`` (B, 3)."""
        pv = np.array(pv, DT)
        if not self.rows:
            return self.model.predict({"observation": pv, "achieved_goal": pv[:, :3].copy(), "desired_goal": bias},
                                      deterministic=True)[0][:, :self.actions]
        import torch as th

        policy, out = self.model.policy, np.empty((len(pv), self._width), DT)
        policy.set_training_mode(False)
        extractor, body, head = self._modules
        goal = np.array(bias, DT)
        with th.no_grad():
            for b in range(len(pv)):  # each row a batch of one, as SB3's predict makes of one observation
                row = pv[b:b + 1]
                x = head(body(extractor({"achieved_goal": th.from_numpy(row[:, :3].copy()),
                                         "desired_goal": th.from_numpy(goal[b:b + 1]),
                                         "observation": th.from_numpy(row.copy())})))
                out[b] = (th.tanh(x) if self._squash else x).numpy().reshape(self._width)
        if policy.squash_output:  # as predict returns it: rescaled from [-1, 1] to the box, else clipped to it
            return policy.unscale_action(out)[:, :self.actions]
        return np.clip(out, self._box.low, self._box.high)[:, :self.actions]

    def predict(self, obs: dict) -> np.ndarray:
        """SB3's deterministic ``predict`` on (a batch of) observation dictionaries, the task's actions (the end
        effector's 3, a blocked gripper's dropped)."""
        return np.asarray(self.model.predict(obs, deterministic=True)[0])[..., :self.actions]


ARITHMETICS = ("auto", "compiled", "sb3")


def arithmetic(policy: CompiledPolicy, name: str, every_step_real: bool) -> CompiledPolicy:
    """The policy the batched loop runs under arithmetic ``name``:

    - ``compiled``: ``policy`` as given, at every step;
    - ``sb3``: SB3's own network one row at a time (``SB3BatchPolicy(rows=True)``), the paper path's arithmetic bit
      for bit, at every step (a policy compiled from a deterministic SB3 controller, or an SB3BatchPolicy);
    - ``auto`` (the default): ``sb3`` where ``every_step_real`` (N = 1: the pure-simulator runs and the
      coarse-timestep baseline, where the simulator's step costs 18-28 times the row's torch call and a closed
      loop on the simulator grows float32 rounding into changed verdicts: section 4) and the policy allows it,
      ``compiled`` elsewhere."""
    if name not in ARITHMETICS:
        raise ValueError(f"arithmetic: unknown {name!r}; allowed: {', '.join(ARITHMETICS)}")
    model = policy.model if isinstance(policy, SB3BatchPolicy) else policy.sb3
    if name == "compiled" or (name == "auto" and not every_step_real):
        return policy
    if model is None:
        if name == "sb3":
            raise ValueError("arithmetic: 'sb3' needs a policy compiled from a deterministic SB3 controller "
                             "(PPO, A2C, SAC: CompiledPolicy.from_sb3) or an SB3BatchPolicy")
        return policy
    if isinstance(policy, SB3BatchPolicy) and name == "auto" and policy.sb3 is None:
        return policy  # SB3's own network already, as its caller asked (rows or stacked)
    return SB3BatchPolicy(model, rows=True, blocked_gripper=getattr(policy, "blocked_gripper", False),
                          actions=getattr(policy, "actions", 3))


WORLD_MODEL_INPUTS = {"position": 6, "position_velocity": 9}  # a foreign PandaReach MLP: inputs -> first-layer width


def _fold_normalization(w: np.ndarray, b: np.ndarray, mean: np.ndarray, std: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``((x - mean) / std) @ w + b`` as one affine map of x, in float64."""
    w64 = w.astype(np.float64) / std[:, None]
    return w64, b.astype(np.float64) - mean / std @ w.astype(np.float64)


FOLD_LIMIT = 1000.0  # an input with |mean| / std above this is never folded (it would cancel in float32)


class NumpyGRU:
    """A one-layer GRU over a window (gates r, z, n in torch's order) and its linear head, float32."""

    def __init__(self, w_ih, b_ih, w_hh, b_hh, head_w, head_b):
        self.w_ih, self.b_ih, self.w_hh, self.b_hh, self.head_w, self.head_b = (
            np.asarray(a, F32) for a in (w_ih, b_ih, w_hh, b_hh, head_w, head_b))
        self.hidden = self.w_hh.shape[0]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Deltas (B, width) for windows x (B, k, features)."""
        h, hd = np.zeros((x.shape[0], self.hidden), F32), self.hidden
        for k in range(x.shape[1]):
            gi = x[:, k] @ self.w_ih + self.b_ih
            gh = h @ self.w_hh + self.b_hh
            r = 1.0 / (1.0 + np.exp(-(gi[:, :hd] + gh[:, :hd])))
            z = 1.0 / (1.0 + np.exp(-(gi[:, hd:2 * hd] + gh[:, hd:2 * hd])))
            n = np.tanh(gi[:, 2 * hd:] + r * gh[:, 2 * hd:])
            h = (1.0 - z) * n + z * h
        return h @ self.head_w + self.head_b


class NumpyTransformer:
    """:class:`hr.world_model.WindowTransformer` in numpy, float32: the same operations in the same order."""

    def __init__(self, module):
        def lin(m):
            return _weights(m.weight, m.bias)

        self.embed, self.q, self.k, self.v, self.o, self.ff1, self.ff2, self.head = (
            lin(getattr(module, n)) for n in ("embed", "q", "k", "v", "o", "ff1", "ff2", "head"))
        self.position = module.position.detach().cpu().numpy().astype(F32)
        self.norms = [(n.weight.detach().cpu().numpy().astype(F32), n.bias.detach().cpu().numpy().astype(F32),
                       F32(n.eps)) for n in (module.norm1, module.norm2)]
        self.scale = F32(1.0 / np.sqrt(self.position.shape[1]))

    @staticmethod
    def _norm(h, p):
        w, b, eps = p
        mu = h.mean(axis=-1, keepdims=True)
        var = ((h - mu) ** 2).mean(axis=-1, keepdims=True)
        return (h - mu) / np.sqrt(var + eps) * w + b

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Deltas (B, width) for windows x (B, k, features)."""
        def lin(a, p):
            return a @ p[0] + p[1]

        h = lin(x, self.embed) + self.position
        q, k, v = lin(h, self.q), lin(h, self.k), lin(h, self.v)
        s = (q @ k.transpose(0, 2, 1)) * self.scale
        s = np.exp(s - s.max(axis=-1, keepdims=True))
        w = s / s.sum(axis=-1, keepdims=True)
        h = self._norm(h + lin(w @ v, self.o), self.norms[0])
        h = self._norm(h + lin(np.maximum(lin(h, self.ff1), F32(0.0)), self.ff2), self.norms[1])
        return lin(h[:, -1], self.head)


class CompiledWorldModel:
    """A world model for the fast loops: batched deltas in metres, float32, one numpy call for the batch.

    ``CompiledWorldModel(model)`` compiles any :class:`hr.world_model.WorldModel` (every ``inputs``: the MLPs
    on :class:`NumpyMLP`, the window's GRU on :class:`NumpyGRU`, the transformer on :class:`NumpyTransformer`),
    any torch MLP of Linear and Tanh / ReLU /
    ELU / LeakyReLU layers (a PandaReach model: ``inputs`` from its first layer's width, 6 = position and
    action, 9 = position, velocity and action), or a numpy callable ``f(x) -> delta`` on (B, 6) or (B, 9)
    float32 inputs (give ``inputs``).

    A model with outputs in metres (no output scale: sections 3-5's) has its input normalization folded into its
    first affine map (in float64, then float32: two operations less per step), unless an input barely varies,
    |mean| / std above :data:`FOLD_LIMIT`, where the fold would cancel in float32. A model with an output scale
    (section 9's: the cube's deltas are mostly zero) is normalized explicitly in float32 at the input and scaled
    at the output, as torch computes it. Measured against the model in float64: a fold at |mean| / std up to 3
    (the trained controllers' data: 1.6 to 1.9 for quick's 21 models) is as close as torch's float32 (4e-8 to
    7e-8 m a delta), at 33 and 125 (the smoke profile's barely trained PPO and SAC, whose data barely leave one
    height) 6 and 30 times farther, at 5,000 (PandaPush's resting cube height) 550 to 950 times (6e-7 to 1.2e-6 m against 1e-9);
    explicit normalization matches torch everywhere. The two ways are those the two model families used before
    they were one, so no table moved (folding nowhere would move every compiled delta of sections 3-5 at
    float32 rounding, and the tables with them).

    Called on inputs laid out as the model's ``inputs`` name them (``model(x)``: rows [positions,
    (velocities,) action], or windows), or, the rollouts' hot path, with the parts (:meth:`delta`)."""

    def __init__(self, model, inputs: str | None = None, controller: str = ""):
        from torch import nn

        from .world_model import WorldModel, check_inputs, features

        self.fn: Callable | None = None
        self.gru: NumpyGRU | NumpyTransformer | None = None  # a window model (GRU or transformer)
        self.normalize: tuple[np.ndarray, np.ndarray] | None = None  # explicit (mean, std), float32
        self.scale: np.ndarray | None = None  # the output scale, float32, where not one
        layers, width, context, actions = None, 3, 0, 3
        if isinstance(model, WorldModel):
            mean, std, scale = (t.detach().cpu().numpy().astype(np.float64)
                                for t in (model.input_mean, model.input_std, model.output_std))
            inputs, controller, width = model.inputs, controller or model.controller, model.width
            context, actions = model.context, model.actions
            if not np.all(scale == 1.0):
                self.scale = scale.astype(F32)
            fold = self.scale is None and inputs != "attention" and bool(np.all(np.abs(mean) / std <= FOLD_LIMIT))
            if not fold:
                self.normalize = (mean.astype(F32), std.astype(F32))
            if inputs == "window":
                g = model.gru
                w_ih, b_ih = _weights(g.weight_ih_l0, g.bias_ih_l0)
                if fold:
                    w_ih, b_ih = _fold_normalization(w_ih, b_ih, mean, std)
                self.gru = NumpyGRU(w_ih, b_ih, *_weights(g.weight_hh_l0, g.bias_hh_l0), *_linear(model.head))
            elif inputs == "attention":
                self.gru = NumpyTransformer(model.transformer)
            else:
                layers = mlp_layers(model.net, "world model")
                if fold:
                    layers[0] = (*_fold_normalization(layers[0][0], layers[0][1], mean, std), layers[0][2])
        elif isinstance(model, nn.Module):
            modules = model if isinstance(model, nn.Sequential) else list(model.children())
            layers = mlp_layers(modules, "world model")
            if not layers:
                raise ValueError(f"world model: {type(model).__name__} has no Linear layer to compile")
            first = layers[0][0].shape[0]
            found = {v: k for k, v in WORLD_MODEL_INPUTS.items()}.get(first)
            if found is None or (inputs is not None and inputs != found):
                raise ValueError(f"world model: its first layer reads {first} values; need 6 (position, action) "
                                 "or 9 (position, velocity, action)")
            inputs = found
        elif callable(model):
            self.fn = model
            inputs = check_inputs(inputs or "position", tuple(WORLD_MODEL_INPUTS))
        else:
            raise ValueError(f"world model: cannot compile a {type(model).__name__} (hr.WorldModel, a torch MLP "
                             "or a numpy callable)")
        if layers is not None:
            if layers[-1][0].shape[1] != width:
                raise ValueError(f"world model: needs {width} outputs (the position delta), has {layers[-1][0].shape[1]}")
            self.mlp = NumpyMLP(layers, dtype=F32, what="world model")  # float32, as the torch model
        self.inputs, self.width = inputs, width
        self.markov = inputs == "position_velocity"
        self.controller = controller
        self.context, self.actions = context, actions  # actions: the action values it reads (3, or PandaReachJoints' 7)
        self._width = features(inputs, width, context, actions)
        # delta's in-place path: a folded MLP (an output scale is never folded: it comes with explicit normalization)
        self._buffered = (self.fn is None and self.gru is None and self.normalize is None and self.scale is None
                          and not context)
        f = self._width
        self._slices = (slice(0, width), slice(width, 2 * width), slice(f - actions, f))  # position, velocity, action

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Deltas (B, width) for a batch of inputs as :attr:`inputs` lays them out."""
        x = np.asarray(x, F32)
        if self.fn is not None:
            out = np.asarray(self.fn(x), dtype=F32)
            if out.shape != (len(x), self.width):
                raise ValueError(f"world model: the callable returned shape {out.shape}, need {(len(x), self.width)}")
            return out
        if self.normalize is not None:
            x = (x - self.normalize[0]) / self.normalize[1]
        out = self.gru(x) if self.gru is not None else self.mlp(x)
        return out * self.scale if self.scale is not None else out

    predict = __call__  # the torch model's name for it (:meth:`hr.world_model.WorldModel.predict`)

    def predict_delta(self, state: np.ndarray, action: np.ndarray, velocity: np.ndarray | None = None) -> np.ndarray:
        """Eq. 10 for (B, width) arrays, as :meth:`WorldModel.predict_delta`."""
        state, action = np.asarray(state, F32), np.asarray(action, F32)
        p = self.width
        if self.gru is not None or self.context:
            raise ValueError("predict_delta: a window or context model needs its history or context; call it on its inputs")
        a = self.actions
        if state.shape[-1:] != (p,) or state.ndim > 2 or action.shape != state.shape[:-1] + (a,):
            raise ValueError(f"state, action: need matching ({p},) or (B, {p}) and ({a},) or (B, {a}) arrays "
                             f"(positions and action), got {state.shape} and {action.shape}")
        if self.inputs == "position_velocity":
            if velocity is None or np.shape(velocity) != state.shape:
                raise ValueError(f"velocity: this world model needs the end-effector velocity, shape {state.shape}")
            velocity = np.asarray(velocity, F32).reshape(-1, p)
        one = state.ndim == 1
        out = self.delta(state.reshape(-1, p), velocity, action.reshape(-1, a)).copy()
        return out[0] if one else out

    def delta(self, position: np.ndarray, velocity: np.ndarray, action: np.ndarray) -> np.ndarray:
        """The rollout's hot path: (B, width) and (B, actions) arrays, no checks (the velocity is ignored by the
        paper's model); float32 deltas."""
        if self._buffered:  # a folded MLP (sections 3-5's): the parts written straight into its input buffer
            bufs = self.mlp.buffers(len(position))
            x = bufs[0]
            x[:, self._slices[0]] = position
            if self.markov:
                x[:, self._slices[1]] = velocity
            x[:, self._slices[2]] = action
            return self.mlp.run(bufs)
        if self.gru is not None or self.context:
            raise ValueError("delta: a window or context model needs its history or context; call it on its inputs")
        return self(np.concatenate([position, velocity, action] if self.markov else [position, action], axis=1))


# --- batched rollouts ------------------------------------------------------------------------------------


@dataclass
class BatchRecord:
    """B hybrid rollouts of the fast engine; :meth:`member` gives one as a :class:`HybridRecord`."""

    real: np.ndarray  # (T,)
    observed: np.ndarray  # (B, T + 1, P): the P positions of the task's layout (a reach task's 3: the end effector)
    simulator: np.ndarray  # (B, T + 1, P)
    actions: np.ndarray  # (B, T, 3)
    goal: np.ndarray  # (B, 3)
    goal_of: tuple[int, int] = (0, 3)  # the positions [start, stop) that must reach the goal (a push task's object: 3, 6)

    def member(self, b: int) -> HybridRecord:
        """Rollout ``b`` as a :class:`HybridRecord` of the positions that must reach the goal."""
        ix = slice(*self.goal_of)
        observed, simulator = self.observed[b][:, ix], self.simulator[b][:, ix]
        d = np.linalg.norm(observed[1:] - self.goal[b], axis=1)
        return HybridRecord(self.real.copy(), observed, simulator, self.actions[b],
                            -(d > SUCCESS_THRESHOLD).astype(float), self.goal[b])

    def summaries(self) -> list[dict]:
        return [self.member(b).summary() for b in range(len(self.goal))]


def check_simulator(envs: Sequence, pv: np.ndarray, t: int, first: int = 0) -> None:
    """After a batched simulator step: a non-finite observation poisons that environment (hr.guards);
    ``first``: the batch index of ``envs[0]`` (for the message)."""
    if not np.isfinite(pv).all():
        b = int(np.flatnonzero(~np.isfinite(pv).all(axis=1))[0])
        why = f"step {t}: the simulator's observation of rollout {b + first} is not finite"
        poison(envs[b], why)
        raise NonFiniteError(f"{why}; that environment cannot be used again")


def handles(envs: Sequence) -> list[tuple]:
    """(robot, sim) of each environment, for stepping PyBullet directly; a poisoned one is refused."""
    for e in envs:
        check_usable(e)
    return [(e.unwrapped.robot, e.unwrapped.sim) for e in envs]


def reset_batch(envs: Sequence, seeds: Sequence[int]) -> list[dict]:
    """Reset every environment with its seed (left out of the timings, as in the paper)."""
    if not len(envs):
        raise ValueError("envs: need at least one environment")
    if len(envs) != len(seeds):
        raise ValueError(f"seeds: need one seed per environment ({len(envs)}), got {len(seeds)}")
    return [env.reset(seed=int(s))[0] for env, s in zip(envs, seeds)]


def batch_start(policy: CompiledPolicy, starts: Sequence[dict], seeds: Sequence[int], steps: int, dtype=DT):
    """What every batched loop starts from: observations (B, 6: position, velocity; a task's whole row, in its
    layout's ``dtype``) and goals (B, 3) as the policy sees them, the policy's per-rollout goal bias, and for GRPO
    each rollout's draws for ``steps`` decisions from a generator seeded with its seed (noise (steps, K, B, 3),
    picks (steps, B); else None)."""
    pv = np.stack([np.asarray(o["observation"], dtype) for o in starts])
    goal = np.stack([np.asarray(o["desired_goal"], dtype) for o in starts])
    noise = picks = None
    if policy.grouped is not None:
        draws = [policy.grouped.draws(np.random.default_rng(int(s)), steps) for s in seeds]
        noise = np.stack([d[0] for d in draws], axis=2)
        picks = np.stack([d[1] for d in draws], axis=1)
    return pv, goal, policy.goal_bias(goal), noise, picks


def act(policy: CompiledPolicy, pv: np.ndarray, bias: np.ndarray, goal: np.ndarray, noise, picks, t: int) -> np.ndarray:
    """The batch's actions at decision t (float32, clipped), grouped selection for GRPO."""
    mean = policy.mean(pv, bias)
    if policy.grouped is not None:
        mean = policy.grouped.select(mean, pv[:, :3], goal, noise[t], picks[t])
    return clip(mean, -1.0, 1.0).astype(F32)
