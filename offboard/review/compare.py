"""``offboard compare A B``: metric deltas, configuration diff, both event timelines, overlay plots."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from offboard.errors import LogError
from offboard.flight.breach import BREACH_KEYS
from offboard.recording.reader import FlightLog
from offboard.review.plots import AXES, COLORS, Series, _legend, _line
from offboard.review.summary import fmt, table
from offboard.review.vehicle import parameter_diff

AXIS = ("x", "y", "z")


def _scalars(r: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in ("rms_position_m", "p95_position_m", "max_position_m", "rms_velocity_mps", "max_velocity_mps"):
        for i, ax in enumerate(AXIS):
            out[f"{key}.{ax}"] = r[key][i]
    truth = r.get("rms_position_truth_m")  # only logs with the simulator's ground truth
    if truth is not None:
        for i, ax in enumerate(AXIS):
            out[f"rms_position_truth_m.{ax}"] = truth[i]
    out["rms_position_norm_m"] = r["position_error"]["rms_norm"]
    out["max_position_norm_m"] = r["position_error"]["max_norm"]
    out["time_inside_envelope"] = r["time_inside_envelope"]
    for key in BREACH_KEYS:  # the breach vocabulary (a review written before it has none)
        if key in r:
            out[key] = r[key]
    out["envelope_violations"] = r["envelope_violations"]  # alias (one release): episodes, every phase
    out["longest_violation_s"] = r["longest_violation_s"]
    out["effort_rms_norm_mps2"] = r["effort"]["rms_norm_mps2"]
    out["effort_integral_sq_m2ps3"] = r["effort"]["integral_sq_m2ps3"]
    out["saturation_fraction"] = r["saturation_fraction"]
    out["critic_weight_norm_final"] = r["critic"]["weight_norm_final"]
    out["lambda_min_N_min"] = r["critic"]["lambda_min_N_min"]
    for q in ("p50", "p99", "max"):
        out[f"loop_dt_ms.{q}"] = r["loop_dt_ms"][q]
    out["loop_misses"] = r["loop_misses"]
    out["mavlink_loss_fraction"] = r["mavlink_loss"]["loss_fraction"]
    out["duration_s"] = r["duration_s"]
    out["flight_time_s"] = r["flight_time_s"]
    out["messages"] = r["messages"]
    return out


def _delta(a: Any, b: Any) -> Any:
    if isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool):
        return b - a
    return None


def config_diff(a: FlightLog, b: FlightLog) -> dict[str, dict[str, str | None]]:
    """Keys of the "config" and "run" metadata whose values differ (``run.`` prefix for the latter)."""
    diff: dict[str, dict[str, str | None]] = {}
    for record, prefix in (("config", ""), ("run", "run.")):
        ma, mb = a.metadata.get(record, {}), b.metadata.get(record, {})
        for key in sorted(set(ma) | set(mb)):
            if ma.get(key) != mb.get(key):
                diff[prefix + key] = {"a": ma.get(key), "b": mb.get(key)}
    return diff


def compare(a: FlightLog, ra: dict[str, Any], b: FlightLog, rb: dict[str, Any]) -> dict[str, Any]:
    sa, sb = _scalars(ra), _scalars(rb)
    return {
        "a": {"path": ra["path"], "status": ra["status"], "integrity": ra.get("integrity", ra["status"])},
        "b": {"path": rb["path"], "status": rb["status"], "integrity": rb.get("integrity", rb["status"])},
        "metrics": {
            k: {"a": sa.get(k), "b": sb.get(k), "delta": _delta(sa.get(k), sb.get(k))}
            for k in [*sa, *(k for k in sb if k not in sa)]  # (truth rows: one side may have none)
        },
        "config_diff": config_diff(a, b),
        "parameter_diff": parameter_diff(ra.get("parameters"), rb.get("parameters")),
        "events": {"a": ra["events"], "b": rb["events"]},
    }


def render_text(c: dict[str, Any]) -> str:
    parts = [
        f"A: {c['a']['path']} ({c['a']['integrity']})",
        f"B: {c['b']['path']} ({c['b']['integrity']})",
        "",
    ]
    parts.append(
        table(
            ["metric", "A", "B", "B - A"], [[k, v["a"], v["b"], v["delta"]] for k, v in c["metrics"].items()]
        )
    )
    parts.append("\nConfiguration differences")
    if c["config_diff"]:
        parts.append(
            table(["key", "A", "B"], [[k, v["a"] or "-", v["b"] or "-"] for k, v in c["config_diff"].items()])
        )
    else:
        parts.append("(none)")
    parts.append("\nVehicle parameter differences")
    pdiff = c.get("parameter_diff")
    if pdiff is None:
        parts.append("(a log has no vehicle parameters)")
    elif pdiff:
        parts.append(table(["parameter", "A", "B"], [[k, v["a"], v["b"]] for k, v in pdiff.items()]))
    else:
        parts.append("(none)")
    for side in ("a", "b"):
        parts.append(f"\nEvents {side.upper()}")
        evs = c["events"][side]
        parts.append(
            table(["t [s]", "level", "text"], [[e["t_s"], e["level"], e["text"]] for e in evs])
            if evs
            else "(none)"
        )
    return "\n".join(parts)


def write_overlays(a: FlightLog, b: FlightLog, directory: str | Path) -> list[Path]:
    out = Path(directory)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogError(f"{out}: cannot create the plot directory: {exc.strerror or exc}") from None
    sa, sb = Series.from_log(a), Series.from_log(b)
    names = (f"A {a.path.name}", f"B {b.path.name}")
    paths = []

    fig = Figure(figsize=(11, 5), layout="constrained")
    top, alt = fig.subplots(1, 2, width_ratios=[1, 1.4])
    for s, name, color in ((sa, names[0], COLORS[0]), (sb, names[1], COLORS[1])):
        if len(s.pos):
            _line(top, s.pos[:, 1], s.pos[:, 0], color=color, lw=1.1, label=name)
            _line(alt, s.t_pos, -s.pos[:, 2], color=color, lw=1.1, label=name)
    if len(sa.ref):
        _line(top, sa.ref[:, 1], sa.ref[:, 0], color="0.4", lw=0.8, ls="--", label="reference A")
        _line(alt, sa.t_ref, -sa.ref[:, 2], color="0.4", lw=0.8, ls="--", label="reference A")
    top.set(xlabel="east y [m]", ylabel="north x [m]", title="top view")
    top.set_aspect("equal", adjustable="datalim")
    alt.set(xlabel="t [s]", ylabel="altitude -z [m]", title="altitude")
    for ax in (top, alt):
        ax.grid(alpha=0.3)
        _legend(ax, fontsize=7)
    paths.append(out / "compare_trajectory.png")
    fig.savefig(paths[-1], dpi=110)

    fig = Figure(figsize=(11, 8), layout="constrained")
    axs = fig.subplots(4, 1, sharex=True)
    for s, name, color in ((sa, names[0], COLORS[0]), (sb, names[1], COLORS[1])):
        if len(s.e_p):
            for i in range(3):
                _line(axs[i], s.t_err, s.e_p[:, i], color=color, lw=1.0, label=name)
            _line(axs[3], s.t_err, np.linalg.norm(s.e_p, axis=1), color=color, lw=1.0, label=name)
    for i in range(3):
        axs[i].set_ylabel(f"e_p {AXES[i][0]} [m]")
    axs[3].set(ylabel="|e_p| [m]", xlabel="t [s]")
    for ax in axs:
        ax.grid(alpha=0.3)
    _legend(axs[0], fontsize=7)
    fig.suptitle("position error, A vs B")
    paths.append(out / "compare_error.png")
    fig.savefig(paths[-1], dpi=110)

    fig = Figure(figsize=(11, 4), layout="constrained")
    acc, hist = fig.subplots(1, 2, width_ratios=[1.6, 1])
    for s, name, color in ((sa, names[0], COLORS[0]), (sb, names[1], COLORS[1])):
        if len(s.accel):
            _line(acc, s.t_sp, np.linalg.norm(s.accel, axis=1), color=color, lw=0.9, label=name)
        dt = s.dt_ms[np.isfinite(s.dt_ms)]
        if dt.size:
            hist.hist(dt, bins=60, color=color, alpha=0.5, label=name)
    acc.set(xlabel="t [s]", ylabel="|a_sp| [m/s^2]", title="acceleration setpoint norm")
    hist.set(xlabel="loop dt [ms]", ylabel="steps", title="loop dt")
    hist.set_yscale("log")
    for ax in (acc, hist):
        ax.grid(alpha=0.3)
        _legend(ax, fontsize=7)
    paths.append(out / "compare_effort_timing.png")
    fig.savefig(paths[-1], dpi=110)
    return paths


__all__ = ["compare", "config_diff", "fmt", "render_text", "write_overlays"]
