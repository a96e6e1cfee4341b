"""Per-variant statistics of a campaign's rows (pure): the table, the ``--json`` object and the worst runs.
Definitions in docs/campaigns.md ("The table").

- kept: the fraction of runs that kept the envelope while tracking (``steps_outside == 0``, not aborted);
- time outside: the median over runs of ``time_outside_share`` (the share of tracking time outside the
  envelope) and the mean ``episodes_outside``: the breach vocabulary of flight/breach.py;
- RMS position error p50/p95 over runs, each run's 3-D RMS of truth - reference while tracking (the
  estimate - reference where the vehicle gives no truth);
- mean J_common and mean effort over the runs that have them;
- aborted: runs that aborted (a `completed_with_breach` run flew the plan and counts as flown);
- win rate vs px4: over the paired runs (same plan, same run index), the fraction where the variant's
  RMS error is lower than px4's (a tie counts one half; an aborted run loses to a completed one, two
  aborted runs tie). None for px4 itself or without px4 in the campaign;
- violation rate (alias, one release): the fraction of runs with any step outside in any phase.

Every statistic is given for all runs and again per feasibility verdict of the run (``offboard check`` for
its sampled conditions, the row's ``feasibility``: keepable, marginal, not_keepable), ``by_feasibility``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

Row = Mapping[str, Any]


def _vals(rows: Iterable[Row], key: str) -> list[float]:
    out = []
    for r in rows:
        v = r.get(key)
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
            out.append(float(v))
    return out


def _pct(xs: Sequence[float], q: float) -> float | None:
    return float(np.percentile(xs, q)) if xs else None


def _mean(xs: Sequence[float]) -> float | None:
    return float(np.mean(xs)) if xs else None


def _score(r: Row) -> float:
    """Lower is better: the RMS error, infinite for an aborted run or one without an error."""
    v = r.get("rms_position_m")
    if r.get("aborted") or not isinstance(v, int | float) or not math.isfinite(v):
        return math.inf
    return float(v)


def win_rate(rows: Iterable[Row], variant: str, baseline: str = "px4") -> float | None:
    by: dict[tuple[str, int], dict[str, Row]] = {}
    for r in rows:
        by.setdefault((str(r["plan_name"]), int(r["run"])), {})[str(r["variant"])] = r
    wins = 0.0
    pairs = 0
    for pair in by.values():
        if variant in pair and baseline in pair:
            a, b = _score(pair[variant]), _score(pair[baseline])
            pairs += 1
            wins += 1.0 if a < b else 0.5 if a == b else 0.0
    return wins / pairs if pairs and variant != baseline else None


def _kept(r: Row) -> bool:
    return not r.get("aborted") and r.get("steps_outside") == 0


def _stats(mine: Sequence[Row], rows: Sequence[Row], v: str) -> dict[str, Any]:
    rms = _vals(mine, "rms_position_m")
    sources = sorted({str(r.get("position_source")) for r in mine if r.get("position_source")})
    has_breach = [r for r in mine if "steps_outside" in r]
    return {
        "runs": len(mine),
        "kept_rate": (sum(1 for r in has_breach if _kept(r)) / len(has_breach)) if has_breach else None,
        "time_outside_share_p50": _pct(_vals(mine, "time_outside_share"), 50),
        "steps_outside_mean": _mean(_vals(mine, "steps_outside")),
        "episodes_outside_mean": _mean(_vals(mine, "episodes_outside")),
        "steps_outside_takeoff_mean": _mean(_vals(mine, "steps_outside_takeoff")),
        "violation_rate": (sum(1 for r in mine if r.get("violated")) / len(mine)) if mine else None,
        "rms_position_m_p50": _pct(rms, 50),
        "rms_position_m_p95": _pct(rms, 95),
        "rms_est_m_p50": _pct(_vals(mine, "rms_est_m"), 50),
        "J_common_mean": _mean(_vals(mine, "J_common")),
        "effort_mean": _mean(_vals(mine, "effort")),
        "aborted": sum(1 for r in mine if r.get("aborted")),
        "win_rate_vs_px4": win_rate(rows, v),
        "position_source": "+".join(sources) or None,
    }


FEASIBILITY = ("keepable", "marginal", "not_keepable")


def variant_stats(rows: Sequence[Row], variants: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Per variant: the statistics over all its runs and, under ``by_feasibility``, over the runs of
    each verdict (only the verdicts that occur; rows without one are in the totals only)."""
    out: dict[str, dict[str, Any]] = {}
    groups = {f: [r for r in rows if r.get("feasibility") == f] for f in FEASIBILITY}
    for v in variants:
        out[v] = _stats([r for r in rows if r["variant"] == v], rows, v)
        out[v]["by_feasibility"] = {
            f: _stats([r for r in g if r["variant"] == v], g, v) for f, g in groups.items() if g
        }
    return out


JSON_KEYS = (
    "kept_rate",
    "time_outside_share_p50",
    "episodes_outside_mean",
    "violation_rate",
    "rms_position_m_p50",
    "rms_position_m_p95",
    "J_common_mean",
    "aborted",
    "win_rate_vs_px4",
)


def to_json_obj(runs: int, stats: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """``--json``: ``{"runs": N, "variants": {name: {JSON_KEYS}}, "by_feasibility": {verdict: {name:
    {"runs", JSON_KEYS}}}}`` (None where undefined; by_feasibility only the verdicts that occur)."""
    by: dict[str, dict[str, Any]] = {}
    for v, s in stats.items():
        for f, fs in s.get("by_feasibility", {}).items():
            by.setdefault(f, {})[v] = {"runs": fs["runs"], **{k: fs[k] for k in JSON_KEYS}}
    return {
        "runs": runs,
        "variants": {v: {k: s[k] for k in JSON_KEYS} for v, s in stats.items()},
        "by_feasibility": by,
    }


def _f(v: Any, nd: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, int):
        return str(v)
    return f"{v:.{nd}g}" if abs(v) >= 1e4 else f"{v:.{nd}f}"


def _table_rows(stats: Mapping[str, Mapping[str, Any]], label: str = "") -> list[str]:
    lines = []
    for v, s in stats.items():
        lines.append(
            f"{label + v:<8} {s['runs']:>5} {_f(s['kept_rate'], 2):>5} "
            f"{_f(s['time_outside_share_p50'], 3):>8} {_f(s['episodes_outside_mean'], 1):>6} "
            f"{_f(s['rms_position_m_p50']):>10} "
            f"{_f(s['rms_position_m_p95']):>10} {_f(s['rms_est_m_p50']):>10} "
            f"{_f(s['J_common_mean'], 2):>9} {_f(s['effort_mean'], 1):>9} "
            f"{s['aborted']:>7} {_f(s['win_rate_vs_px4'], 2):>10}"
        )
    return lines


def render_table(stats: Mapping[str, Mapping[str, Any]]) -> str:
    head = (
        f"{'variant':<8} {'runs':>5} {'kept':>5} {'out p50':>8} {'epis.':>6} {'rms p50 m':>10} "
        f"{'rms p95 m':>10} {'est p50 m':>10} {'J_common':>9} {'effort':>9} {'aborted':>7} {'win vs px4':>10}"
    )
    lines = [head, "-" * len(head), *_table_rows(stats)]
    groups = [f for f in FEASIBILITY if any(f in s.get("by_feasibility", {}) for s in stats.values())]
    for f in groups:
        sub = {v: s["by_feasibility"][f] for v, s in stats.items() if f in s.get("by_feasibility", {})}
        lines.append(f"runs `offboard check` calls {f.replace('_', ' ')}:")
        lines += _table_rows(sub, "  ")
    srcs = {s["position_source"] for s in stats.values() if s["position_source"]}
    lines.append(
        "kept: share of runs with no step outside the envelope while tracking; out p50: median share of "
        "tracking time outside (time_outside_share); epis.: mean episodes outside"
        "\nrms: 3-D RMS of position - reference while tracking, against "
        + (", ".join(sorted(srcs)) if srcs else "-")
        + "; est: the same against the estimate (what the controller sees)"
        + "\neffort: integral of |a_sp|^2 sent (px4: the reference's feed-forward only)"
    )
    return "\n".join(lines)


def worst_runs(rows: Sequence[Row], variants: Sequence[str]) -> list[Row]:
    """Per variant the run with the largest score (aborted first, then the largest RMS error)."""
    out = []
    for v in variants:
        mine = [r for r in rows if r["variant"] == v]
        if mine:
            out.append(max(mine, key=lambda r: (_score(r), r.get("steps_outside", 0), -int(r["run"]))))
    return out
