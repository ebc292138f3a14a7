"""One function per figure, one style. Every function returns a matplotlib Figure; the notebooks hand it
to :func:`hr.report.page.figure`, which saves the PNG and shows it."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg", force=False)  # headless unless a notebook frontend already chose a backend
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import seaborn as sns  # noqa: E402

from ..envs import SUCCESS_THRESHOLD  # noqa: E402

STYLE = {"figure.dpi": 110, "savefig.dpi": 110, "axes.grid": True, "grid.alpha": 0.3, "font.size": 9}
CONTROLLER_COLORS = {"ppo": "#1f77b4", "sac": "#ff7f0e", "grpo": "#2ca02c", "grpo_untrained": "#7f7f7f"}
plt.rcParams.update(STYLE)


def sweep_heatmaps(table: pd.DataFrame, algo: str, x: str, y: str = "learning_rate",
                   facet: str = "gamma") -> plt.Figure:
    """Success rate and mean reward over a sweep grid: one row of panels per metric, one column per gamma."""
    facets = sorted(table[facet].unique())
    fig, axes = plt.subplots(2, len(facets), figsize=(3.6 * len(facets) + 0.6, 5.6), squeeze=False)
    for col, fval in enumerate(facets):
        sub = table[table[facet] == fval]
        for row, (metric, cmap, fmt) in enumerate(
                [("success_rate", "viridis", ".2f"), ("reward_mean", "magma", ".1f")]):
            grid = sub.pivot_table(index=y, columns=x, values=metric)
            ax = axes[row, col]
            sns.heatmap(grid, annot=True, fmt=fmt, cmap=cmap, cbar=True, ax=ax,
                        vmin=0 if metric == "success_rate" else None, vmax=1 if metric == "success_rate" else None)
            ax.set_title(f"{algo.upper()} {metric}, {facet} = {fval:g}")
            ax.set_yticklabels([f"{float(t.get_text()):g}" for t in ax.get_yticklabels()], rotation=0)
    fig.tight_layout()
    return fig


def checkpoint_curves(table: pd.DataFrame) -> plt.Figure:
    """Checkpoint success rate and reward against training steps, one line per (controller, seed): the
    selected seed solid, the others dashed and pale; the kept checkpoint of the selected seed circled."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    if "seed" not in table:
        table = table.assign(seed=0, selected=True)
    for (name, seed), sub in table.groupby(["controller", "seed"]):
        color = CONTROLLER_COLORS.get(name)
        chosen = bool(sub["selected"].iloc[0])
        style = dict(marker="o", ms=3, color=color, ls="-" if chosen else "--", alpha=1.0 if chosen else 0.45,
                     label=f"{name} (seed {seed}, selected)" if chosen else None)
        axes[0].plot(sub["timesteps"], sub["success_rate"], **style)
        axes[1].plot(sub["timesteps"], sub["reward_mean"], **style)
        if chosen:
            kept = sub[sub["kept"].astype(bool)].tail(1)
            axes[0].scatter(kept["timesteps"], kept["success_rate"], s=80, facecolors="none", edgecolors=color)
    axes[0].set(xlabel="training steps", ylabel="checkpoint success rate", ylim=(-0.05, 1.05))
    axes[1].set(xlabel="training steps", ylabel="checkpoint mean reward")
    axes[0].plot([], [], color="grey", ls="--", alpha=0.45, label="other seeds")
    fig.legend(loc="lower center", ncol=4, fontsize=8, bbox_to_anchor=(0.5, -0.02))
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    return fig


def evaluation_bars(table: pd.DataFrame, paper: pd.DataFrame | None = None) -> plt.Figure:
    """Success rate and mean reward per controller and mode, this run beside the paper."""
    labels = [f"{c} {m}" for c, m in zip(table["controller"], table["mode"])]  # one line each, slanted
    xs = np.arange(len(table))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, metric, err in ((axes[0], "success_rate", None), (axes[1], "reward_mean", "reward_std")):
        ax.bar(xs - 0.2, table[metric], 0.4, yerr=table[err] if err else None, label="this run",
               color=[CONTROLLER_COLORS.get(c, "#999") for c in table["controller"]], capsize=3)
        if paper is not None and metric in paper:
            ref = table.merge(paper, on=["controller", "mode"], how="left", suffixes=("", "_paper"))
            col = f"{metric}_paper" if f"{metric}_paper" in ref else metric
            ax.bar(xs + 0.2, ref[col], 0.4, label="paper", color="none", edgecolor="k", hatch="//")
        ax.set_xticks(xs, labels, fontsize=7.5, rotation=30, ha="right", rotation_mode="anchor")
        ax.set_ylabel(metric)
    axes[0].set_ylim(0, 1.05)
    handles, names = axes[0].get_legend_handles_labels()
    fig.tight_layout()
    fig.legend(handles, names, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=2, fontsize=8, frameon=False)
    return fig


def penalty_probe(table: pd.DataFrame) -> plt.Figure:
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for actor, sub in table.groupby("actor"):
        axes[0].plot(sub["action_penalty"], sub["success_rate"], marker="o", label=f"{actor} actor")
        axes[1].plot(sub["action_penalty"], sub["reward_mean"], marker="o", label=f"{actor} actor")
    for ax, lab in zip(axes, ("success rate", "mean reward")):
        ax.set(xscale="symlog", xlabel="action penalty lambda (eq. 5)", ylabel=lab)
        ax.set_xscale("symlog", linthresh=0.01)
    axes[0].legend()
    fig.tight_layout()
    return fig


def world_model_loss(history: pd.DataFrame) -> plt.Figure:
    fig, ax = plt.subplots(figsize=(6.5, 3.4))
    for name, sub in history.groupby("controller"):
        color = CONTROLLER_COLORS.get(name)
        ax.plot(sub["epoch"], sub["train_mse"], color=color, label=f"{name} train")
        ax.plot(sub["epoch"], sub["validation_mse"], color=color, ls="--", label=f"{name} validation")
    ax.set(xlabel="epoch", ylabel="MSE (m²)", yscale="log")
    ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    return fig


def one_step_scatter(df: pd.DataFrame, controller: str, delta_filter: float) -> plt.Figure:
    """Predicted vs actual delta per axis, the diagonal, filtered-out transitions in grey (Figures 3-5)."""
    keep = np.linalg.norm(df[["dx", "dy", "dz"]].to_numpy(), axis=1) >= delta_filter
    fig, axes = plt.subplots(1, 3, figsize=(10.5, 3.4))
    for ax, axis in zip(axes, "xyz"):
        true, pred = df[f"d{axis}"], df[f"pred_d{axis}"]
        ax.scatter(true[~keep], pred[~keep], s=4, color="#bbb", label=f"|delta| < {delta_filter:g} m")
        ax.scatter(true[keep], pred[keep], s=4, color=CONTROLLER_COLORS.get(controller), label="kept")
        lo, hi = float(min(true.min(), pred.min())), float(max(true.max(), pred.max()))
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.set(xlabel=f"actual d{axis} (m)", ylabel=f"predicted d{axis} (m)", title=f"{controller.upper()} {axis}")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def imagination_bars(table: pd.DataFrame, horizon: int) -> plt.Figure:
    """Initial vs final goal distance (imagined and replayed on the simulator) at one horizon (Figures 6-8)."""
    sub = table[table["horizon"] == horizon]
    xs = np.arange(len(sub))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
    axes[0].bar(xs - 0.27, sub["initial_distance"], 0.27, label="initial", color="#999")
    axes[0].bar(xs, sub["final_distance"], 0.27, label="final (imagined state)",
                color=[CONTROLLER_COLORS.get(c) for c in sub["controller"]])
    axes[0].bar(xs + 0.27, sub["simulator_final_distance"], 0.27, label="final (simulator replay)", color="none",
                edgecolor="k", hatch="//")
    axes[0].set_yscale("log")
    axes[0].axhline(SUCCESS_THRESHOLD, color="r", lw=0.8, ls=":")
    axes[0].set_xticks(xs, sub["controller"])
    axes[0].set(ylabel="mean goal distance (m)", title=f"imagination-only, H = {horizon}")
    axes[0].legend(fontsize=7)
    axes[1].bar(xs - 0.2, sub["success_rate"], 0.4, label="imagined state",
                color=[CONTROLLER_COLORS.get(c) for c in sub["controller"]])
    axes[1].bar(xs + 0.2, sub["simulator_success_rate"], 0.4, label="simulator replay", color="none",
                edgecolor="k", hatch="//")
    axes[1].set_xticks(xs, sub["controller"])
    axes[1].set(ylabel="success rate (final state)", ylim=(0, 1.05))
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    return fig


def drift_curve(drift: pd.DataFrame, controller: str) -> plt.Figure:
    """Step count vs Euclidean drift, mean +- std, with the 0.05 m and 0.10 m lines (Figures 9-11)."""
    sub = drift[drift["controller"] == controller]
    color = CONTROLLER_COLORS.get(controller)
    fig, ax = plt.subplots(figsize=(6, 3.4))
    ax.plot(sub["step"], sub["drift_mean"], color=color, marker="o", ms=3, label="mean drift")
    ax.fill_between(sub["step"], (sub["drift_mean"] - sub["drift_std"]).clip(lower=0),
                    sub["drift_mean"] + sub["drift_std"], color=color, alpha=0.2, label="± std")
    for th, ls in ((0.05, ":"), (0.10, "--")):
        ax.axhline(th, color="r", lw=0.8, ls=ls, label=f"{th:.2f} m")
    ax.set(xlabel="step", ylabel="drift (m)", title=f"{controller.upper()} world model drift")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def runtime_vs_interval(runtime: pd.DataFrame) -> plt.Figure:
    """Figure 12: rollout runtime against N, one panel per controller, one line per T (mean +- std)."""
    names = list(dict.fromkeys(runtime["controller"]))
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.4), squeeze=False, sharey=False)
    for ax, name in zip(axes[0], names):
        for horizon, sub in runtime[runtime.controller == name].groupby("horizon"):
            ax.errorbar(sub["sync_interval"], sub["runtime_ms_mean"], yerr=sub["runtime_ms_std"], marker="o", ms=3,
                        capsize=2, label=f"T = {horizon}")
        ax.set(xlabel="sync interval N", ylabel="runtime (ms)", title=name.upper(), yscale="log")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def success_vs_interval(success: pd.DataFrame, horizon: int) -> plt.Figure:
    """Figure 13: any-time and final-state success against N at one T."""
    sub = success[success.horizon == horizon]
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    for name, s in sub.groupby("controller", sort=False):
        color = CONTROLLER_COLORS.get(name)
        ax.plot(s["sync_interval"], s["any_time_success"], marker="o", color=color, label=f"{name} any-time")
        ax.plot(s["sync_interval"], s["final_state_success"], marker="s", ls="--", color=color,
                label=f"{name} final-state")
    ax.set(xlabel="sync interval N", ylabel="success rate (observed state)", ylim=(-0.03, 1.03),
           title=f"success against N, T = {horizon}")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return fig


def runtime_vs_success(runtime: pd.DataFrame, success: pd.DataFrame, controller: str) -> plt.Figure:
    """Figures 14-16: speedup against success for one controller, every T, points labelled by N."""
    r = runtime[runtime.controller == controller]
    s = success[success.controller == controller]
    m = r.merge(s, on=["controller", "horizon", "sync_interval"])
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, metric in zip(axes, ("any_time_success", "final_state_success")):
        for horizon, sub in m.groupby("horizon"):
            ax.plot(sub["speedup"], sub[metric], marker="o", label=f"T = {horizon}")
            for _, row in sub.iterrows():
                ax.annotate(f"{int(row.sync_interval)}", (row.speedup, row[metric]), fontsize=6,
                            textcoords="offset points", xytext=(2, 2))
        ax.set(xlabel="speedup vs N = 1", ylabel=metric.replace("_", " "), ylim=(-0.03, 1.03),
               title=f"{controller.upper()}: {metric.replace('_', ' ')} (labels: N)")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def frame_skip_comparison(frame_skip: pd.DataFrame) -> plt.Figure:
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
    for name, s in frame_skip.groupby("controller", sort=False):
        color = CONTROLLER_COLORS.get(name)
        axes[0].plot(s["frame_skip"], s["any_time_success"], marker="o", color=color, label=name)
        axes[1].plot(s["frame_skip"], s["speedup"], marker="o", color=color, label=name)
    axes[0].set(xlabel="frame skip k (action repeat)", ylabel="any-time success", ylim=(-0.03, 1.03))
    axes[1].set(xlabel="frame skip k (action repeat)", ylabel="speedup vs k = 1")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return fig


PATH_STYLES = {"paper": ("o", "-"), "compiled": ("s", "-"), "batched": ("^", "-")}


def engine_speedup(speedup: pd.DataFrame) -> plt.Figure:
    """Speedup against N per path (solid, measured; dotted, implied by the component costs), one panel
    per controller, and the ideal N (simulator calls cut N-fold, everything else free)."""
    names = list(dict.fromkeys(speedup["controller"]))
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.6), squeeze=False, sharey=True)
    for ax, name in zip(axes[0], names):
        sub = speedup[speedup.controller == name]
        n = np.array(sorted(sub.sync_interval.unique()))
        ax.plot(n, n, color="0.6", ls="--", lw=1, label="ideal: N")
        for path, s in sub.groupby("path", sort=False):
            marker, _ = PATH_STYLES.get(path, ("o", "-"))
            label = f"{path} (B = {int(s.batch.iloc[0])})" if path == "batched" else path
            line, = ax.plot(s.sync_interval, s.speedup, marker=marker, ms=4, label=label)
            ax.plot(s.sync_interval, s.implied_speedup, ls=":", color=line.get_color(), lw=1.2)
        ax.set(xscale="log", yscale="log", xlabel="sync interval N", title=name.upper())
        ax.set_ylabel("speedup vs the path's own N = 1")
    axes[0][0].legend(fontsize=7, title="solid: measured, dotted: implied", title_fontsize=7)
    fig.tight_layout()
    return fig


def engine_throughput(speedup: pd.DataFrame) -> plt.Figure:
    """Environment steps per second against N, per path and controller."""
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    for (name, path), s in speedup.groupby(["controller", "path"], sort=False):
        marker, _ = PATH_STYLES.get(path, ("o", "-"))
        ax.plot(s.sync_interval, s.env_steps_per_s, marker=marker, ms=4, color=CONTROLLER_COLORS.get(name),
                ls={"paper": ":", "compiled": "--", "batched": "-"}.get(path, "-"), label=f"{name} {path}")
    ax.set(xscale="log", yscale="log", xlabel="sync interval N", ylabel="env-steps per second (one core)",
           title="throughput")
    ax.legend(fontsize=6, ncol=3)
    fig.tight_layout()
    return fig


def framework_diagram() -> plt.Figure:
    """Figure 1: the hybrid rollout framework, drawn: the policy acts, the world model predicts the
    intermediate states, the simulator runs every N-th step and corrects the drift."""
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

    fig, ax = plt.subplots(figsize=(8.0, 4.0))
    ax.set(xlim=(0, 10), ylim=(0, 5.2))
    ax.axis("off")
    boxes = {"policy": (0.4, 2.0, "Policy\n(PPO / SAC / GRPO)\nobservation -> action"),
             "model": (4.0, 3.3, "World model f\ns + f(s, a)\n(steps t mod N != 0)"),
             "sim": (4.0, 0.5, "Physics simulator\nPyBullet PandaReach\n(steps t mod N == 0)"),
             "state": (7.6, 2.0, "Observation\nposition, velocity,\ngoal (unchanged)")}
    for x, y, text in boxes.values():
        ax.add_patch(FancyBboxPatch((x, y), 2.1, 1.2, boxstyle="round,pad=0.08", fc="#eef3fb", ec="#1f4e8c"))
        ax.text(x + 1.05, y + 0.6, text, ha="center", va="center", fontsize=8)

    def arrow(a, b, text="", color="#333333", style="-|>", rad=0.0):
        ax.add_patch(FancyArrowPatch(a, b, arrowstyle=style, mutation_scale=12, color=color,
                                     connectionstyle=f"arc3,rad={rad}", lw=1.3))
        if text:
            ax.text((a[0] + b[0]) / 2, (a[1] + b[1]) / 2 + 0.18, text, ha="center", fontsize=7, color=color)

    arrow((2.6, 2.9), (3.95, 3.8), "action a_t")
    arrow((2.6, 2.3), (3.95, 1.1), "action a_t")
    arrow((6.2, 3.8), (7.55, 2.9), "imagined s_{t+1}", color="#2ca02c")
    arrow((6.2, 1.1), (7.55, 2.3), "real s_{t+1}", color="#d62728")
    arrow((5.05, 1.75), (5.05, 3.25), "", color="#d62728")
    ax.text(5.2, 2.45, "correction every N-th step:\nthe model restarts from\nthe simulator's state",
            fontsize=7, color="#d62728", ha="left", va="center")
    arrow((8.65, 3.25), (1.45, 3.25), "", color="#555555", rad=0.45)
    ax.text(5.05, 4.85, "next observation -> policy", fontsize=7, color="#555555", ha="center")
    ax.set_title("Figure 1: hybrid rollout: the policy acts, the world model predicts, the simulator corrects")
    fig.tight_layout()
    return fig


def sync_timeline(record, sync_interval: int, controller: str) -> plt.Figure:
    """Figure 2 from a real rollout: which steps are real, the observed (imagined or real) and the
    simulator's goal distance, and the correction at each real step."""
    t = np.arange(len(record.real) + 1)
    observed = np.linalg.norm(record.observed - record.goal, axis=1)
    simulator = np.linalg.norm(record.simulator - record.goal, axis=1)
    fig, (ax, strip) = plt.subplots(2, 1, figsize=(8.5, 3.8), sharex=True, gridspec_kw={"height_ratios": [4, 0.6]})
    ax.plot(t, observed, color="#2ca02c", lw=1.4, label="observed state (model between real steps)")
    ax.step(t, simulator, where="post", color="#d62728", lw=1.0, ls="--", label="simulator state")
    real_t = np.flatnonzero(record.real)
    ax.vlines(real_t + 1, np.minimum(observed[real_t], observed[real_t + 1]),
              np.maximum(observed[real_t], observed[real_t + 1]), color="#d62728", lw=2.2, alpha=0.5,
              label="correction at a real step")
    ax.axhline(SUCCESS_THRESHOLD, color="0.5", ls=":", lw=1, label=f"success radius {SUCCESS_THRESHOLD:g} m")
    ax.set(ylabel="distance to goal (m)", yscale="log",
           title=f"Figure 2: hybrid rollout with periodic synchronization, {controller.upper()}, N = {sync_interval}")
    strip.imshow(record.real[None, :].astype(float), aspect="auto", cmap="RdYlGn_r", vmin=0, vmax=1,
                 extent=(-0.5, len(record.real) - 0.5, 0, 1))
    strip.set(yticks=[], xlabel="step t (red: simulator step, t mod N == 0; green: world-model step)")
    fig.tight_layout()
    fig.legend(*ax.get_legend_handles_labels(), loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=4, fontsize=7,
               frameon=False)  # below the figure: inside, it covered the lines
    return fig


def trajectory_paths(records: dict, controller: str) -> plt.Figure:
    """End-effector paths (x-y) for each N against the goal: observed state solid, simulator dashed.
    ``records``: {N: [HybridRecord, ...]}."""
    intervals = sorted(records)
    fig, axes = plt.subplots(1, len(intervals), figsize=(3.6 * len(intervals), 3.5), squeeze=False)
    for ax, n in zip(axes[0], intervals):
        for i, rec in enumerate(records[n]):
            color = plt.cm.tab10(i % 10)
            ax.plot(rec.observed[:, 0], rec.observed[:, 1], color=color, lw=1.2)
            ax.plot(rec.simulator[:, 0], rec.simulator[:, 1], color=color, lw=1.0, ls="--")
            ax.plot(*rec.observed[0, :2], "o", color=color, ms=4)
            ax.plot(*rec.goal[:2], "*", color=color, ms=11, mec="k", mew=0.5)
        ax.set(title=f"{controller.upper()}, N = {n}", xlabel="x (m)", ylabel="y (m)")
        span = np.concatenate([np.concatenate([r.observed[:, :2], r.simulator[:, :2]]) for r in records[n]])
        if np.abs(span).max() > 1.0:  # a diverged imagined path: show the workspace, say it is clipped
            ax.set(xlim=(-0.4, 0.4), ylim=(-0.4, 0.4))
            ax.text(0.02, 0.02, "observed path leaves the workspace (clipped)", transform=ax.transAxes, fontsize=6)
    axes[0][0].plot([], [], "k-", label="observed state")
    axes[0][0].plot([], [], "k--", label="simulator state")
    axes[0][0].plot([], [], "k*", label="goal")
    axes[0][0].legend(fontsize=6)
    fig.tight_layout()
    return fig


def final_distance_distribution(success: pd.DataFrame, horizon: int) -> plt.Figure:
    """The final-distance distribution per N and controller (observed state, log scale)."""
    sub = success[success.horizon == horizon]
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    sns.boxplot(data=sub, x="sync_interval", y="final_distance", hue="controller", ax=ax, fliersize=2,
                palette=CONTROLLER_COLORS)
    ax.axhline(SUCCESS_THRESHOLD, color="0.4", ls=":", lw=1)
    ax.set(yscale="log", xlabel="sync interval N", ylabel="final distance to goal (m, observed state)",
           title=f"final-distance distribution per N, T = {horizon}")
    fig.tight_layout()
    return fig


def fidelity_frontier(table: pd.DataFrame, goal_speedup: float, tolerance: float) -> plt.Figure:
    """Speedup against final-state success (left) and against its error from the simulator's (right),
    per controller: the paper's schedule (fixed N, reset, paper model) as a line, every other
    configuration as a marker; the goal region shaded on the right."""
    names = list(dict.fromkeys(table["controller"]))
    fig, axes = plt.subplots(len(names), 2, figsize=(10, 3.1 * len(names)), squeeze=False)
    styles = {("fixed", "reset", "paper"): ("o", "-", "paper: fixed N, reset"),
              ("fixed", "teleport", "paper"): ("s", "", "fixed N, teleport"),
              ("fixed", "reset", "markov"): ("^", "", "fixed N, reset, Markov model"),
              ("fixed", "teleport", "markov"): ("v", "", "fixed N, teleport, Markov model"),
              ("adaptive", "reset", "ensemble"): ("D", "", "adaptive tau, reset, ensemble"),
              ("adaptive", "teleport", "ensemble"): ("P", "", "adaptive tau, teleport, ensemble")}
    for row, name in enumerate(names):
        sub = table[table.controller == name]
        sim = sub[sub.sync_interval == 1].iloc[0]
        for (schedule, mode, model), (marker, ls, lab) in styles.items():
            s = sub[(sub.schedule == schedule) & (sub["mode"] == mode) & (sub.model == model)]
            if schedule == "fixed":
                s = pd.concat([sub[(sub.sync_interval == 1) & (sub.schedule == "fixed")], s]).sort_values("speedup")
            if not len(s):
                continue
            for ax, col in zip(axes[row], ("final_state_success", "final_state_error")):
                ax.plot(s.speedup, s[col], marker=marker, ls=ls or "none", ms=5, label=lab)
        axes[row][0].axhline(sim.final_state_success, color="0.4", ls=":", lw=1, label="pure simulator")
        axes[row][0].set(xscale="log", xlabel="speedup (fast engine, measured)", ylabel="final-state success",
                         title=f"{name.upper()}: final-state success", ylim=(-0.03, 1.03))
        top = max(sub.final_state_error.max() * 1.05, 0.1)
        axes[row][1].axvspan(goal_speedup, max(sub.speedup.max() * 1.1, goal_speedup * 1.2), ymax=tolerance / top,
                             color="#2ca02c", alpha=0.12, label=f"goal: >= {goal_speedup:g}x, error <= {tolerance:g}")
        axes[row][1].set(xscale="log", xlabel="speedup (fast engine, measured)",
                         ylabel="|final-state success - simulator's|", title=f"{name.upper()}: fidelity",
                         ylim=(0, max(sub.final_state_error.max() * 1.05, 0.1)))
    handles, names = [], []
    for ax in (axes[0][0], axes[0][1]):  # one legend for both columns, below the figure (inside it hid points)
        for h, n in zip(*ax.get_legend_handles_labels()):
            if n not in names:
                handles.append(h)
                names.append(n)
    fig.tight_layout()
    fig.legend(handles, names, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=4, fontsize=7, frameon=False)
    return fig


def hybrid_training_curves(curves: pd.DataFrame, algo: str, target: float) -> plt.Figure:
    """Pure-simulator success of every run against simulator steps and against wall seconds (evaluations
    left out), one colour per sync interval N; ``target`` the success line."""
    sub = curves[curves.algo == algo]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    palette = dict(zip(sorted(sub.sync_interval.unique()), sns.color_palette("viridis", sub.sync_interval.nunique())))
    for (n, model, seed), c in sub.groupby(["sync_interval", "model", "seed"]):
        label = f"N = {n}" + ("" if n == 1 else f", {model}") + f", seed {seed}"
        ls = "-" if model in ("none", "position_velocity") else "--"
        for ax, x in zip(axes, ("simulator_steps", "wall_s")):
            ax.plot(c[x], c.success, marker="o", ms=3, ls=ls, color=palette[n], label=label)
    for ax, x in zip(axes, ("simulator steps", "training wall time (s, evaluations left out)")):
        ax.axhline(target, color="0.5", ls=":", lw=1)
        ax.set_xlabel(x)
    axes[0].set_ylabel("pure-simulator success")
    axes[1].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"{algo.upper()} trained in the hybrid environment")
    fig.tight_layout()
    return fig


def contact_drift(drift: pd.DataFrame, leave: pd.DataFrame, leave_m: float) -> plt.Figure:
    """Open-loop drift of the arm and the cube per world-model family (PandaPush), and the step at which the
    imagined cube first lies ``leave_m`` from the real one (episodes that never leave at the right)."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    push = drift[drift.task == "push"]
    for model, g in push.groupby("model", sort=False):
        axes[0].plot(g.step, g.arm_drift_mean, marker="o", ms=3, label=model)
        axes[1].plot(g.step, g.object_drift_mean, marker="o", ms=3, label=model)
    axes[1].axhline(leave_m, color="0.5", ls=":", lw=1)
    axes[0].set(xlabel="imagined step", ylabel="arm drift (m)", title="arm")
    axes[1].set(xlabel="imagined step", ylabel="cube drift (m)", title="cube", yscale="log")
    horizon = int(push.step.max()) if len(push) else 1
    for model, g in leave.groupby("model", sort=False):
        steps = g.leaves_at_step.fillna(horizon + 1)
        axes[2].hist(steps, bins=np.arange(0.5, horizon + 2.5), histtype="step", lw=1.5, label=model)
    axes[2].set(xlabel=f"step where the imagined cube leaves the real one (> {leave_m:g} m; {horizon + 1}: never)",
                ylabel="episodes")
    for ax in axes:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def contact_success(table: pd.DataFrame) -> plt.Figure:
    """The hybrid rollout's own final-state success estimate against N per world-model family and sync mode,
    one panel per task, the pure simulator's (N = 1, the same episodes) as a band of the tolerance."""
    envs = list(table.env.unique())
    fig, axes = plt.subplots(1, len(envs), figsize=(6 * len(envs), 3.8), squeeze=False)
    for ax, env in zip(axes[0], envs):
        sub = table[table.env == env]
        truth = float(sub.pure_simulator_final_state_success.iloc[0])
        ax.axhspan(truth - 0.05, truth + 0.05, color="0.9", label="pure simulator +- 0.05")
        for (model, mode), g in sub.groupby(["model", "sync_mode"], sort=False):
            ax.plot(g.sync_interval, g.final_state_success, marker="o", ms=3,
                    ls="-" if mode == "reset" else "--", label=f"{model}, {mode}")
        ax.set(xscale="log", xlabel="sync interval N", ylabel="final-state success (hybrid estimate)", title=env,
               ylim=(-0.05, 1.05))
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def contact_frontier(table: pd.DataFrame, decision: pd.DataFrame, tolerance: float = 0.05) -> plt.Figure:
    """PandaPush on the selection episodes: the speedup (CPU seconds) against the final-state error of every
    configuration with N > 1, the high end of its 95% interval as a bar, colour by family, marker by schedule
    (fixed, teleport: circle; fixed, reset: x; contact schedules: triangles); the margin and the 3x bar dashed,
    the decided configuration (fresh episodes) as a star."""
    fig, ax = plt.subplots(figsize=(8, 4.6))
    push = table[(table.env == "PandaPush-v3") & (table.sync_interval > 1)]
    colours = {m: f"C{i}" for i, m in enumerate(push.model.unique())}
    for (model, mode, schedule), g in push.groupby(["model", "sync_mode", "schedule"], sort=False):
        marker = "x" if mode == "reset" else "o" if schedule == "fixed" else "^" if schedule.endswith("3") else "v"
        ax.errorbar(g.speedup, g.final_state_error, yerr=[np.zeros(len(g)), g.final_state_error_high - g.final_state_error],
                    fmt=marker, color=colours[model], ms=5, lw=0.6, capsize=0, alpha=0.8,
                    label=f"{model}, {mode}, {schedule}")
    if len(decision):
        d = decision.iloc[0]
        ax.errorbar([d.speedup], [d.final_state_error], yerr=[[0], [d.final_state_error_high - d.final_state_error]],
                    fmt="*", color="k", ms=14, label=f"decided ({int(d.episodes)} fresh episodes)")
    ax.axhline(tolerance, color="0.4", ls="--", lw=1)
    ax.axvline(3.0, color="0.4", ls=":", lw=1)
    ax.set(xscale="log", xlabel="speedup (CPU seconds per episode, N = 1 over the configuration)",
           ylabel="final-state error (to the interval's high end)", title="PandaPush: speed against fidelity")
    ax.legend(fontsize=6, ncol=2, loc="upper left")
    fig.tight_layout()
    return fig


def simulators_speedup(speed: pd.DataFrame, costs: pd.DataFrame, horizon: int) -> plt.Figure:
    """Section 10, the two simulators side by side: left, the measured speedup against N (points; colour by task,
    marker by path and sync mode) and the cost model's (dashed, from each path's measured components); right,
    the speedup against the simulator-to-model cost ratio (the simulator's step over an imagined step's policy and
    world-model calls), the cost model's curve for each N (its policy share the rows' median) and the measured
    points at their own ratio."""
    from ..cost_model import implied_speedup

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4.2))
    studies = list(speed[["task", "controller"]].drop_duplicates().itertuples(index=False, name=None))
    colours = {t: f"C{i}" for i, t in enumerate(studies)}
    markers = {("batched", "reset"): "o", ("batched", "teleport"): "^", ("paper-faithful", "reset"): "s"}
    for (task, ctrl, path, mode), g in speed.groupby(["task", "controller", "path", "sync_mode"], sort=False):
        g = g.sort_values("sync_interval")
        label = f"{task}{'' if ctrl == 'scripted' else ' (SAC + HER)'}, {path}, {mode}"
        colour = colours[(task, ctrl)]
        left.plot(g.sync_interval, g.speedup, markers[(path, mode)], color=colour, ms=5, label=label)
        left.plot(g.sync_interval, g.implied_speedup, "--", color=colour, lw=0.7, alpha=0.7)
        c = costs[(costs.task == task) & (costs.controller == ctrl) & (costs.path == path)].iloc[0]
        right.plot([c.simulator_to_model_ratio] * len(g), g.speedup, markers[(path, mode)], color=colour, ms=5,
                   alpha=0.8)
    share = float((costs.policy_ms / (costs.policy_ms + costs.world_model_ms)).median())
    ratios = np.logspace(0, 3.3, 60)
    for n in sorted(speed.sync_interval.unique()):
        if n == 1:
            continue
        curve = [implied_speedup({"policy_ms": share, "world_model_ms": 1 - share, "simulator_ms": r}, horizon, int(n))
                 for r in ratios]
        right.plot(ratios, curve, "-", color="0.5", lw=0.8)
        right.annotate(f"N = {n}", (ratios[-1], curve[-1]), fontsize=6, color="0.3", ha="right", va="bottom")
    left.set(xscale="log", yscale="log", xlabel="sync interval N", ylabel="speedup (CPU seconds, N = 1 over N)",
             title="measured (points) and the cost model (dashed)")
    right.set(xscale="log", yscale="log", xlabel="simulator step / (policy + world-model call)",
              ylabel="speedup", title="where it pays: the cost model's curves, measured points")
    left.legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    return fig
