"""Review plots as PNG files (matplotlib's Agg canvas via ``Figure``; no pyplot, no display needed)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from offboard.errors import LogError
from offboard.recording.reader import FlightLog
from offboard.review.summary import flags, num, times, vec

MAX_POINTS = 6000  # per line; longer series are strided (the histogram always uses every sample)
AXES = ("x (north)", "y (east)", "z (down)")
COLORS = ("#1f77b4", "#d62728")  # actual / reference; compare: A / B
OFFBOARD_SHADE = "#2ca02c"


@dataclass
class Series:
    """Everything the plots draw, as arrays (t in flight seconds)."""

    t_pos: np.ndarray
    pos: np.ndarray
    t_ref: np.ndarray
    ref: np.ndarray
    t_err: np.ndarray
    e_p: np.ndarray
    e_v: np.ndarray
    t_env: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    inside: np.ndarray
    t_usde: np.ndarray
    usde: np.ndarray
    t_critic: np.ndarray
    weights: list[list[float]]
    lambda_min: np.ndarray
    t_sp: np.ndarray
    accel: np.ndarray
    saturated: np.ndarray
    dt_ms: np.ndarray
    mode_spans: list[tuple[float, float, str]]

    @classmethod
    def from_log(cls, log: FlightLog) -> Series:
        lp, ref, err = (
            log.messages("/vehicle/local_position"),
            log.messages("/reference"),
            log.messages("/control/error"),
        )
        env, usde, crit = (
            log.messages("/control/envelope"),
            log.messages("/control/usde"),
            log.messages("/control/critic"),
        )
        sp, timing, status = (
            log.messages("/setpoint"),
            log.messages("/loop/timing"),
            log.messages("/vehicle/status"),
        )
        return cls(
            t_pos=times(lp),
            pos=vec(lp, "position_ned_m", 3),
            t_ref=times(ref),
            ref=vec(ref, "position_ned_m", 3),
            t_err=times(err),
            e_p=vec(err, "position_m", 3),
            e_v=vec(err, "velocity_mps", 3),
            t_env=times(env),
            lower=vec(env, "lower", 6),
            upper=vec(env, "upper", 6),
            inside=flags(env, "inside"),
            t_usde=times(usde),
            usde=vec(usde, "delta_hat_mps2", 3),
            t_critic=times(crit),
            weights=[list(m.get("weights") or []) for m in crit],
            lambda_min=num(crit, "lambda_min_N"),
            t_sp=times(sp),
            accel=vec(sp, "acceleration_ned_mps2", 3),
            saturated=flags(crit, "saturated"),
            dt_ms=num(timing, "dt_s") * 1e3,
            mode_spans=_mode_spans(
                times(status), [str(m.get("mode")) for m in status], _t_end(times(lp), times(err), times(sp))
            ),
        )


def _t_end(*ts: np.ndarray) -> float:
    ends = [float(np.nanmax(t)) for t in ts if len(t) and np.isfinite(t).any()]
    return max(ends) if ends else -np.inf


def _mode_spans(t: np.ndarray, modes: list[str], t_end: float) -> list[tuple[float, float, str]]:
    """(start, end, mode) spans; the last one lasts until the end of the data (``t_end``)."""
    spans: list[tuple[float, float, str]] = []
    for i, mode in enumerate(modes):
        end = float(t[i + 1]) if i + 1 < len(t) else max(float(t[i]), t_end)
        if spans and spans[-1][2] == mode:
            spans[-1] = (spans[-1][0], end, mode)
        else:
            spans.append((float(t[i]), end, mode))
    return spans


def _stride(n: int) -> slice:
    return slice(None, None, max(1, int(np.ceil(n / MAX_POINTS))))


def _line(ax: Axes, t: np.ndarray, y: np.ndarray, **kw: Any) -> None:
    s = _stride(len(t))
    ax.plot(t[s], y[s], **kw)


def _shade_offboard(ax: Axes, spans: list[tuple[float, float, str]], label: bool) -> None:
    first = True
    for a, b, mode in spans:
        if mode == "OFFBOARD" and b > a:
            ax.axvspan(
                a, b, color=OFFBOARD_SHADE, alpha=0.08, lw=0, label="OFFBOARD" if (label and first) else None
            )
            first = False


def _legend(ax: Axes, **kw: Any) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)


def _empty(ax: Axes, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} in this log", ha="center", va="center", transform=ax.transAxes, color="0.4")


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def plot_trajectory(s: Series, path: Path, title: str) -> Path:
    fig = Figure(figsize=(11, 4.8), layout="constrained")
    top, alt = fig.subplots(1, 2, width_ratios=[1, 1.4])
    if len(s.pos):
        _line(top, s.pos[:, 1], s.pos[:, 0], color=COLORS[0], lw=1.2, label="actual")
        _line(alt, s.t_pos, -s.pos[:, 2], color=COLORS[0], lw=1.2, label="actual")
    if len(s.ref):
        _line(top, s.ref[:, 1], s.ref[:, 0], color=COLORS[1], lw=1.0, ls="--", label="reference")
        _line(alt, s.t_ref, -s.ref[:, 2], color=COLORS[1], lw=1.0, ls="--", label="reference")
    if not len(s.pos) and not len(s.ref):
        _empty(top, "position")
    top.set(xlabel="east y [m]", ylabel="north x [m]", title="top view")
    top.set_aspect("equal", adjustable="datalim")
    top.grid(alpha=0.3)
    _legend(top, loc="best", fontsize=8)
    _shade_offboard(alt, s.mode_spans, label=True)
    alt.set(xlabel="t [s]", ylabel="altitude -z [m]", title="altitude")
    alt.grid(alpha=0.3)
    _legend(alt, loc="best", fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def plot_axes(s: Series, path: Path, title: str) -> Path:
    fig = Figure(figsize=(11, 7), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True)
    for i, ax in enumerate(axs):
        _shade_offboard(ax, s.mode_spans, label=i == 0)
        if len(s.pos):
            _line(ax, s.t_pos, s.pos[:, i], color=COLORS[0], lw=1.2, label="actual")
        if len(s.ref):
            _line(ax, s.t_ref, s.ref[:, i], color=COLORS[1], lw=1.0, ls="--", label="setpoint (reference)")
        ax.set_ylabel(f"{AXES[i]} [m]")
        ax.grid(alpha=0.3)
    if not len(s.pos):
        _empty(axs[0], "position")
    _legend(axs[0], loc="upper right", fontsize=8)
    axs[-1].set_xlabel("t [s]")
    fig.suptitle(f"{title}: position per axis (NED), OFFBOARD shaded")
    return _save(fig, path)


def plot_error_envelope(s: Series, path: Path, title: str) -> Path:
    fig = Figure(figsize=(12, 7), layout="constrained")
    axs = fig.subplots(3, 2, sharex=True)
    for col, (e, unit, off) in enumerate(((s.e_p, "m", 0), (s.e_v, "m/s", 3))):
        for i in range(3):
            ax = axs[i, col]
            if len(s.t_env):
                st = _stride(len(s.t_env))
                ax.fill_between(
                    s.t_env[st],
                    s.lower[st, off + i],
                    s.upper[st, off + i],
                    color="0.85",
                    label="envelope",
                    lw=0,
                )
            if len(e):
                _line(ax, s.t_err, e[:, i], color=COLORS[0], lw=1.0, label="error")
            ax.set_ylabel(f"{'e_p' if col == 0 else 'e_v'} {AXES[i][0]} [{unit}]")
            ax.grid(alpha=0.3)
        axs[0, col].set_title("position error p - p_d" if col == 0 else "velocity error v - v_d")
        axs[2, col].set_xlabel("t [s]")
    if len(s.t_env) and (~s.inside).any():
        for ax in axs.ravel():
            out = s.t_env[~s.inside]
            ax.plot(out, np.zeros_like(out), "|", color="#d62728", ms=6, label="outside")
    if not len(s.t_err):
        _empty(axs[0, 0], "tracking error")
    _legend(axs[0, 0], loc="upper right", fontsize=8)
    fig.suptitle(f"{title}: tracking error and its prescribed-performance envelope")
    return _save(fig, path)


def plot_usde(s: Series, path: Path, title: str) -> Path:
    fig = Figure(figsize=(10, 4), layout="constrained")
    ax = fig.subplots()
    for i in range(3):
        if len(s.usde):
            _line(ax, s.t_usde, s.usde[:, i], lw=1.0, label=f"delta_hat {AXES[i][0]}")
    if not len(s.usde):
        _empty(ax, "USDE estimate")
    else:
        _legend(ax, loc="best", fontsize=8)
    ax.set(xlabel="t [s]", ylabel="[m/s^2]", title=f"{title}: USDE estimate of the unknown dynamics")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_critic(s: Series, path: Path, title: str) -> Path:
    fig = Figure(figsize=(10, 6), layout="constrained")
    ax, lam = fig.subplots(2, 1, sharex=True, height_ratios=[2, 1])
    n = max((len(w) for w in s.weights), default=0)
    if n:
        w = np.full((len(s.weights), n), np.nan)
        for k, row in enumerate(s.weights):
            w[k, : len(row)] = [v if v is not None else np.nan for v in row]
        for j in range(n):
            _line(ax, s.t_critic, w[:, j], lw=0.9, label=f"W{j}" if n <= 12 else None)
        if n <= 12:
            _legend(ax, loc="best", fontsize=7, ncol=min(n, 6))
    else:
        _empty(ax, "critic weights")
    ax.set(ylabel="weight", title=f"{title}: critic weights")
    ax.grid(alpha=0.3)
    if len(s.lambda_min) and np.isfinite(s.lambda_min).any():
        _line(lam, s.t_critic, s.lambda_min, color="#9467bd", lw=1.0)
    lam.set(xlabel="t [s]", ylabel="lambda_min(N)")
    lam.grid(alpha=0.3)
    return _save(fig, path)


def plot_accel(s: Series, path: Path, title: str) -> Path:
    fig = Figure(figsize=(10, 4.5), layout="constrained")
    ax = fig.subplots()
    _shade_offboard(ax, s.mode_spans, label=True)
    if len(s.accel):
        for i in range(3):
            _line(ax, s.t_sp, s.accel[:, i], lw=1.0, label=f"a_sp {AXES[i][0]}")
        _line(ax, s.t_sp, np.linalg.norm(s.accel, axis=1), color="k", lw=0.8, ls=":", label="|a_sp|")
        if len(s.saturated) == len(s.t_sp) and s.saturated.any():
            ts = s.t_sp[s.saturated]
            ax.plot(ts, np.zeros_like(ts), "|", color="#d62728", ms=8, label="saturated")
        _legend(ax, loc="best", fontsize=8)
    else:
        _empty(ax, "setpoints")
    ax.set(
        xlabel="t [s]",
        ylabel="[m/s^2]",
        title=f"{title}: acceleration setpoints sent (NED, gravity excluded)",
    )
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_loop_dt(s: Series, path: Path, title: str) -> Path:
    fig = Figure(figsize=(8, 4), layout="constrained")
    ax = fig.subplots()
    dt = s.dt_ms[np.isfinite(s.dt_ms)]
    if dt.size:
        ax.hist(dt, bins=min(80, max(10, dt.size // 20)), color=COLORS[0], alpha=0.8)
        for q, ls in ((50, "-"), (99, "--")):
            v = float(np.percentile(dt, q))
            ax.axvline(v, color="k", ls=ls, lw=1, label=f"p{q} {v:.2f} ms")
        ax.axvline(float(dt.max()), color="#d62728", ls=":", lw=1, label=f"max {dt.max():.2f} ms")
        ax.set_yscale("log")
        _legend(ax, fontsize=8)
    else:
        _empty(ax, "loop timing")
    ax.set(xlabel="loop dt [ms]", ylabel="steps", title=f"{title}: control loop dt")
    ax.grid(alpha=0.3)
    return _save(fig, path)


PLOTS = (
    ("trajectory", plot_trajectory),
    ("axes", plot_axes),
    ("error_envelope", plot_error_envelope),
    ("usde", plot_usde),
    ("critic", plot_critic),
    ("accel", plot_accel),
    ("loop_dt", plot_loop_dt),
)


def write_plots(log: FlightLog, directory: str | Path, prefix: str = "") -> list[Path]:
    """All review plots into ``directory`` (created); returns the PNG paths in a fixed order."""
    out = Path(directory)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogError(f"{out}: cannot create the plot directory: {exc.strerror or exc}") from None
    s = Series.from_log(log)
    title = log.path.name
    return [fn(s, out / f"{prefix}{name}.png", title) for name, fn in PLOTS]
