"""The per-variant statistics on hand-made rows, and the results file's resume rules (real files)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from offboard.campaign.results import RUNS, ResultsDir
from offboard.campaign.summary import (
    JSON_KEYS,
    render_table,
    to_json_obj,
    variant_stats,
    win_rate,
    worst_runs,
)
from offboard.errors import OffboardError


def _row(
    variant: str,
    run: int,
    rms: float | None,
    *,
    violated: bool = False,
    aborted: bool = False,
    feasibility: str = "keepable",
) -> dict:
    return {
        "plan_name": "hover",
        "variant": variant,
        "run": run,
        "rms_position_m": rms,
        "violated": violated,
        "violations": 3 if violated else 0,
        "steps_outside": 3 if violated else 0,
        "time_outside_share": 0.06 if violated else 0.0,
        "episodes_outside": 1 if violated else 0,
        "feasibility": feasibility,
        "aborted": aborted,
        "J_common": 2.0 * run,
        "effort": 1.0,
        "position_source": "truth",
    }


ROWS = [
    _row("ppc", 0, 0.1),
    _row("ppc", 1, 0.3, violated=True),
    _row("ppc", 2, 0.2),
    _row("ppc", 3, None, aborted=True, feasibility="not_keepable"),
    _row("px4", 0, 0.2),
    _row("px4", 1, 0.3),
    _row("px4", 2, 0.1, violated=True),
    _row("px4", 3, None, aborted=True, feasibility="not_keepable"),
]


def test_win_rate_is_paired_with_ties_halved_and_aborts_losing() -> None:
    # run 0 win, run 1 tie, run 2 loss, run 3 both aborted: tie -> (1 + 0.5 + 0 + 0.5) / 4
    assert win_rate(ROWS, "ppc") == pytest.approx(0.5)
    assert win_rate(ROWS, "px4") is None
    assert win_rate([r for r in ROWS if r["variant"] == "ppc"], "ppc") is None  # no px4 to pair with
    rows = [*ROWS[:3], _row("ppc", 3, 0.5), *ROWS[4:]]  # ppc completes where px4 aborted: a win
    assert win_rate(rows, "ppc") == pytest.approx(0.625)  # (1 + 0.5 + 0 + 1) / 4


def test_variant_stats_and_the_exact_json_schema() -> None:
    stats = variant_stats(ROWS, ["ppc", "px4"])
    ppc = stats["ppc"]
    assert ppc["runs"] == 4 and ppc["aborted"] == 1
    assert ppc["violation_rate"] == pytest.approx(0.25)
    assert ppc["rms_position_m_p50"] == pytest.approx(0.2)
    assert ppc["rms_position_m_p95"] == pytest.approx(0.29)  # numpy's linear percentile of 0.1, 0.2, 0.3
    assert ppc["J_common_mean"] == pytest.approx(3.0)
    assert ppc["kept_rate"] == pytest.approx(0.5)  # runs 0 and 2 kept; 1 breached, 3 aborted
    assert ppc["episodes_outside_mean"] == pytest.approx(0.25)
    # every statistic again per feasibility verdict of the run
    keep, nk = ppc["by_feasibility"]["keepable"], ppc["by_feasibility"]["not_keepable"]
    assert set(ppc["by_feasibility"]) == {"keepable", "not_keepable"}
    assert keep["runs"] == 3 and keep["kept_rate"] == pytest.approx(2 / 3) and keep["aborted"] == 0
    assert nk["runs"] == 1 and nk["kept_rate"] == 0.0 and nk["aborted"] == 1
    assert keep["win_rate_vs_px4"] == pytest.approx(0.5)  # win, tie, loss: paired within the group
    obj = to_json_obj(4, stats)
    assert set(obj) == {"runs", "variants", "by_feasibility"} and obj["runs"] == 4
    assert set(obj["variants"]) == {"ppc", "px4"}
    for v in obj["variants"].values():
        assert tuple(v) == JSON_KEYS
    assert obj["by_feasibility"]["keepable"]["ppc"]["runs"] == 3
    assert tuple(obj["by_feasibility"]["not_keepable"]["px4"])[1:] == JSON_KEYS
    table = render_table(stats)
    assert "runs `offboard check` calls keepable:" in table and "not keepable:" in table
    assert json.loads(json.dumps(obj)) == obj


def test_worst_runs_prefer_aborted_then_largest_error() -> None:
    worst = worst_runs(ROWS, ["ppc", "px4"])
    assert [(r["variant"], r["run"]) for r in worst] == [("ppc", 3), ("px4", 3)]
    worst = worst_runs([r for r in ROWS if not r["aborted"]], ["ppc"])
    assert worst[0]["run"] == 1


def test_results_resume_skips_a_cut_line_and_refuses_another_spec(tmp_path: Path) -> None:
    res = ResultsDir(tmp_path / "out")
    meta = {"spec_digest": "abc", "vehicle": "sim"}
    assert res.open(meta) == {}
    res.append(ROWS[0])
    res.append({**ROWS[1], "x": float("nan")})  # non-finite numbers are written as null
    with (tmp_path / "out" / RUNS).open("a") as f:
        f.write('{"plan_name": "hover", "variant": "ppc", "ru')  # a run killed mid-write
    done = ResultsDir(tmp_path / "out").open(meta)
    assert set(done) == {("hover", "ppc", 0), ("hover", "ppc", 1)}
    assert done[("hover", "ppc", 1)]["x"] is None
    res.append(ROWS[2])  # the next row after a cut line is on a line of its own
    assert {r["run"] for r in ResultsDir(tmp_path / "out").rows()} == {0, 1, 2}
    with pytest.raises(OffboardError, match="holds a campaign of another spec digest"):
        ResultsDir(tmp_path / "out").open({"spec_digest": "other", "vehicle": "sim"})
    with pytest.raises(OffboardError, match="another vehicle"):
        ResultsDir(tmp_path / "out").open({"spec_digest": "abc", "vehicle": "px4"})
    csv = res.write_csv(res.rows())
    lines = csv.read_text().splitlines()
    assert lines[0].startswith("plan_name,variant,run") and len(lines) == 4
