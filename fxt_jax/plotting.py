"""Matplotlib figures. Functions take ``ax=None`` (or a figure) and return the handles."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _alive_mask(traj, values):
    """``values`` with samples after a divergence set to NaN (so they are not drawn)."""
    values = np.array(values, dtype=float)
    dead = ~np.asarray(traj.alive)
    values[dead] = np.nan
    return values


def plot_signal(traj, key, index=None, ax=None, label=None, **style):
    """Plot one stored signal of a trajectory (``x``, ``u``, ``chi_hat``, ...) against t."""
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3.2))
    values = np.asarray(getattr(traj, key))
    if index is not None:
        values = values[:, index]
    (line,) = ax.plot(np.asarray(traj.t), _alive_mask(traj, values), label=label, **style)
    return ax, line


def trajectory_figure(traj, title: str = "", eps: float = 0.02):
    """Four panels: states with the eps band and settling time, u, chi_hat, Psi_hat."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    n = np.asarray(traj.x).shape[1]
    s = traj.summary
    ax = axes[0, 0]
    for i in range(n):
        plot_signal(traj, "x", i, ax=ax, label=f"$x_{i + 1}$")
    ax.axhspan(-eps, eps, color="0.85", zorder=0, label=f"|x| <= {eps:g}")
    status = ["settled", "not settled", "diverged"][int(s.status)]
    if int(s.status) == 0:
        ax.axvline(float(s.settling_time), color="k", ls="--", lw=0.8, label=f"settled {float(s.settling_time):.2f} s")
    if int(s.status) == 2:
        ax.axvline(float(s.t_fail), color="r", ls=":", lw=1.2, label=f"diverged at {float(s.t_fail):.3f} s")
    ax.set_ylabel("state")
    ax.legend(fontsize=8)
    plot_signal(traj, "u", ax=axes[0, 1], color="C3")
    axes[0, 1].set_ylabel("u")
    plot_signal(traj, "chi_hat", ax=axes[1, 0], color="C4")
    axes[1, 0].set_ylabel(r"$\hat\chi$")
    for i in range(n):
        plot_signal(traj, "psi_hat", i, ax=axes[1, 1], label=rf"$\hat\Psi_{i + 1}$")
    axes[1, 1].set_ylabel(r"observer $\hat\Psi$")
    axes[1, 1].legend(fontsize=8)
    for a in axes[1]:
        a.set_xlabel("t [s]")
    for a in axes.flat:
        a.grid(alpha=0.3)
    fig.suptitle(f"{title}  [{status}]".strip())
    fig.tight_layout()
    return fig


def comparison_figure(trajs: dict, key: str, index=None, ylabel: str = "", title: str = "", inset=None):
    """One signal of several labelled trajectories on one axis (the paper's Figs. 2-11).

    ``inset=(t_from, t_to)`` adds a zoom of the tail, as the paper's figures do.
    """
    fig, ax = plt.subplots(figsize=(7, 3.6))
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


def save(fig, path) -> None:
    """Save ``fig`` as PNG at 120 dpi and close it."""
    fig.savefig(path, dpi=120)
    plt.close(fig)
