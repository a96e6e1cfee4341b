"""Flight review metrics. PURE: numpy arrays in, plain dicts of floats/ints/lists out.

No file, mcap or clock access here: ``offboard.review.summary`` turns a log into these arrays. Time arrays
are seconds (``t_s`` on the vehicle clock) unless the name says ``_ns``. Every function accepts empty input
and then returns its fields as NaN / 0 rather than raising, so a short or truncated log still reviews.

Conventions:
- time weighting is zero-order hold: sample i stands for [t_i, t_{i+1}); the last sample stands for the
  median sample interval (so N uniform samples at dt cover N*dt).
- "p95" and "max" of an error are of its absolute value, per axis.
- a violation is a maximal run of consecutive envelope samples with ``inside`` false (``envelope_stats``,
  every phase); the breach vocabulary (``breach_stats``: steps, time and episodes outside while tracking,
  steps outside in the take-off) is flight/breach.py's, the same numbers ``offboard fly`` reports.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

NAN = float("nan")


def _list(x: np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(x, dtype=float).ravel()]


def as_matrix(x: Any, width: int) -> np.ndarray:
    """(N, width) float array; an empty input gives shape (0, width)."""
    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return np.zeros((0, width))
    return a.reshape(-1, width)


def hold_weights(t_s: np.ndarray) -> np.ndarray:
    """Zero-order-hold duration of each sample (see module doc). Negative steps count as zero."""
    t = np.asarray(t_s, dtype=float)
    if t.size == 0:
        return np.zeros(0)
    if t.size == 1:
        return np.zeros(1)
    d = np.clip(np.diff(t), 0.0, None)
    return np.append(d, float(np.median(d)))


def axis_stats(e: Any) -> dict[str, Any]:
    """Per-axis RMS, p95 and max of |e| for an (N, 3) error, and the same of its norm."""
    a = as_matrix(e, 3)
    if len(a) == 0:
        nan3 = [NAN] * 3
        return {
            "rms": nan3,
            "p95": nan3,
            "max": nan3,
            "rms_norm": NAN,
            "p95_norm": NAN,
            "max_norm": NAN,
            "n": 0,
        }
    absa = np.abs(a)
    norm = np.linalg.norm(a, axis=1)
    return {
        "rms": _list(np.sqrt(np.mean(a * a, axis=0))),
        "p95": _list(np.percentile(absa, 95, axis=0)),
        "max": _list(np.max(absa, axis=0)),
        "rms_norm": float(np.sqrt(np.mean(norm * norm))),
        "p95_norm": float(np.percentile(norm, 95)),
        "max_norm": float(np.max(norm)),
        "n": len(a),
    }


def truth_errors(
    t_s: Any,
    e_p_m: Any,
    p_ref_m: Any,
    t_truth_s: Any,
    p_truth_m: Any,
    max_gap_s: float = 0.25,
    anchor_offset_m: Any = None,
) -> dict[str, Any]:
    """Tracking error against the ground truth, beside the one against the estimate.

    At each control step (at ``t_s``, the controller's error ``e_p_m`` = estimate - reference and the
    reference ``p_ref_m``) the true position is interpolated linearly from the truth samples
    (``t_truth_s``, ``p_truth_m``, on the same clock as ``t_s``, any origin; rows with a non-finite
    position are left out); steps outside the truth's
    time span or between two truth samples more than ``max_gap_s`` apart are left out. Returns the
    ``axis_stats`` of truth - reference ("position_error") and of estimate - truth ("estimate_error", the
    estimator's error), with how many steps they cover.

    ``anchor_offset_m``: the estimator's error (estimate - truth) where the references were anchored. The
    references are relative to where the vehicle stood by its estimate, so a standing estimator offset
    there (PX4 SIH: up to 0.5 m in z at boot) shifts the whole reference in the true frame; with it given,
    "position_error" is truth - (reference shifted by that offset), the tracking error a person watching
    the vehicle would see, and "position_error_absolute" is truth - reference in the estimator's frame.

    "estimate_drift": the estimator's error less its value at the anchor (estimate - truth - offset). The
    error against the truth is exactly the one against the estimate minus this drift (truth - shifted
    reference = (estimate - reference) - (estimate - truth - offset)), so when a controller tracks its
    estimate closely, its error against the truth is the estimator's drift since the anchor, not the
    estimator's error itself: PX4 SIH's height error differs by ~0.35 m between the ground and the air
    (docs/benchmarks.md "Real PX4")."""
    t = np.asarray(t_s, dtype=float).ravel()
    e = as_matrix(e_p_m, 3)
    ref = as_matrix(p_ref_m, 3)
    tt = np.asarray(t_truth_s, dtype=float).ravel()
    pt = as_matrix(p_truth_m, 3)
    ok = np.isfinite(tt) & np.all(np.isfinite(pt), axis=1) if len(pt) == len(tt) else np.zeros(0, bool)
    tt, pt = tt[ok], pt[ok]
    order = np.argsort(tt, kind="stable")
    tt, pt = tt[order], pt[order]
    n = min(len(t), len(e), len(ref))
    t, e, ref = t[:n], e[:n], ref[:n]
    use = np.zeros(n, dtype=bool)
    if len(tt) >= 2 and n:
        j = np.searchsorted(tt, t, side="right")  # tt[j-1] <= t < tt[j]
        inside = (j >= 1) & (j < len(tt)) | (t == tt[-1])
        jj = np.clip(j, 1, len(tt) - 1)
        gap = tt[jj] - tt[jj - 1]
        use = inside & (gap <= max_gap_s) & np.isfinite(t) & np.all(np.isfinite(e), axis=1)
        use &= np.all(np.isfinite(ref), axis=1)
    p_true = np.column_stack([np.interp(t[use], tt, pt[:, k]) for k in range(3)]) if use.any() else None
    if p_true is None:
        empty = axis_stats(np.zeros((0, 3)))
        return {
            "position_error": empty,
            "position_error_absolute": empty,
            "anchor_offset_m": [math.nan] * 3,
            "estimate_error": empty,
            "estimate_error_mean_m": [math.nan] * 3,
            "estimate_drift": empty,
            "steps": 0,
            "coverage": 0.0,
            "truth_samples": len(tt),
        }
    r = ref[use]
    off = np.zeros(3) if anchor_offset_m is None else np.asarray(anchor_offset_m, dtype=float).reshape(3)
    return {
        "position_error": axis_stats(p_true - r + off),
        "position_error_absolute": axis_stats(p_true - r),
        "anchor_offset_m": _list(off),
        "estimate_error": axis_stats(e[use] + r - p_true),
        "estimate_error_mean_m": _list(np.mean(e[use] + r - p_true, axis=0)),
        "estimate_drift": axis_stats(e[use] + r - p_true - off),
        "steps": int(np.sum(use)),
        "coverage": float(np.mean(use)),
        "truth_samples": len(tt),
    }


def runs(mask: Any) -> list[tuple[int, int]]:
    """Maximal runs of True as half-open index ranges [start, end)."""
    m = np.asarray(mask, dtype=bool)
    if m.size == 0:
        return []
    padded = np.concatenate([[False], m, [False]]).astype(np.int8)
    edges = np.diff(padded)
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def envelope_stats(t_s: Any, inside: Any, margin: Any = None) -> dict[str, Any]:
    """Time inside the prescribed-performance envelope, violations (count, longest), min margin."""
    t = np.asarray(t_s, dtype=float)
    ins = np.asarray(inside, dtype=bool)
    if ins.size == 0:
        return {
            "time_inside_fraction": NAN,
            "time_outside_s": 0.0,
            "violations": 0,
            "longest_violation_s": 0.0,
            "longest_violation_samples": 0,
            "first_violation_t_s": None,
            "min_margin": NAN,
            "samples": 0,
        }
    w = hold_weights(t)
    total = float(np.sum(w))
    outside = runs(~ins)
    durations = [float(np.sum(w[a:b])) for a, b in outside]
    longest = max(
        range(len(outside)), key=lambda i: (durations[i], outside[i][1] - outside[i][0]), default=None
    )
    frac = float(np.sum(w[ins]) / total) if total > 0 else float(np.mean(ins))
    m = np.asarray(margin, dtype=float) if margin is not None else np.zeros(0)
    m = m[np.isfinite(m)]
    return {
        "time_inside_fraction": frac,
        "time_outside_s": float(np.sum(w[~ins])),
        "violations": len(outside),
        "longest_violation_s": durations[longest] if longest is not None else 0.0,
        "longest_violation_samples": (outside[longest][1] - outside[longest][0])
        if longest is not None
        else 0,
        "first_violation_t_s": float(t[outside[0][0]]) if outside else None,
        "min_margin": float(np.min(m)) if m.size else NAN,
        "samples": int(ins.size),
    }


def phase_at(t_s: Any, phase_t_s: Any, phase_names: Sequence[str]) -> list[str]:
    """The flight phase each sample at ``t_s`` was flown in: the last ``/flight/phase`` change at or
    before it (the runner writes a change before the control step it applies to, with the same t_s);
    "" before the first."""
    t = np.asarray(t_s, dtype=float).ravel()
    pt = np.asarray(phase_t_s, dtype=float).ravel()
    if pt.size == 0 or t.size == 0:
        return [""] * int(t.size)
    pt = np.maximum.accumulate(np.where(np.isfinite(pt), pt, -np.inf))  # (a clock step back: held)
    idx = np.searchsorted(pt, t, side="right") - 1
    return [phase_names[i] if i >= 0 else "" for i in idx.tolist()]


def breach_stats(
    t_s: Any, phases: Sequence[str], inside: Any, margin: Any, bounds: tuple[Any, Any, Any] | None = None
) -> dict[str, Any]:
    """The breach vocabulary (offboard/flight/breach.py) over a log's control steps: the same counter the
    flight ran, fed the logged steps (a step with a non-finite margin is one whose input was not finite:
    the flight does not count it either). ``bounds``: (errors (N, 6), lower (N, 6), upper (N, 6)) per
    step, for the time outside per channel."""
    from offboard.flight.breach import count_breaches, outside_channels

    t = np.asarray(t_s, dtype=float).ravel()
    ins = np.asarray(inside, dtype=bool).ravel()
    m = np.asarray(margin, dtype=float).ravel()
    n = min(t.size, ins.size, len(phases))
    ok = np.isfinite(t[:n]) & (np.isfinite(m[:n]) if m.size >= n else True)
    keep = np.flatnonzero(ok).tolist()
    chans: list[tuple[int, ...]] = [()] * len(keep)
    if bounds is not None and all(len(b) >= n for b in bounds):
        e, lo, up = (as_matrix(b, 6) for b in bounds)
        chans = [() if ins[i] else outside_channels(e[i], lo[i], up[i]) for i in keep]
    c = count_breaches([t[i] for i in keep], [phases[i] for i in keep], [bool(ins[i]) for i in keep], chans)
    return {
        **c.to_json(),
        "outside_by_channel_s": c.by_channel(),
        "tracking_time_s": round(c.tracking_time_s, 6),
        "tracking_steps": c.tracking_steps,
    }


def vector_stats(x: Any, width: int = 3) -> dict[str, Any]:
    """Mean, RMS and max |x| per component, plus the final value."""
    a = as_matrix(x, width)
    if len(a) == 0:
        nan = [NAN] * width
        return {"mean": nan, "rms": nan, "max_abs": nan, "final": nan, "n": 0}
    with np.errstate(all="ignore"):
        return {
            "mean": _list(np.nanmean(a, axis=0)),
            "rms": _list(np.sqrt(np.nanmean(a * a, axis=0))),
            "max_abs": _list(np.nanmax(np.abs(a), axis=0)),
            "final": _list(a[-1]),
            "n": len(a),
        }


def critic_stats(
    weights: Sequence[Sequence[float]], lambda_min_N: Any, clip_count: Any, saturated: Any
) -> dict[str, Any]:
    """Critic weight norm (initial, final, max), lambda_min(N) (min, final; NaN ignored), clips and
    saturation."""
    norms = np.array([float(np.linalg.norm(np.asarray(w, dtype=float))) if len(w) else NAN for w in weights])
    lam = np.asarray(lambda_min_N, dtype=float)
    lam_f = lam[np.isfinite(lam)]
    clips = np.asarray(clip_count, dtype=float)
    sat = np.asarray(saturated, dtype=bool)
    finite_norms = norms[np.isfinite(norms)] if norms.size else norms
    return {
        "n": len(weights),
        "n_weights": len(weights[-1]) if len(weights) else 0,
        "weights_final": [float(v) for v in weights[-1]] if len(weights) else [],
        "weight_norm_initial": float(norms[0]) if norms.size else NAN,
        "weight_norm_final": float(norms[-1]) if norms.size else NAN,
        "weight_norm_max": float(np.max(finite_norms)) if finite_norms.size else NAN,
        "lambda_min_N_min": float(np.min(lam_f)) if lam_f.size else NAN,
        "lambda_min_N_final": float(lam_f[-1]) if lam_f.size else NAN,
        "clip_count": int(np.max(clips[np.isfinite(clips)])) if np.isfinite(clips).any() else 0,
        "saturated_fraction": float(np.mean(sat)) if sat.size else NAN,
    }


def effort_stats(t_s: Any, accel_mps2: Any, saturated: Any = None) -> dict[str, Any]:
    """Acceleration effort of the sent setpoints: RMS per axis and of the norm, max norm, the integral of
    |a|^2 over time (m^2/s^3), and the fraction of control steps whose setpoint was saturated."""
    a = as_matrix(accel_mps2, 3)
    sat = np.asarray(saturated if saturated is not None else [], dtype=bool)
    if len(a) == 0:
        return {
            "rms_mps2": [NAN] * 3,
            "rms_norm_mps2": NAN,
            "max_norm_mps2": NAN,
            "integral_sq_m2ps3": NAN,
            "saturation_fraction": float(np.mean(sat)) if sat.size else NAN,
            "n": 0,
        }
    w = hold_weights(np.asarray(t_s, dtype=float))
    sq = np.sum(a * a, axis=1)
    return {
        "rms_mps2": _list(np.sqrt(np.mean(a * a, axis=0))),
        "rms_norm_mps2": float(np.sqrt(np.mean(sq))),
        "max_norm_mps2": float(np.sqrt(np.max(sq))),
        "integral_sq_m2ps3": float(np.sum(sq * w)),
        "saturation_fraction": float(np.mean(sat)) if sat.size else NAN,
        "n": len(a),
    }


def _ms_stats(x_s: np.ndarray) -> dict[str, float]:
    x = x_s[np.isfinite(x_s)]
    if x.size == 0:
        return {"p50": NAN, "p99": NAN, "max": NAN, "mean": NAN}
    ms = x * 1e3
    return {
        "p50": float(np.percentile(ms, 50)),
        "p99": float(np.percentile(ms, 99)),
        "max": float(np.max(ms)),
        "mean": float(np.mean(ms)),
    }


def loop_stats(dt_s: Any, compute_s: Any, missed: Any) -> dict[str, Any]:
    """Control loop timing in ms (p50, p99, max, mean of dt and of compute time) and missed deadlines
    (``missed`` per step is a count or a flag; they are summed)."""
    dt = np.asarray(dt_s, dtype=float)
    comp = np.asarray(compute_s, dtype=float)
    miss = np.asarray(missed, dtype=float)
    return {
        "dt_ms": _ms_stats(dt),
        "compute_ms": _ms_stats(comp),
        "misses": int(np.sum(miss[np.isfinite(miss)])) if miss.size else 0,
        "steps": int(dt.size),
    }


def change_timeline(t_s: Any, **columns: Sequence[Any]) -> list[dict[str, Any]]:
    """One entry at the first sample and at every sample where any of the columns changes value."""
    t = list(np.asarray(t_s, dtype=float))
    names = list(columns)
    out: list[dict[str, Any]] = []
    prev: tuple[Any, ...] | None = None
    for i, ti in enumerate(t):
        cur = tuple(columns[n][i] for n in names)
        if cur != prev:
            out.append({"t_s": float(ti), **dict(zip(names, cur, strict=True))})
            prev = cur
    return out


def topic_stats(log_time_ns: Any, min_gap_s: float = 0.1) -> dict[str, Any]:
    """Count, mean rate, max gap and the number of gaps of one topic.

    A gap is an interval over 2.5x the median interval (two or more consecutive messages missing at a
    steady rate; one missing message, 2x, is within what scheduling jitter can also produce) and over
    ``min_gap_s`` (so bursty topics such as raw MAVLink, with many near-zero intervals, do not count every
    pause between bursts)."""
    t = np.asarray(log_time_ns, dtype=np.int64)
    n = int(t.size)
    if n < 2:
        return {"count": n, "rate_hz": NAN, "duration_s": 0.0, "max_gap_s": NAN, "gaps": 0}
    d = np.diff(t).astype(float) * 1e-9
    span = float(t[-1] - t[0]) * 1e-9
    med = float(np.median(d))
    return {
        "count": n,
        "rate_hz": (n - 1) / span if span > 0 else NAN,
        "duration_s": span,
        "max_gap_s": float(np.max(d)),
        "gaps": int(np.sum(d > max(2.5 * med, min_gap_s))),
    }


def mavlink_loss(sysid: Any, compid: Any, msgid: Any, seq: Any) -> dict[str, Any]:
    """MAVLink packet loss from sequence gaps, in arrival order.

    Each sender (sysid, compid) numbers its packets 0..255 across all its messages. Against the newest
    sequence number seen from that sender, a packet ``d = (seq - newest - 1) mod 256`` ahead means ``d``
    packets were lost; one that is behind (d >= 128) arrived late (reordered) and fills a gap counted
    before; ``seq == newest`` is a duplicate. Losses cannot be attributed to a message id exactly (the
    lost packets are gone), so each sender's losses are shared among its message ids in proportion to how
    many of each arrived ("lost_estimate").

    Damaged input is bounded, not trusted: rows whose sysid, compid or seq is not an integer in 0..255 or
    whose msgid is not one in 0..2^24-1 (a NaN, a garbled number) are left out and counted as "invalid";
    a sequence number that steps far from the newest and that the next packet contradicts is an outlier
    (left out), and a packet far behind the newest is a jump of the sequence, not a late arrival (see
    ``_sequence_loss``). So ``lost`` grows by at most 127 per sequence break, ``loss_fraction`` stays in
    [0, 1], and one damaged number costs nothing.
    """
    cols = [np.asarray(x, dtype=float).ravel() for x in (sysid, compid, msgid, seq)]
    n = min(c.size for c in cols)
    cols = [c[:n] for c in cols]
    ok = np.ones(n, dtype=bool)
    for c, hi in zip(cols, (255, 255, (1 << 24) - 1, 255), strict=True):
        ok &= np.isfinite(c) & (c >= 0) & (c <= hi) & (c == np.floor(c))
    sys_a, comp_a, mid_a, seq_a = (c[ok].astype(np.int64) for c in cols)
    invalid = int(n - np.count_nonzero(ok))
    senders: dict[str, dict[str, Any]] = {}
    by_msgid: dict[int, dict[str, float]] = {}
    for s, c in sorted(set(zip(sys_a.tolist(), comp_a.tolist(), strict=True))):
        sel = (sys_a == s) & (comp_a == c)
        lost, reordered, duplicates, outliers, jumps = _sequence_loss(seq_a[sel].tolist())
        received = int(np.sum(sel))
        senders[f"{s}/{c}"] = {
            "received": received,
            "lost": lost,
            "loss_fraction": lost / (lost + received) if lost + received else NAN,
            "reordered": reordered,
        }
        if duplicates:
            senders[f"{s}/{c}"]["duplicates"] = duplicates
        if outliers:
            senders[f"{s}/{c}"]["outliers"] = outliers
        if jumps:
            senders[f"{s}/{c}"]["sequence_jumps"] = jumps
        ids, counts = np.unique(mid_a[sel], return_counts=True)
        for mid, cnt in zip(ids.tolist(), counts.tolist(), strict=True):
            entry = by_msgid.setdefault(int(mid), {"received": 0, "lost_estimate": 0.0})
            entry["received"] += cnt
            entry["lost_estimate"] += lost * cnt / received
    for entry in by_msgid.values():
        tot = entry["received"] + entry["lost_estimate"]
        entry["loss_fraction"] = entry["lost_estimate"] / tot if tot else NAN
    received_total = int(seq_a.size)
    lost_total = sum(v["lost"] for v in senders.values())
    return {
        "received": received_total,
        "lost": lost_total,
        "loss_fraction": lost_total / (lost_total + received_total) if received_total + lost_total else NAN,
        "senders": senders,
        "by_msgid": {str(k): v for k, v in sorted(by_msgid.items())},
        "invalid": invalid,
    }


REORDER_WINDOW = 16  # packets: how far a sequence number can plausibly step (late packets, short losses)


def _sequence_loss(seqs: list[int]) -> tuple[int, int, int, int, int]:
    """(lost, reordered, duplicates, outliers, jumps) for one sender's sequence numbers in arrival order.

    A step of more than ``REORDER_WINDOW`` (ahead or behind) that the next packet contradicts, by
    continuing from before it (``7, 200, 9``: 200 is 8 with a damaged number), or that no packet follows,
    is an outlier: its number is left out, the packet still fills the gap it leaves. A step
    ahead that the next packet confirms is a real gap (lost packets); a step far behind that it confirms
    is a jump of the sequence (a sender restart, a damaged stretch): counting resumes from there."""
    lost = reordered = duplicates = outliers = jumps = 0
    newest: int | None = None
    pending = 0  # outliers just left out: packets that arrived, so they fill the gap they leave
    for i, q in enumerate(seqs):
        if newest is None:
            newest = q
            continue
        d = (q - newest - 1) % 256  # packets skipped ahead; 255 = duplicate, 254 = one behind, ...
        if d > REORDER_WINDOW and 255 - d > REORDER_WINDOW:
            d_next = (seqs[i + 1] - newest - 1) % 256 if i + 1 < len(seqs) else None
            if d_next is None or d_next <= REORDER_WINDOW or 255 - d_next <= REORDER_WINDOW:
                outliers += 1
                pending += 1
                continue
        if d == 255:
            duplicates += 1
        elif d < 128:
            lost += d - min(d, pending)
            newest = q
        elif 255 - d <= REORDER_WINDOW:  # a late packet filling a gap counted before
            reordered += 1
            lost = max(0, lost - 1)
        else:
            jumps += 1
            newest = q
        pending = 0
    return lost, reordered, duplicates, outliers, jumps


def finite_or_none(value: Any) -> Any:
    """Recursively replace NaN/inf by None (for JSON output)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_none(v) for v in value]
    if isinstance(value, np.generic):
        return finite_or_none(value.item())
    return value


__all__ = [
    "as_matrix",
    "axis_stats",
    "breach_stats",
    "change_timeline",
    "critic_stats",
    "effort_stats",
    "envelope_stats",
    "finite_or_none",
    "hold_weights",
    "loop_stats",
    "mavlink_loss",
    "phase_at",
    "runs",
    "topic_stats",
    "truth_errors",
    "vector_stats",
]
