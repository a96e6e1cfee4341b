"""``offboard review``: a log -> the metrics (``review.metrics``) -> one JSON-able dict and text tables."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from offboard.flight.breach import BREACH_KEYS
from offboard.recording.reader import FlightLog, Progress, read_log
from offboard.recording.topics import LEVEL_NAMES
from offboard.review import metrics as M
from offboard.review import vehicle

# Topics the review decodes; everything else only gets counted (fast on long logs).
REVIEW_TOPICS = (
    "/control/error",
    "/control/envelope",
    "/control/usde",
    "/control/critic",
    "/setpoint",
    "/loop/timing",
    "/vehicle/status",
    "/flight/phase",
    "/events",
    "/mavlink/in",
    "/vehicle/ground_truth",
    "/reference",
    "/vehicle/parameters",
)
PLOT_TOPICS = (*REVIEW_TOPICS, "/vehicle/local_position")


def load(path: str | Path, plots: bool = False, progress: Progress | None = None) -> FlightLog:
    return read_log(
        path, topics=PLOT_TOPICS if plots else REVIEW_TOPICS, attachments=False, progress=progress
    )


# --- column extraction ----------------------------------------------------------------------------------


def times(msgs: list[dict[str, Any]]) -> np.ndarray:
    return num(msgs, "t_s")


def num(msgs: list[dict[str, Any]], key: str) -> np.ndarray:
    vals = [m.get(key) for m in msgs]
    try:
        return np.array(vals, dtype=float)
    except (TypeError, ValueError):
        return np.array([float(v) if isinstance(v, int | float) else np.nan for v in vals], dtype=float)


def vec(msgs: list[dict[str, Any]], key: str, width: int) -> np.ndarray:
    rows = [m.get(key) for m in msgs]
    try:
        a = np.array(rows, dtype=float)
        if a.shape == (len(rows), width):
            return a
    except (TypeError, ValueError):
        pass
    out = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        if isinstance(r, list):
            for j, v in enumerate(r[:width]):
                if isinstance(v, int | float):
                    out[i, j] = v
    return out


def flags(msgs: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([bool(m.get(key)) for m in msgs], dtype=bool)


# --- the review --------------------------------------------------------------------------------------------


def review(log: FlightLog) -> dict[str, Any]:
    """The review's figures. A damaged log's values can be anything JSON holds: numbers that do not fit
    become NaN (then None), and numpy's warnings about them (overflow, all-NaN slices, invalid casts) are
    not the user's business: the log's ``integrity`` says what is wrong with it."""
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return _review(log)


def _weights(msgs: list[dict[str, Any]]) -> list[list[float]]:
    out: list[list[float]] = []
    for m in msgs:
        w = m.get("weights")
        if isinstance(w, list) and all(isinstance(v, int | float) and not isinstance(v, bool) for v in w):
            out.append([float(v) for v in w])
        else:
            out.append([])
    return out


def _level(m: dict[str, Any]) -> str:
    v = m.get("level", 0)
    return LEVEL_NAMES.get(v, "unknown") if isinstance(v, int) else "unknown"


def _review(log: FlightLog) -> dict[str, Any]:
    err = log.messages("/control/error")
    env = log.messages("/control/envelope")
    usde = log.messages("/control/usde")
    critic = log.messages("/control/critic")
    sp = log.messages("/setpoint")
    timing = log.messages("/loop/timing")
    status = log.messages("/vehicle/status")
    phase = log.messages("/flight/phase")
    events = log.messages("/events")
    mav = log.messages("/mavlink/in")

    pos = M.axis_stats(vec(err, "position_m", 3))
    truth = truth_review(log)
    vel = M.axis_stats(vec(err, "velocity_mps", 3))
    envelope = M.envelope_stats(times(env), flags(env, "inside"), num(env, "margin"))
    env_phase = M.phase_at(times(env), times(phase), [str(m.get("phase")) for m in phase])
    bounds = None
    if len(err) == len(env):  # written once per step each: the step's errors against its bounds
        e6 = np.hstack([vec(err, "position_m", 3), vec(err, "velocity_mps", 3)])
        bounds = (e6, vec(env, "lower", 6), vec(env, "upper", 6))
    breach = M.breach_stats(times(env), env_phase, flags(env, "inside"), num(env, "margin"), bounds)
    crit = M.critic_stats(
        _weights(critic),
        num(critic, "lambda_min_N"),
        num(critic, "clip_count"),
        flags(critic, "saturated"),
    )
    effort = M.effort_stats(times(sp), vec(sp, "acceleration_ned_mps2", 3), flags(critic, "saturated"))
    loop = M.loop_stats(num(timing, "dt_s"), num(timing, "compute_s"), num(timing, "missed"))
    timeline = M.change_timeline(
        times(status), armed=[bool(m.get("armed")) for m in status], mode=[str(m.get("mode")) for m in status]
    )
    phases = M.change_timeline(times(phase), phase=[str(m.get("phase")) for m in phase])
    loss = M.mavlink_loss(num(mav, "sysid"), num(mav, "compid"), num(mav, "msgid"), num(mav, "seq"))
    topics = {
        name: M.topic_stats(data.log_time_ns) for name, data in sorted(log.topics.items()) if data.count
    }
    span = log.time_range_ns
    flight_t = np.concatenate([times(err), times(timing)]) if err or timing else np.zeros(0)
    flight_t = flight_t[np.isfinite(flight_t)]
    summary_meta = log.metadata.get("summary", {})
    result: dict[str, Any] = {
        "path": str(log.path),
        "status": log.status,
        "integrity": log.integrity,
        "truncation": log.error,
        "duration_s": (span[1] - span[0]) * 1e-9 if span else 0.0,
        "flight_time_s": float(flight_t.max() - flight_t.min()) if flight_t.size else 0.0,
        "messages": log.message_count,
        "dropped": int(summary_meta["dropped"]) if summary_meta.get("dropped", "").isdigit() else None,
        "run": log.metadata.get("run", {}),
        "rms_position_m": pos["rms"],
        "p95_position_m": pos["p95"],
        "max_position_m": pos["max"],
        "rms_velocity_mps": vel["rms"],
        "p95_velocity_mps": vel["p95"],
        "max_velocity_mps": vel["max"],
        "position_error": pos,
        "velocity_error": vel,
        "rms_position_truth_m": truth["position_error"]["rms"] if truth else None,
        "truth": truth,
        "time_inside_envelope": envelope["time_inside_fraction"],
        # the breach vocabulary (docs/safety.md), the numbers fly --json reports
        **{k: breach[k] for k in BREACH_KEYS},
        "outside_by_channel_s": breach["outside_by_channel_s"],
        "breach": breach,
        "envelope_violations": envelope["violations"],  # alias (one release): episodes, every phase
        "longest_violation_s": envelope["longest_violation_s"],
        "envelope": envelope,
        "usde": M.vector_stats(vec(usde, "delta_hat_mps2", 3)),
        "critic": crit,
        "effort": effort,
        "saturation_fraction": effort["saturation_fraction"],
        "loop_dt_ms": loop["dt_ms"],
        "loop_compute_ms": loop["compute_ms"],
        "loop_misses": loop["misses"],
        "timeline": timeline,
        "phases": phases,
        "mavlink_loss": loss,
        "parameters": vehicle.parameters(log),  # docs/vehicle.md
        "vehicle_health": vehicle.health(log),
        "topics": topics,
        "events": [
            {
                "t_s": m.get("t_s"),
                "level": _level(m),
                "text": m.get("message", ""),
            }
            for m in events
        ],
        "summary": summary_meta,
        "outcome": summary_meta.get("outcome"),
    }
    return M.finite_or_none(result)


ANCHOR_STEPS = 25  # control steps (0.5 s at 50 Hz) whose mean estimator error is taken as the anchor's


def truth_review(log: FlightLog, t_from_s: float = -np.inf, t_to_s: float = np.inf) -> dict[str, Any] | None:
    """The tracking error against ``/vehicle/ground_truth`` at the control steps whose ``t_s`` is in
    [t_from_s, t_to_s) (``metrics.truth_errors``); None without truth samples.

    Truth and control steps are matched on the log time (the host's wall clock at receipt and at the
    step), not on ``t_s``: truth samples arrive from their own socket, some before the flight clock exists
    (their ``t_s`` is then only the recorder's guess). ``/control/error`` and ``/reference`` are written
    once per step with the same ``t_s``, which pairs them."""
    truth = log.messages("/vehicle/ground_truth")
    if not truth:
        return None
    err, ref = log.messages("/control/error"), log.messages("/reference")
    t_err, t_ref = times(err), times(ref)
    p_ref = vec(ref, "position_ned_m", 3)
    if len(t_ref) != len(t_err) or not np.array_equal(t_ref, t_err):  # pair them by their t_s
        at = {float(t): i for i, t in enumerate(t_ref)}
        p_ref = np.array([p_ref[at[t]] if t in at else [np.nan] * 3 for t in t_err.tolist()]).reshape(-1, 3)
    ns_err = log.topics["/control/error"].log_time_ns
    ns_truth = log.topics["/vehicle/ground_truth"].log_time_ns
    ns0 = int(ns_truth[0])
    t_step = (ns_err - ns0) * 1e-9
    e_p = vec(err, "position_m", 3)
    t_truth, p_truth = (ns_truth - ns0) * 1e-9, vec(truth, "position_ned_m", 3)
    # where the references were anchored: the first control steps (the vehicle on the ground, at rest)
    first = np.zeros(len(t_step), dtype=bool)
    first[:ANCHOR_STEPS] = True
    anchor = M.truth_errors(t_step[first], e_p[first], p_ref[first], t_truth, p_truth)
    offset = anchor["estimate_error_mean_m"] if anchor["steps"] else None
    sel = (t_err >= t_from_s) & (t_err < t_to_s)
    return M.truth_errors(t_step[sel], e_p[sel], p_ref[sel], t_truth, p_truth, anchor_offset_m=offset)


def to_json(result: dict[str, Any]) -> str:
    return json.dumps(M.finite_or_none(result), indent=2, allow_nan=False)


# --- text -----------------------------------------------------------------------------------------------


def fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.{digits}g}" if abs(v) >= 1e4 or (v != 0 and abs(v) < 1e-3) else f"{v:.{digits}f}"
    return str(v)


def table(headers: list[str], rows: list[list[Any]]) -> str:
    cells = [[fmt(c) for c in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]
    line = "  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True))
    out = [line, "  ".join("-" * w for w in widths)]
    for raw, r in zip(rows, cells, strict=True):
        out.append(
            "  ".join(
                c.rjust(w) if isinstance(v, int | float) and not isinstance(v, bool) else c.ljust(w)
                for v, c, w in zip(raw, r, widths, strict=True)
            ).rstrip()
        )
    return "\n".join(out)


# A table of the review: title, column headers, rows, and a line of notes after it (or ""). The text
# summary and the HTML report render the same sections, each in its own way.
Section = tuple[str, list[str], list[list[Any]], str]

_AXES = [f"{stat} {axis}" for stat in ("rms", "p95", "max") for axis in "xyz"] + ["rms |e|", "max |e|"]


def sections(r: dict[str, Any]) -> list[Section]:
    """The review's tables (events apart: each renderer shows them its own way)."""
    pe, ve = r["position_error"], r["velocity_error"]
    rows = [
        ["position [m]", *pe["rms"], *pe["p95"], *pe["max"], pe["rms_norm"], pe["max_norm"]],
        ["velocity [m/s]", *ve["rms"], *ve["p95"], *ve["max"], ve["rms_norm"], ve["max_norm"]],
    ]
    note = ""
    truth = r.get("truth")
    if truth:
        for name, key in (
            ("position vs truth [m]", "position_error"),
            ("  (no anchor shift) [m]", "position_error_absolute"),
            ("estimate - truth [m]", "estimate_error"),
            ("  less its anchor value [m]", "estimate_drift"),
        ):
            s = truth.get(key)
            if s is None:  # (a review written before the row existed)
                continue
            rows.append([name, *s["rms"], *s["p95"], *s["max"], s["rms_norm"], s["max_norm"]])
        note = (
            "position/velocity: against the vehicle's estimate; vs truth: the simulator's true position "
            f"(/vehicle/ground_truth) at {truth['steps']} control steps "
            f"({fmt(100 * (truth['coverage'] or 0.0), 1)} %), the reference shifted by the estimator's error "
            "where it was anchored (the first 0.5 s: "
            + ", ".join(fmt(x) for x in truth["anchor_offset_m"])
            + " m); the row below without that shift; vs truth = vs the estimate - the estimator's error "
            "less its anchor value"
        )
    out: list[Section] = [("Tracking error (per axis x, y, z, and the norm)", ["", *_AXES], rows, note)]
    env = r["envelope"]
    out.append(
        (
            "Envelope",
            [
                "steps outside",
                "time outside [s]",
                "share",
                "episodes",
                "take-off steps outside",
                "min margin",
            ],
            [
                [
                    r.get("steps_outside"),
                    r.get("time_outside_s"),
                    r.get("time_outside_share"),
                    r.get("episodes_outside"),
                    r.get("steps_outside_takeoff"),
                    env["min_margin"],
                ]
            ],
            "while tracking (take-off apart), as offboard fly reports them; every phase: "
            f"{env['violations']} episode(s) outside, longest {fmt(env['longest_violation_s'])} s "
            f"({env['longest_violation_samples']} samples), first at {fmt(env['first_violation_t_s'])} s",
        )
    )
    u, c, e = r["usde"], r["critic"], r["effort"]
    out.append(
        (
            "USDE estimate [m/s^2] and acceleration setpoint [m/s^2]",
            ["", "x", "y", "z"],
            [
                ["USDE mean", *u["mean"]],
                ["USDE rms", *u["rms"]],
                ["USDE max |.|", *u["max_abs"]],
                ["setpoint rms", *e["rms_mps2"]],
            ],
            f"effort: rms |a| {fmt(e['rms_norm_mps2'])} m/s^2, max |a| {fmt(e['max_norm_mps2'])} m/s^2, "
            f"integral |a|^2 dt {fmt(e['integral_sq_m2ps3'])} m^2/s^3, "
            f"saturated {fmt(e['saturation_fraction'])}\n"
            f"critic: {c['n_weights']} weights, |W| {fmt(c['weight_norm_initial'])} -> "
            f"{fmt(c['weight_norm_final'])} (max {fmt(c['weight_norm_max'])}), "
            f"lambda_min(N) min {fmt(c['lambda_min_N_min'])} final {fmt(c['lambda_min_N_final'])}, "
            f"ln clips {c['clip_count']}",
        )
    )
    dt, comp = r["loop_dt_ms"], r["loop_compute_ms"]
    out.append(
        (
            "Loop timing [ms]",
            ["", "p50", "p99", "max", "mean"],
            [
                ["dt", dt["p50"], dt["p99"], dt["max"], dt["mean"]],
                ["compute", comp["p50"], comp["p99"], comp["max"], comp["mean"]],
            ],
            f"missed deadlines: {r['loop_misses']}",
        )
    )
    if r["timeline"] or r["phases"]:
        rows = [[x["t_s"], "armed" if x["armed"] else "disarmed", x["mode"]] for x in r["timeline"]]
        rows += [[x["t_s"], "phase", x["phase"]] for x in r["phases"]]
        rows.sort(key=lambda row: row[0] if row[0] is not None else -1)
        out.append(("Mode and arming timeline", ["t [s]", "what", "mode / phase"], rows, ""))
    out.append(
        (
            "Topics",
            ["topic", "count", "rate [Hz]", "max gap [s]", "gaps"],
            [[k, v["count"], v["rate_hz"], v["max_gap_s"], v["gaps"]] for k, v in r["topics"].items()],
            "",
        )
    )
    out.extend(vehicle.sections(r))
    loss = r["mavlink_loss"]
    if loss["received"]:
        out.append(
            (
                f"MAVLink in: {loss['received']} received, {loss['lost']} lost "
                f"({fmt(100 * (loss['loss_fraction'] or 0.0), 2)} %) from sequence gaps",
                ["msgid", "received", "lost (est.)", "loss"],
                [
                    [k, v["received"], v["lost_estimate"], v["loss_fraction"]]
                    for k, v in loss["by_msgid"].items()
                ],
                "",
            )
        )
    return out


def render_text(r: dict[str, Any]) -> str:
    parts: list[str] = []
    run = r.get("run") or {}
    head = f"{r['path']}: {r['status'].upper()}"
    if r["status"] == "damaged":
        head += f" ({r.get('truncation')}; what follows is what could still be read)"
    elif r["status"] != "finished":
        head += f" ({r.get('truncation')}; `offboard recover` writes a finished copy)"
    parts.append(head)
    parts.append(
        f"duration {fmt(r['duration_s'])} s (flight time {fmt(r['flight_time_s'])} s), "
        f"{r['messages']} messages, dropped by the recorder: {fmt(r['dropped'])}"
    )
    if run:
        parts.append("run: " + ", ".join(f"{k}={v}" for k, v in run.items()))
    end = r.get("summary") or {}
    if end.get("outcome"):  # completed | completed_with_breach | aborted (docs/safety.md)
        left = f"; vehicle left: {end['vehicle_left']}" if end.get("vehicle_left") else ""
        parts.append(f"outcome: {end['outcome']} ({end.get('reason', '')}){left}")
    for title, headers, rows, note in sections(r):
        parts.append(f"\n{title}")
        parts.append(table(headers, rows))
        if note:
            parts.append(note)
    if r["events"]:
        parts.append("\nEvents")
        parts.append(
            table(["t [s]", "level", "text"], [[e["t_s"], e["level"], e["text"]] for e in r["events"]])
        )
    return "\n".join(parts)
