"""Matplotlib figures. Functions take ``ax=None`` (or a figure) and return the handles.

Figures are ``matplotlib.figure.Figure`` objects built without pyplot, so importing this
module selects no backend and touches no global state; ``save`` writes PNG through Agg.
Show one interactively with ``matplotlib.pyplot.figure(FigureManager)`` or in a notebook
by displaying the returned figure.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from fxt_jax.analysis.initial_states import norms as row_norms
from fxt_jax.sim.metrics import Status

BEST_LEGEND_POINTS = 5000  # above this many points a legend goes in a fixed place


def _alive_mask(traj, values):
    """``values`` with samples after a divergence set to NaN (so they are not drawn)."""
    values = np.array(values, dtype=float)
    dead = ~np.asarray(traj.alive)
    values[dead] = np.nan
    return values


def plot_signal(traj, key, index=None, ax=None, label=None, **style):
    """Plot one stored signal of a trajectory (``x``, ``u``, ``chi_hat``, ...) against t."""
    if ax is None:
        ax = Figure(figsize=(6, 3.2)).subplots()
    values = np.asarray(getattr(traj, key))
    if index is not None:
        values = values[:, index]
    (line,) = ax.plot(np.asarray(traj.t), _alive_mask(traj, values), label=label, **style)
    return ax, line


def _controller_panels(traj, axes, n: int) -> None:
    """The controller's own states in two panels: chi_hat and Psi_hat for the paper's laws,
    the stored signals of a baseline (``Trajectory.signals``) otherwise."""
    if "chi_hat" in traj.signals:
        plot_signal(traj, "chi_hat", ax=axes[0], color="C4")
        axes[0].set_ylabel(r"$\hat\chi$")
        for i in range(n):
            plot_signal(traj, "psi_hat", i, ax=axes[1], label=rf"$\hat\Psi_{i + 1}$")
        axes[1].set_ylabel(r"observer $\hat\Psi$")
        axes[1].legend(fontsize=8, loc="upper right")
        return
    for ax, key in zip(axes, sorted(traj.signals)):
        values = np.asarray(traj.signals[key])
        columns = values.reshape(values.shape[0], -1)
        for i in range(columns.shape[1]):
            label = f"{key}_{i + 1}" if columns.shape[1] > 1 else key
            ax.plot(np.asarray(traj.t), _alive_mask(traj, columns[:, i]), label=label)
        ax.set_ylabel(f"controller: {key}")
        ax.legend(fontsize=8, loc="upper right")
    for ax in axes[len(traj.signals) :]:
        ax.set_visible(False)


def trajectory_figure(traj, title: str = "", eps: float = 0.02):
    """Four panels: states with the eps band and settling time, u, and the controller's own
    states (chi_hat and Psi_hat for the paper's laws)."""
    fig = Figure(figsize=(11, 6.5))
    axes = fig.subplots(2, 2, sharex=True)
    n = np.asarray(traj.x).shape[1]
    s = traj.summary
    ax = axes[0, 0]
    for i in range(n):
        plot_signal(traj, "x", i, ax=ax, label=f"$x_{i + 1}$")
    ax.axhspan(-eps, eps, color="0.85", zorder=0, label=f"|x| <= {eps:g}")
    status = Status(int(s.status))
    if status == Status.SETTLED:
        ax.axvline(
            float(s.settling_time),
            color="k",
            ls="--",
            lw=0.8,
            label=f"settled {float(s.settling_time):.2f} s",
        )
    if status == Status.DIVERGED:
        ax.axvline(
            float(s.t_fail), color="r", ls=":", lw=1.2, label=f"diverged at {float(s.t_fail):.3f} s"
        )
    ax.set_ylabel("state")
    ax.legend(fontsize=8, loc="upper right")
    plot_signal(traj, "u", ax=axes[0, 1], color="C3")
    axes[0, 1].set_ylabel("u")
    _controller_panels(traj, axes[1], n)
    for a in axes[1]:
        a.set_xlabel("t [s]")
    for a in axes.flat:
        a.grid(alpha=0.3)
    fig.suptitle(f"{title}  [{status.label.replace('_', ' ')}]".strip())
    fig.tight_layout()
    return fig


def comparison_figure(
    trajs: dict, key: str, index=None, ylabel: str = "", title: str = "", inset=None
):
    """One signal of several labelled trajectories on one axis (the paper's Figs. 2-11).

    ``inset=(t_from, t_to)`` adds a zoom of the tail, as the paper's figures do.
    """
    fig = Figure(figsize=(7, 3.6))
    ax = fig.subplots()
    for label, traj in trajs.items():
        plot_signal(traj, key, index, ax=ax, label=label, lw=1.2)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    if inset is not None:
        sub = ax.inset_axes([0.45, 0.12, 0.3, 0.35])
        for traj in trajs.values():
            t = np.asarray(traj.t)
            sel = (t >= inset[0]) & (t <= inset[1])
            values = np.asarray(getattr(traj, key))
            values = values[:, index] if index is not None else values
            sub.plot(t[sel], _alive_mask(traj, values)[sel], lw=1.0)
        sub.grid(alpha=0.3)
        sub.tick_params(labelsize=7)
    fig.tight_layout()
    return fig


def settling_vs_norm_figure(x0s, runs: dict, t1: float, bound=None):
    """Settling time against ||x0|| for each controller; diverged samples marked at the top.

    ``runs`` maps a label to a batch ``Summary`` (``BatchResult.summary``).
    """
    fig = Figure(figsize=(7.5, 4.2))
    ax = fig.subplots()
    norms = row_norms(x0s)
    for k, (label, res) in enumerate(runs.items()):
        status = np.asarray(res.status)
        ok = status == Status.SETTLED
        ax.scatter(
            norms[ok],
            np.asarray(res.settling_time)[ok],
            s=6,
            alpha=0.6,
            color=f"C{k}",
            label=f"{label}: settled ({ok.sum()})",
        )
        bad = ~ok
        if bad.any():
            ax.scatter(
                norms[bad],
                np.full(bad.sum(), t1 * (1.02 + 0.04 * k)),
                s=10,
                marker="x",
                color=f"C{k}",
                alpha=0.7,
                label=f"{label}: not settled / diverged ({bad.sum()})",
            )
    if bound is not None and bound <= 3 * t1:
        ax.axhline(bound, color="k", ls="--", lw=0.8, label=f"Theorem 1 bound {bound:.3g} s")
    ax.set_xlabel(r"$\|x_0\|$")
    ax.set_ylabel("settling time [s]")
    ax.set_title("settling time against initial-state norm")
    ax.grid(alpha=0.3)
    # matplotlib's "best" legend place is a search over every point drawn (0.4 s at 10^5);
    # the fixed place is clear of the not-settled markers, drawn along the top
    ax.legend(fontsize=8, loc="best" if norms.size <= BEST_LEGEND_POINTS else "center right")
    fig.tight_layout()
    return fig


def region_figure(x0s, runs: dict, t1: float, per_axis: int = 0):
    """Region of attraction: settling time over x0, diverged cells marked.

    With ``per_axis`` > 0 (a regular grid) and n = 2 the panels are heatmaps; otherwise
    scatters. For n > 2 the scatter is the projection on (x_1(0), x_2(0)), labelled so.
    """
    x0s = np.asarray(x0s)
    n = x0s.shape[1]
    per_axis = per_axis if n == 2 else 0
    projected = "" if n == 2 else f" (projection of {n} states)"
    fig = Figure(figsize=(5.2 * len(runs), 4.4))
    axes = fig.subplots(1, len(runs), squeeze=False)
    for ax, (label, res) in zip(axes[0], runs.items()):
        status = np.asarray(res.status)
        st = np.where(status == Status.SETTLED, np.asarray(res.settling_time), np.nan)
        if per_axis:
            extent = [x0s[:, 1].min(), x0s[:, 1].max(), x0s[:, 0].min(), x0s[:, 0].max()]
            img = ax.imshow(
                st.reshape(per_axis, per_axis),
                origin="lower",
                extent=extent,
                aspect="auto",
                cmap="viridis",
                vmin=0,
                vmax=t1,
            )
            dead = (status == Status.DIVERGED).reshape(per_axis, per_axis)
            ax.contourf(
                np.linspace(extent[0], extent[1], per_axis),
                np.linspace(extent[2], extent[3], per_axis),
                dead.astype(float),
                levels=[0.5, 1.5],
                colors="none",
                hatches=["xx"],
            )
            ax.set_xlabel("$x_2(0)$")
            ax.set_ylabel("$x_1(0)$")
        else:
            # squares without edges: a third of the drawing time of 10^5 edged circles
            img = ax.scatter(
                x0s[:, 0],
                x0s[:, 1],
                c=st,
                s=10,
                marker="s",
                linewidths=0,
                cmap="viridis",
                vmin=0,
                vmax=t1,
            )
            dead = status == Status.DIVERGED
            ax.scatter(x0s[dead, 0], x0s[dead, 1], s=10, marker="x", color="r", label="diverged")
            ax.set_xlabel("$x_1(0)$" + projected)
            ax.set_ylabel("$x_2(0)$" + projected)
            if dead.any():
                ax.legend(fontsize=8, loc="upper right")
        ax.set_title(f"{label}: settled {int(np.sum(status == Status.SETTLED))}/{status.size}")
        fig.colorbar(img, ax=ax, label="settling time [s] (blank/hatched: not settled/diverged)")
    fig.tight_layout()
    return fig


def front_figure(front: list):
    """Worst held-out settling time against median effort, one point per effort weight.

    ``front`` is a list of (effort weight, held-out metrics dict) as ``fxt tune --sweep``
    measures them; points with nothing settled are left out.
    """
    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    pts = [
        (m["median_effort"], m["worst_settling_time"], w)
        for w, m in front
        if m["worst_settling_time"] is not None
    ]
    if pts:
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-")
        for e, s_, w in pts:
            ax.annotate(f"w={w:g}", (e, s_), fontsize=8, xytext=(4, 4), textcoords="offset points")
    ax.set_xlabel("median effort (integral of u^2), held out")
    ax.set_ylabel("worst settling time [s], held out")
    ax.set_title("trade-off front of fxt tune --sweep")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def knob_figure(failure_by_knob: dict, label: str = ""):
    """Failure rate (not settled) in each quarter of each scenario knob's draws: which
    factor predicts failure (``fxt_jax.analysis.montecarlo.knob_breakdown``)."""
    knobs = list(failure_by_knob)
    fig = Figure(figsize=(3.2 * max(1, len(knobs)), 3.4))
    axes = fig.subplots(1, max(1, len(knobs)), squeeze=False)[0]
    for ax, knob in zip(axes, knobs):
        quarters = failure_by_knob[knob]["quarters"]
        centres = [(q["lo"] + q["hi"]) / 2 for q in quarters]
        rate = [q["failed"] / q["count"] if q["count"] else np.nan for q in quarters]
        ax.plot(centres, rate, "o-")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel(knob)
        ax.set_title(f"r = {failure_by_knob[knob]['correlation_with_failure']:+.2f}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("fraction not settled")
    fig.suptitle(f"{label}: failure by scenario knob (quarters of the draws)".strip(": "))
    fig.tight_layout()
    return fig


def falsify_figure(traj, out: dict):
    """The worst trajectory the falsifier found, and its search (best score per ascent step)."""
    fig = Figure(figsize=(12, 4))
    ax1, ax2 = fig.subplots(1, 2)
    n = np.asarray(traj.x).shape[1]
    for i in range(n):
        plot_signal(traj, "x", i, ax=ax1, label=f"$x_{i + 1}$")
    eps = out["config"]["options"]["eps"]
    ax1.axhspan(-eps, eps, color="0.85", zorder=0)
    w = out["worst"]
    ax1.set_title(f"worst found: {w['status']} at {w['settling_time']:.3f} s", fontsize=10)
    ax1.set_xlabel("t [s]")
    ax1.legend(fontsize=8, loc="upper right")
    ax1.grid(alpha=0.3)
    hist = out["history"]
    steps = [h["step"] + 1 for h in hist]
    ax2.plot(steps, [h["best_score"] for h in hist], "o-", ms=3, label="best so far (exact)")
    ax2.plot(
        steps, [h["batch_worst"] for h in hist], ".", ms=3, label="worst of the starts this step"
    )
    ax2.axhline(out["random_phase"]["score"], color="C2", ls="--", lw=0.8, label="random phase")
    if "random_baseline" in out:
        ax2.axhline(
            out["random_baseline"]["score"],
            color="C3",
            ls=":",
            lw=1,
            label="random sampling, same budget",
        )
    ax2.set_xlabel("ascent step")
    ax2.set_ylabel("score: settling time [s] (> t1: diverged)")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def region_search_figure(out: dict, n: int):
    """The bisection of ``fxt region``: each searched radius, and (2-D) the certified disc."""
    fig = Figure(figsize=(11, 4.2))
    ax1, ax2 = fig.subplots(1, 2)
    for k, s in enumerate(out["searches"]):
        failed = s["worst"]["status"] != "settled"
        ax1.plot(k + 1, s["radius"], "x" if failed else "o", color="C3" if failed else "C0")
    ax1.axhline(
        out["radius"], color="k", ls="--", lw=0.8, label=f"certified R = {out['radius']:.3g}"
    )
    ax1.set_xlabel("search")
    ax1.set_ylabel("radius searched (x: counterexample found)")
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    theta = np.linspace(0, 2 * np.pi, 200)
    ax2.plot(
        out["radius"] * np.cos(theta),
        out["radius"] * np.sin(theta),
        "k--",
        lw=1,
        label="certified ball",
    )
    for s in out["searches"]:
        x = s["worst"]["x0"]
        ax2.plot(
            x[0],
            x[1],
            "x" if s["worst"]["status"] != "settled" else ".",
            color="C3" if s["worst"]["status"] != "settled" else "C0",
        )
    ax2.set_aspect("equal")
    ax2.set_xlabel("$x_1(0)$")
    ax2.set_ylabel("$x_2(0)$" + ("" if n == 2 else " (projection on the first two states)"))
    ax2.set_title(out["statement"][:80], fontsize=8)
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    return fig
