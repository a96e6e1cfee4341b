"""Per-variant statistics of a campaign's rows (pure): the table, the ``--json`` object and the worst runs.
Definitions in docs/campaigns.md ("The table").

- violation rate: the fraction of runs with any envelope violation;
- RMS position error p50/p95 over runs, each run's 3-D RMS of truth - reference while tracking (the
  estimate - reference where the vehicle gives no truth);
- mean J_common and mean effort over the runs that have them;
- aborted: runs that aborted (a `completed_with_breach` run flew the plan and counts as flown);
- win rate vs px4: over the paired runs (same plan, same run index), the fraction where the variant's
  RMS error is lower than px4's (a tie counts one half; an aborted run loses to a completed one, two
  aborted runs tie). None for px4 itself or without px4 in the campaign.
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


def variant_stats(rows: Sequence[Row], variants: Sequence[str]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for v in variants:
        mine = [r for r in rows if r["variant"] == v]
        rms = _vals(mine, "rms_position_m")
        sources = sorted({str(r.get("position_source")) for r in mine if r.get("position_source")})
        out[v] = {
            "runs": len(mine),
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
    return out


JSON_KEYS = (
    "violation_rate",
    "rms_position_m_p50",
    "rms_position_m_p95",
    "J_common_mean",
    "aborted",
    "win_rate_vs_px4",
)


def to_json_obj(runs: int, stats: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """``--json``: exactly ``{"runs": N, "variants": {name: {the six JSON_KEYS}}}`` (None where undefined)."""
    return {"runs": runs, "variants": {v: {k: s[k] for k in JSON_KEYS} for v, s in stats.items()}}


def _f(v: Any, nd: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, int):
        return str(v)
    return f"{v:.{nd}g}" if abs(v) >= 1e4 else f"{v:.{nd}f}"


def render_table(stats: Mapping[str, Mapping[str, Any]]) -> str:
    head = (
        f"{'variant':<8} {'runs':>5} {'viol.rate':>9} {'rms p50 m':>10} {'rms p95 m':>10} {'est p50 m':>10} "
        f"{'J_common':>9} {'effort':>9} {'aborted':>7} {'win vs px4':>10}"
    )
    lines = [head, "-" * len(head)]
    for v, s in stats.items():
        lines.append(
            f"{v:<8} {s['runs']:>5} {_f(s['violation_rate'], 2):>9} {_f(s['rms_position_m_p50']):>10} "
            f"{_f(s['rms_position_m_p95']):>10} {_f(s['rms_est_m_p50']):>10} "
            f"{_f(s['J_common_mean'], 2):>9} {_f(s['effort_mean'], 1):>9} "
            f"{s['aborted']:>7} {_f(s['win_rate_vs_px4'], 2):>10}"
        )
    srcs = {s["position_source"] for s in stats.values() if s["position_source"]}
    lines.append(
        "rms: 3-D RMS of position - reference while tracking, against "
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
            out.append(max(mine, key=lambda r: (_score(r), r.get("violations", 0), -int(r["run"]))))
    return out
