"""The paper's two examples in closed loop (RK4 at 5 ms, 20 s): the must-hold results
(docs/method.md §2; docs/benchmarks.md)."""

from __future__ import annotations

import json

import pytest

from offboard import cli
from offboard.paper import NAMES, SAMPLES, format_table, reproduce


@pytest.fixture(scope="module")
def ex1() -> dict:
    return reproduce("ex1")[0]["results"]


@pytest.fixture(scope="module")
def ex2() -> dict:
    return reproduce("ex2")[0]["results"]


def test_ex1_ppc_stays_inside_and_costs_no_more_than_wppc(ex1: dict) -> None:
    assert ex1["ppc"]["violations"] == 0
    assert ex1["ppc"]["J_common"] <= ex1["wppc"]["J_common"]
    # the paper's own comparison: WPPC leaves the envelope (Figure 7)
    assert ex1["wppc"]["violations"] > 0
    # tracking within 4 s (Figure 2): small residual afterwards
    assert max(ex1["ppc"]["max_after_4s"]) < 0.1
    # disturbance estimated quickly, weights settle (Figures 3 and 6)
    assert ex1["ppc"]["usde_settle_s"] is not None and ex1["ppc"]["usde_settle_s"] < 0.5
    assert ex1["ppc"]["weights_settle_s"] is not None


def test_ex2_ppc_stays_inside(ex2: dict) -> None:
    assert ex2["ppc"]["violations"] == 0
    assert max(ex2["ppc"]["max_after_4s"]) < 0.3
    assert ex2["wppc"]["violations"] > 0


@pytest.mark.xfail(
    strict=True,
    reason="infeasible: inside Example 2's envelopes the integral of e'e is at least ~42.8 for any "
    "controller (paper.ex2_common_cost_lower_bound); wppc's J_common is 41.8",
)
def test_ex2_ppc_costs_no_more_than_wppc(ex2: dict) -> None:
    assert ex2["ppc"]["J_common"] <= ex2["wppc"]["J_common"]


# paper.ex2_common_cost_lower_bound() (about a minute to solve): 29.3 + 9.1 + 4.4 for x, y, z
EX2_COMMON_COST_LOWER_BOUND = 42.8


def test_ex2_ppc_cost_and_effort_near_what_the_envelopes_allow(ex2: dict) -> None:
    """Issue 15: with the gain ceiling ppc stays inside at a cost within 1.2x of the lower bound, and its
    effort is no longer 25x wppc's (it was 1.63e4 against 655)."""
    assert ex2["ppc"]["violations"] == 0
    assert ex2["ppc"]["J_common"] <= 1.2 * EX2_COMMON_COST_LOWER_BOUND
    assert ex2["ppc"]["effort"] <= 10.0 * ex2["wppc"]["effort"]


@pytest.mark.xfail(
    strict=True,
    reason="infeasible: from v(0) = 0 keeping Example 2's px and vx inside needs an x input effort of at "
    "least about 2.5e3 (docs/benchmarks.md, Example 2), against 3 x 655 for wppc",
)
def test_ex2_ppc_effort_within_3x_wppc(ex2: dict) -> None:
    assert ex2["ppc"]["effort"] <= 3.0 * ex2["wppc"]["effort"]


def test_paper_literal_leaves_the_envelope_in_both_examples(ex1: dict, ex2: dict) -> None:
    # docs/method.md §2.2-§2.3: no position feedback and a PPC term that rewards the lower bound
    assert ex1["paper"]["violations"] > ex1["wppc"]["violations"]
    assert ex2["paper"]["violations"] > ex2["wppc"]["violations"]
    assert ex1["paper"]["ln_clips"] > 0 and ex2["paper"]["ln_clips"] > 0


def test_pid_tracks_ex2_without_usde(ex2: dict) -> None:
    assert ex2["pid"]["usde_settle_s"] is None and ex2["pid"]["weights_settle_s"] is None
    assert max(ex2["pid"]["rms_after_4s"][:3]) < 1.0


def test_json_and_table_cli(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["paper", "ex1", "--controllers", "ppc,wppc", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["example"] == "ex1" and obj["dt_s"] == 0.005 and obj["samples"] == SAMPLES == 4001
    for key in (
        "rms_after_4s",
        "max_after_4s",
        "violations",
        "J_common",
        "J_own",
        "effort",
        "usde_settle_s",
        "weights_settle_s",
    ):
        assert key in obj["results"]["ppc"]
    assert set(obj["results"]) == {"ppc", "wppc"}
    table = format_table(obj, NAMES["ex1"])
    assert "violations" in table and "ppc" in table


def test_bad_controllers_is_a_one_line_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["paper", "ex2", "--controllers", "ppc,lqr"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "lqr" in err and "--controllers" in err
    assert cli.main(["paper", "ex1", "--controllers", "pid"]) == 2
    assert "does not apply" in capsys.readouterr().err


def test_plots_are_written(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["paper", "ex1", "--controllers", "ppc,paper", "--plots", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert names == ["ex1_cost.png", "ex1_errors.png", "ex1_usde.png", "ex1_weights.png"]
    assert all(p.stat().st_size > 10_000 for p in tmp_path.glob("*.png"))
    assert "ex1:" in capsys.readouterr().out  # the table was printed too
