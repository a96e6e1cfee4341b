"""PNG plots of ``offboard paper`` runs (matplotlib, Agg backend). Not a pure module: it writes files."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from offboard.paper import Trace


def cumulative_trapezoid(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The running trapezoidal integral of ``y`` over ``t``, starting at 0 (scipy's, with initial=0)."""
    y, t = np.asarray(y, dtype=float), np.asarray(t, dtype=float)
    return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])


COLORS = {"ppc": "tab:blue", "paper": "tab:red", "wppc": "tab:green", "pid": "tab:purple"}


def _grid(n: int) -> tuple[int, int]:
    return (n, 1) if n <= 2 else ((n + 1) // 2, 2)


def plot_errors(traces: dict[str, Trace], path: Path) -> Path:
    first = next(iter(traces.values()))
    n = first.e.shape[1]
    rows, cols = _grid(n)
    fig, axes = plt.subplots(rows, cols, figsize=(11, 2.6 * rows), sharex=True, squeeze=False)
    order = [a for c in range(cols) for a in axes[:, c]] if cols == 2 else list(axes[:, 0])
    for i in range(n):
        ax = order[i]
        ax.fill_between(first.t, first.lower[:, i], first.upper[:, i], color="0.9", label="envelope")
        ax.plot(first.t, first.lower[:, i], color="0.4", lw=0.8)
        ax.plot(first.t, first.upper[:, i], color="0.4", lw=0.8)
        for v, tr in traces.items():
            ax.plot(tr.t, tr.e[:, i], color=COLORS.get(v), lw=1.1, label=v)
        lo, hi = float(np.min(first.lower[:, i])), float(np.max(first.upper[:, i]))
        ax.set_ylim(1.3 * lo, 1.3 * hi)
        ax.set_ylabel(f"e_{first.names[i]}")
        ax.grid(alpha=0.3)
    order[0].legend(loc="upper right", fontsize=8, ncol=2)
    for ax in order[n:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"{first.example}: tracking errors and prescribed envelopes (eq. (3)-(5))")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_usde(traces: dict[str, Trace], path: Path) -> Path:
    with_usde = {v: tr for v, tr in traces.items() if tr.has_usde}
    if not with_usde:
        return path
    first = next(iter(with_usde.values()))
    m = first.delta_hat.shape[1]
    fig, axes = plt.subplots(m, 2, figsize=(11, 2.4 * m), sharex=True, squeeze=False)
    for j in range(m):
        ax, axe = axes[j, 0], axes[j, 1]
        ax.plot(first.t, first.delta_true[:, j], color="k", lw=1.6, label="true delta")
        for v, tr in with_usde.items():
            ax.plot(tr.t, tr.delta_hat[:, j], color=COLORS.get(v), lw=0.9, ls="--", label=f"{v} estimate")
            axe.plot(tr.t, tr.delta_hat[:, j] - tr.delta_true[:, j], color=COLORS.get(v), lw=0.9, label=v)
        amp = float(np.max(np.abs(first.delta_true[:, j])))
        ax.set_ylim(-1.5 * amp, 1.5 * amp)
        axe.set_ylim(-0.2 * amp, 0.2 * amp)
        ax.set_ylabel(f"delta[{j}]")
        axe.set_ylabel("estimate - true")
        ax.grid(alpha=0.3)
        axe.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    axes[0, 1].legend(fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.suptitle(f"{first.example}: USDE estimate of the lumped disturbance (eq. (7)-(9))")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_weights(traces: dict[str, Trace], path: Path) -> Path:
    critic = {v: tr for v, tr in traces.items() if tr.weights.shape[1]}
    if not critic:
        return path
    fig, axes = plt.subplots(len(critic), 1, figsize=(11, 2.6 * len(critic)), sharex=True, squeeze=False)
    for ax, (v, tr) in zip(axes[:, 0], critic.items(), strict=True):
        ax.plot(tr.t, tr.weights, lw=0.9)
        ax.set_ylabel(f"{v}: W")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    first = next(iter(critic.values()))
    fig.suptitle(f"{first.example}: critic weights W_hat (eq. (42))")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_cost(traces: dict[str, Trace], path: Path) -> Path:
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.6))
    for v, tr in traces.items():
        common = np.sum(tr.e**2, axis=1) + np.sum(tr.u_star**2, axis=1)
        ax1.plot(tr.t, cumulative_trapezoid(common, tr.t), color=COLORS.get(v), label=v)
        ax2.plot(tr.t, cumulative_trapezoid(tr.cost_own, tr.t), color=COLORS.get(v), label=v)
    ax1.set_title("J_common: integral of e'Qe + u*'Ru*")
    ax2.set_title("J_own: integral of each variant's own cost")
    for ax in (ax1, ax2):
        ax.set_xlabel("t [s]")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    first = next(iter(traces.values()))
    fig.suptitle(f"{first.example}: accumulated cost")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_plots(traces: dict[str, Trace], directory: Path) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    ex = next(iter(traces.values())).example
    out = [
        plot_errors(traces, directory / f"{ex}_errors.png"),
        plot_usde(traces, directory / f"{ex}_usde.png"),
        plot_weights(traces, directory / f"{ex}_weights.png"),
        plot_cost(traces, directory / f"{ex}_cost.png"),
    ]
    return [p for p in out if p.exists()]
