"""Beyond the paper: does hybrid rollout survive contact? PandaPush and a recurrent world model (report
section 9).

One job per task (``contact.tasks``): evaluate the scripted controller on the protocol's episodes, collect
its dataset (plus action noise), train every world-model family, validate them (one-step R², open-loop
drift, contact share), and run the hybrid benchmark on the compiled path for every family, sync mode and
N, and on the paper-faithful path (batch-1 torch calls) for the speedups beside it
(:mod:`hr.contact`). Jobs of the two tasks run side by side, one core each.

Artifacts: ``data/<profile>/contact/<task>-contact`` with ``controller.csv``, ``one_step.csv``,
``drift.csv``, ``leave.csv``, ``hybrid.csv``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from .. import contact, seeds
from ..context import Context
from ..jobs import DIRECT_STEP_S, Job
from ..store import Artifact, Spec, Store

VERSION = 2  # 2: the push controller slows near the goal and stops there
LEAVE_M = 0.02  # the imagined cube "leaves" the real one once they are a cube's half size apart
CONTROLLER_NAMES = {"reach": "scripted reach", "push": "scripted push"}
ENV_NAMES = {"reach": "PandaReach-v3", "push": "PandaPush-v3"}


@dataclass(frozen=True)
class ContactJob(Job):
    store: Store
    task: str
    params: dict[str, Any]

    @property
    def spec(self) -> Spec:
        return Spec("contact", f"{self.task}-contact", {"task": self.task, **self.params}, {}, VERSION,
                    self.params["seed"])

    @property
    def cost(self) -> float:
        p = self.params
        sim = DIRECT_STEP_S * (2.0 if self.task == "push" else 1.0)
        episodes = p["dataset_episodes"] + p["validation_episodes"] + p["controller_episodes"]
        configs = 1 + len(p["models"]) * len(p["sync_modes"]) * (len(p["sync_intervals"]) - 1)
        rollouts = configs * p["episodes"] * sum(1 / n for n in p["sync_intervals"]) / len(p["sync_intervals"])
        return (episodes + rollouts) * p["steps"] * sim + 0.15 * (episodes + configs * p["episodes"]) + \
            len(p["models"]) * p["epochs"] * p["dataset_episodes"] * p["steps"] * 2e-5

    def build(self, folder):
        import torch
        from threadpoolctl import threadpool_limits

        torch.set_num_threads(1)
        with threadpool_limits(limits=1):
            frames = study(self.task, self.params)
        for name, df in frames.items():
            df.to_csv(folder / f"{name}.csv", index=False)
        return {}


def study(task_name: str, p: dict) -> dict[str, pd.DataFrame]:
    """Everything section 9 measures on one task (module docstring)."""
    t = contact.task(task_name)
    controller = contact.rollout(t, None, "mlp", 1, p["steps"], [p["eval_seed"] + i for i in range(p["controller_episodes"])])
    data = contact.collect(t, p["dataset_episodes"] + p["validation_episodes"], p["steps"], p["seed"], p["action_noise"])
    train, val = data.subset(slice(0, p["dataset_episodes"])), data.subset(slice(p["dataset_episodes"], None))
    models = {f: contact.fit(f, train, p["hidden"], p["epochs"], p["batch_size"], p["learning_rate"], p["seed"])
              for f in p["models"]}
    compiled = {f: contact.CompiledContactModel(m) for f, m in models.items()}
    probe = t.make(1)
    dt = probe.unwrapped.sim.dt  # the control step, for the Markov model's finite-difference velocity
    probe.close()
    one_step, drift, leave = [], [], []
    for f, step in compiled.items():
        one_step.append(contact.one_step(t, f, step, val))
        imagined = contact.open_loop(f, step, val, p["drift_horizon"], dt)
        real = val.positions[:, :p["drift_horizon"] + 1]
        arm = np.linalg.norm(imagined[:, 1:, :3] - real[:, 1:, :3], axis=2)
        obj = np.linalg.norm(imagined[:, 1:, 3:] - real[:, 1:, 3:], axis=2) if t.width > 3 else np.zeros_like(arm)
        drift += [{"task": t.name, "model": f, "step": s + 1, "arm_drift_mean": float(arm[:, s].mean()),
                   "object_drift_mean": float(obj[:, s].mean())} for s in range(p["drift_horizon"])]
        if t.width > 3:
            left = (obj > LEAVE_M)
            leave += [{"task": t.name, "model": f, "episode": e,
                       "leaves_at_step": int(np.argmax(left[e]) + 1) if left[e].any() else np.nan} for e in range(len(obj))]
    ep_seeds = [p["eval_seed"] + 100_000 + i for i in range(p["episodes"])]
    hybrid = _benchmark(t, compiled, {f: contact.TorchStep(m) for f, m in models.items()}, ep_seeds, p)
    ctrl = controller.summaries(t).assign(task=t.name, episode=range(p["controller_episodes"]))
    return {"controller": ctrl, "one_step": pd.DataFrame(one_step), "drift": pd.DataFrame(drift),
            "leave": pd.DataFrame(leave, columns=["task", "model", "episode", "leaves_at_step"]), "hybrid": hybrid}


def _benchmark(t, compiled: dict, faithful: dict, ep_seeds: list[int], p: dict) -> pd.DataFrame:
    """Success and wall time of every (family, mode, N) on the compiled path, batches of ``batch``; the
    paper-faithful path (reset sync, its first ``faithful_episodes`` episodes) for its speedups."""
    rows = []

    def run(path, f, step, mode, n, seeds_):
        recs = [contact.rollout(t, step, f, n, p["steps"], seeds_[lo:lo + p["batch"] if path == "compiled" else lo + 1],
                                mode) for lo in range(0, len(seeds_), p["batch"] if path == "compiled" else 1)]
        s = pd.concat([r.summaries(t) for r in recs], ignore_index=True)
        rows.append({"task": t.name, "path": path, "model": f, "sync_mode": mode, "sync_interval": n,
                     "episodes": len(s), **s.mean().to_dict(), "seconds": sum(r.seconds for r in recs)})

    for path, steps, seeds_ in (("compiled", compiled, ep_seeds), ("paper-faithful", faithful,
                                                                   ep_seeds[:p["faithful_episodes"]])):
        run(path, "none", None, "reset", 1, seeds_)
        for f, step in steps.items():
            for mode in (p["sync_modes"] if path == "compiled" else ("reset",)):
                for n in sorted(x for x in p["sync_intervals"] if x > 1):
                    run(path, f, step, mode, n, seeds_)
    df = pd.DataFrame(rows)
    base = df[df.sync_interval == 1].set_index("path").seconds
    return df.assign(speedup=base.reindex(df.path).to_numpy() / df.seconds.to_numpy())


def contact_jobs(ctx: Context) -> list[ContactJob]:
    c = ctx.cfg.contact
    params = {k: getattr(c, k) for k in ("models", "dataset_episodes", "validation_episodes", "action_noise", "steps",
                                         "hidden", "epochs", "batch_size", "learning_rate", "drift_horizon",
                                         "sync_intervals", "sync_modes", "episodes", "batch", "controller_episodes",
                                         "faithful_episodes")}
    params.update(seed=seeds.episode_base(ctx.cfg, "dataset"), eval_seed=seeds.episode_base(ctx.cfg, "evaluation"))
    return [ContactJob(ctx.store, task, params) for task in c.tasks]


@dataclass
class ContactResults:
    artifacts: dict[str, Artifact]

    def frames(self, name: str) -> pd.DataFrame:
        return pd.concat([pd.read_csv(a.file(f"{name}.csv")) for a in self.artifacts.values()], ignore_index=True)


def build_contact(ctx: Context) -> ContactResults:
    from ..pipeline import build

    return build(ctx, "contact")


def controller_table(res: ContactResults) -> pd.DataFrame:
    """The scripted controllers on the protocol's episodes (fixed horizon, a fresh environment each)."""
    df = res.frames("controller")
    rows = []
    for task, g in df.groupby("task", sort=False):
        rows.append({"env": ENV_NAMES[task], "controller": CONTROLLER_NAMES[task], "episodes": len(g),
                     "any_time_success": g.simulator_any_time_success.mean(),
                     "final_state_success": g.simulator_final_state_success.mean()})
    return pd.DataFrame(rows)


def one_step_tables(res: ContactResults) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One-step accuracy: the arm on both tasks, and the cube (PandaPush only: Reach has no object)."""
    df = res.frames("one_step")
    arm = df[["task", "model", "transitions", "arm_r2_x", "arm_r2_y", "arm_r2_z"]]
    cube = df.dropna(subset=["object_r2_x"])[["task", "model", "object_r2_x", "object_r2_y", "object_r2_z",
                                               "contact_share", "object_mse_mm2_in_contact", "object_mse_mm2_free"]]
    return arm.reset_index(drop=True), cube.reset_index(drop=True)


def hybrid_table(res: ContactResults) -> pd.DataFrame:
    """``contact_hybrid``: every (env, model, sync mode, N) on the compiled path; N = 1 (the pure simulator)
    listed once per model and mode so each block reads on its own."""
    df = res.frames("hybrid")
    df = df[df.path == "compiled"]
    rows = []
    for (task, model, mode), g in df[df.sync_interval > 1].groupby(["task", "model", "sync_mode"], sort=False):
        base = df[(df.task == task) & (df.sync_interval == 1)]
        for _, r in pd.concat([base, g]).iterrows():
            rows.append({"env": ENV_NAMES[task], "controller": CONTROLLER_NAMES[task], "model": model, "sync_mode": mode,
                         "sync_interval": int(r.sync_interval), "episodes": int(r.episodes),
                         "any_time_success": r.any_time_success, "final_state_success": r.final_state_success,
                         "simulator_any_time_success": r.simulator_any_time_success,
                         "simulator_final_state_success": r.simulator_final_state_success, "speedup": r.speedup})
    return pd.DataFrame(rows)


def faithful_table(res: ContactResults) -> pd.DataFrame:
    """Speedups of the paper-faithful path (batch-1 torch calls, reset sync) beside the compiled path's."""
    df = res.frames("hybrid")
    f = df[df.path == "paper-faithful"][["task", "model", "sync_interval", "episodes", "seconds", "speedup"]]
    c = df[(df.path == "compiled") & (df.sync_mode == "reset")][["task", "model", "sync_interval", "speedup"]]
    return f.merge(c, on=["task", "model", "sync_interval"], suffixes=("_faithful", "_compiled")).rename(
        columns={"seconds": "faithful_seconds"})


def keeps_up_to(table: pd.DataFrame, tolerance: float = 0.05) -> pd.DataFrame:
    """Per (env, model, sync mode): the largest N of the grid up to which the simulator's final-state success
    stays at least the pure simulator's minus ``tolerance`` at every N (1: not even the smallest hybrid N);
    beside it the largest deviation in either direction up to there (teleporting places the simulator at
    imagined states, which can also raise its success: a different process, not a faithful estimate)."""
    rows = []
    for (env, model, mode), g in table.groupby(["env", "model", "sync_mode"], sort=False):
        base = float(g[g.sync_interval == 1].simulator_final_state_success.iloc[0])
        n_max, deviation = 1, 0.0
        for _, r in g[g.sync_interval > 1].sort_values("sync_interval").iterrows():
            if r.simulator_final_state_success < base - tolerance:
                break
            n_max, deviation = int(r.sync_interval), max(deviation, abs(r.simulator_final_state_success - base))
        speed = g[g.sync_interval == n_max].speedup.iloc[0]
        rows.append({"env": env, "model": model, "sync_mode": mode, "simulator_success_n1": base,
                     "keeps_up_to_n": n_max, "largest_deviation_up_to_there": deviation,
                     "speedup_there": float(speed)})
    return pd.DataFrame(rows)


def answer(keeps: pd.DataFrame, table: pd.DataFrame, tolerance: float = 0.05) -> str:
    """The section's one-paragraph answer, from :func:`keeps_up_to` and the benchmark table."""
    push = keeps[keeps.env == ENV_NAMES["push"]]
    if push.empty:
        return "PandaPush was not run in this profile, so this run has no answer on contact."
    best = push.sort_values(["keeps_up_to_n", "speedup_there"], ascending=False).iloc[0]
    parts = [f"{r.model} / {r.sync_mode}: N = {r.keeps_up_to_n}" for r in push.itertuples()]
    reach = keeps[keeps.env == ENV_NAMES["reach"]]
    reach_text = (f" On PandaReach (no contact) the same families keep it up to N = {int(reach.keeps_up_to_n.max())} "
                  f"at best." if len(reach) else "")
    if best.keeps_up_to_n == 1:
        head = (f"On PandaPush no world model keeps the simulator's final-state success within {tolerance:g} of the "
                f"pure simulator's ({best.simulator_success_n1:.2f}) at any N > 1 of the grid")
    else:
        head = (f"On PandaPush, hybrid rollout keeps the simulator's final-state success no more than {tolerance:g} "
                f"below the pure simulator's ({best.simulator_success_n1:.2f}) up to N = {best.keeps_up_to_n}, with the "
                f"{best.model} model and {best.sync_mode} sync ({best.speedup_there:.2f}x on the compiled path)")
    hybrid_ns = sorted(int(n) for n in table.sync_interval.unique() if n > 1)
    shown = 5 if 5 in hybrid_ns else (hybrid_ns[0] if hybrid_ns else 1)
    reset = table[(table.sync_mode == "reset") & (table.sync_interval == shown)]
    reset_text = ""
    if len(reset) and (reset.sync_interval > 1).all():
        by_env = reset.groupby("env").simulator_final_state_success.max()
        reset_text = (f" With reset sync the simulator executes only one action in N, so within the horizon it falls "
                      f"short: at N = {shown} its final-state success is at best "
                      + ", ".join(f"{v:.2f} on {e}" for e, v in by_env.items()) + ". Teleport sync keeps the simulator "
                      "moving, but it places the simulator at imagined states, a different process from the pure "
                      "simulator's (it can even raise its success).")
    return head + "; per model and sync mode: " + ", ".join(parts) + "." + reach_text + reset_text
