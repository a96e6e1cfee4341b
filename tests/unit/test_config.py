"""Flight-plan loading: shipped plans load; each mistake is one ConfigError naming file, table, key."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import offboard.trajectory as tr
from offboard.config import load_plan
from offboard.errors import ConfigError
from offboard.flight.reference import plan_trajectory, track_duration_s
from tests.helpers.paths import FLIGHTS

MIN = '[trajectory]\nkind = "hover"\n[plan]\nduration_s = 5.0\n'


@pytest.mark.parametrize("name", ["hover", "square", "figure8", "paper_example2"])
def test_shipped_plans_load(name: str) -> None:
    plan = load_plan(FLIGHTS / f"{name}.toml")
    assert plan.name == name
    assert set(plan.envelope.channels) == {"px", "py", "pz", "vx", "vy", "vz"}
    flat = plan.flatten()
    assert flat["trajectory.kind"] == plan.trajectory.kind
    assert flat["failsafe.stale_telemetry_s"] == "0.5"


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "p.toml"
    p.write_text(text)
    return p


def test_minimal_plan_takes_defaults_and_the_file_stem_as_name(tmp_path: Path) -> None:
    plan = load_plan(_write(tmp_path, MIN))
    assert plan.name == "p"
    assert plan.controller.variant == "ppc" and plan.controller.rate_hz == 50.0
    assert plan.failsafe.stale_telemetry_s == 0.5
    assert plan.envelope.channels == {}


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        (MIN + "[controller]\nrate_hz = 300\n", "[controller] rate_hz: must be in [1, 250] Hz"),
        (MIN + "[controller]\nrat_hz = 50\n", "[controller] rat_hz: unknown key"),
        (MIN + '[controller]\nrate_hz = "fast"\n', "[controller] rate_hz: expected a number, got string"),
        (
            MIN + '[controller]\nvariant = "lqr"\n',
            "[controller] variant: must be one of ppc, paper, wppc, pid",
        ),
        (MIN + '[failsafe]\non_breach = "panic"\n', "[failsafe] on_breach: must be"),
        (MIN + "[failsafe]\nstale_telemetry_s = -1\n", "[failsafe] stale_telemetry_s: must be in"),
        (MIN + "[envelope.pq]\nl_low = 1\n", "[envelope.pq]: unknown channel"),
        (
            MIN + "[envelope.px]\nl_low = 1\nl_up = 1\nth0 = 1\nthinf = 0.2\n",
            "[envelope.px] a_per_s: missing required key",
        ),
        (
            MIN + "[envelope.px]\nl_low = 1\nl_up = 1\nth0 = 0.1\nthinf = 0.2\na_per_s = 1\n",
            "[envelope.px] th0: must be >= thinf",
        ),
        (
            MIN + "[envelope.vz]\nl_low = 0\nl_up = 1\nth0 = 1\nthinf = 0.2\na_per_s = 1\n",
            "[envelope.vz] l_low: must be a finite number > 0",
        ),
        (MIN + "[limits]\ntilt_max_deg = 95\n", "[limits] tilt_max_deg: must be in [1, 89] deg"),
        (MIN + "[limits]\nacc_decouple = 1\n", "[limits] acc_decouple: expected true or false"),
        (MIN + "[wind]\nspeed = 1\n", "[wind]: unknown table"),
        ("[plan]\nduration_s = 5.0\n", "[trajectory]: missing table"),
        ('[trajectory]\nkind = "hover"\n', "[plan] duration_s: is required for a hover plan"),
        ('[trajectory]\nkind = "spiral"\n', "[trajectory] kind: must be one of"),
        (
            '[trajectory]\nkind = "waypoints"\npoints_ned_m = [[1, 2]]\nspeed_mps = 1\n',
            "[trajectory] points_ned_m: expected an array of 3 numbers",
        ),
        (
            '[trajectory]\nkind = "waypoints"\npoints_ned_m = [[1, 2, 0]]\n',
            "[trajectory] speed_mps: give exactly one of speed_mps or segment_s",
        ),
        ('[trajectory]\nkind = "figure8"\nlaps = 1.5\n', "[trajectory] laps: expected an integer, got float"),
        (
            '[trajectory]\nkind = "figure8"\n[plan]\ntakeoff_height_m = 0\n',
            "[plan] takeoff_height_m: must be",
        ),
        ("[trajectory\nkind = 1\n", "invalid TOML"),
        (MIN + "[takeoff]\nground_hold_s = -1\n", "[takeoff] ground_hold_s: must be in [0, 30] s"),
        (MIN + "[takeoff]\nhold = 1\n", "[takeoff] hold: unknown key"),
        (MIN + "[takeoff]\nusde_k_s = 0\n", "[takeoff] usde_k_s: must be in [1e-4, 10] s"),
        (MIN + "[takeoff.envelope.qx]\nl_low = 1\n", "[takeoff.envelope.qx]: unknown channel"),
        (
            MIN + "[takeoff.envelope.px]\nl_low = 1\nl_up = 1\nth0 = 0.1\nthinf = 0.2\na_per_s = 1\n",
            "[takeoff.envelope.px] th0: must be >= thinf",
        ),
    ],
)
def test_mistakes_name_file_table_and_key(tmp_path: Path, text: str, expect: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_plan(path)
    msg = str(info.value)
    assert msg.startswith(str(path) + ": "), msg
    assert expect in msg, msg
    assert "\n" not in msg


@pytest.fixture
def line_kind() -> Iterator[str]:
    """A trajectory kind registered for one test (and removed after): a min-jerk move to end_ned_m."""
    kinds, keys = dict(tr.PLAN_KINDS), dict(tr.PLAN_KEYS)

    def build(v: Mapping[str, Any], duration_s: float | None) -> tr.Trajectory:
        return tr.min_jerk(np.zeros(3), np.array(v["end_ned_m"]), 3.0)

    tr.register(
        tr.PlanKind(
            "line",
            (
                tr.CENTER,
                tr.PlanKey(
                    "end_ned_m", "vec3", (1.0, 0.0, 0.0), lambda v: None if v[2] <= 0 else "must be up"
                ),
            ),
            build,
            check=lambda v: (
                None if v["end_ned_m"] != v["center_ned_m"] else ("end_ned_m", "must not be the centre")
            ),
        )
    )
    try:
        yield "line"
    finally:
        tr.PLAN_KINDS.clear()
        tr.PLAN_KINDS.update(kinds)
        tr.PLAN_KEYS.clear()
        tr.PLAN_KEYS.update(keys)


def test_a_registered_kind_is_a_plan_kind_with_its_keys_and_checks(tmp_path: Path, line_kind: str) -> None:
    """A new trajectory is one registration: the loader takes its kind and keys, checks them, and the flight
    references fly what it builds."""
    plan = load_plan(_write(tmp_path, f'[trajectory]\nkind = "{line_kind}"\nend_ned_m = [0, 2, -1]\n'))
    assert plan.trajectory.values["end_ned_m"] == (0.0, 2.0, -1.0)
    assert plan.flatten()["trajectory.end_ned_m"] == "(0.0, 2.0, -1.0)"
    assert np.allclose(plan_trajectory(plan).sample(5.0).p_ned_m, [0.0, 2.0, -1.0])
    assert track_duration_s(plan) == 3.0
    for body, expect in (
        ("end_ned_m = [0, 0, 1]", "[trajectory] end_ned_m: must be up"),
        ("end_ned_m = [0, 0, 0]\ncenter_ned_m = [0, 0, 0]", "[trajectory] end_ned_m: must not be the centre"),
        ("end_ned_m = [0, 0]", "[trajectory] end_ned_m: expected an array of 3 numbers"),
        ("end = 1", "[trajectory] end: unknown key (allowed: "),
    ):
        with pytest.raises(ConfigError) as info:
            load_plan(_write(tmp_path, f'[trajectory]\nkind = "{line_kind}"\n{body}\n'))
        assert expect in str(info.value), str(info.value)
    with pytest.raises(
        ConfigError, match=r"kind: must be one of hover, waypoints, circle, figure8, paper_example2, line;"
    ):
        load_plan(_write(tmp_path, '[trajectory]\nkind = "spiral"\n'))


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such flight plan"):
        load_plan(tmp_path / "nope.toml")


def test_gains_pass_through_and_scalar_gain_broadcasts(tmp_path: Path) -> None:
    plan = load_plan(
        _write(
            tmp_path, MIN + "[controller]\nk_p_per_s = 1.5\n[controller.gains]\nups = 2.0\nq = [1, 2, 3]\n"
        )
    )
    assert plan.controller.k_p_per_s == (1.5, 1.5, 1.5)
    assert plan.controller.gains == {"ups": 2.0, "q": (1.0, 2.0, 3.0)}


def test_check_warns_for_envelopes_faster_than_the_loop_and_limits_beyond_px4(tmp_path: Path) -> None:
    from offboard.flight.check import check_plan

    text = (FLIGHTS / "hover.toml").read_text()
    ok = check_plan(load_plan(FLIGHTS / "hover.toml"), disturbance="none")
    assert ok.warnings == []
    # the paper's own decay rate on vx (a = 3 1/s) against the default gains min(K_p, K_v) = 1 1/s
    fast = text.replace(
        "[envelope.vx]\nl_low = 1.0\nl_up = 1.0\nth0 = 2.0\nthinf = 0.6\na_per_s = 0.5",
        "[envelope.vx]\nl_low = 1.0\nl_up = 1.0\nth0 = 2.0\nthinf = 0.6\na_per_s = 3.0",
    )
    fast = fast.replace("tilt_max_deg = 35.0", "tilt_max_deg = 60.0")
    fast = fast.replace("stale_telemetry_s = 0.5", "stale_telemetry_s = 1.0")
    assert fast != text
    rep = check_plan(load_plan(_write(tmp_path, fast)), disturbance="none")
    joined = "\n".join(rep.warnings)
    assert "[envelope.vx] a_per_s = 3 1/s shrinks faster than the closed loop" in joined
    assert "min(K_p, K_v) = 1 1/s" in joined
    assert "[limits] tilt_max_deg = 60 is beyond PX4's MPC_TILTMAX_AIR" in joined
    assert "[failsafe] stale_telemetry_s = 1 s is not shorter than PX4's COM_OF_LOSS_T" in joined
    # gains in the plan move the bound: with K_p = K_v = 4 the same envelope is fine
    tuned = fast.replace("rate_hz = 50\n", "rate_hz = 50\nk_p_per_s = 4.0\nk_v_per_s = 4.0\n", 1)
    rep = check_plan(load_plan(_write(tmp_path, tuned)), disturbance="none")
    assert not any("shrinks faster" in w for w in rep.warnings)


def test_unknown_controller_gain_is_a_config_error(tmp_path: Path) -> None:
    from offboard.flight.check import check_plan

    text = (
        (FLIGHTS / "hover.toml")
        .read_text()
        .replace("rate_hz = 50\n", "rate_hz = 50\n[controller.gains]\nbarrier_gain_w = 0.2\n")
    )
    assert "barrier_gain_w" in text
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError, match=r"\[controller.gains\] barrier_gain_w: unknown gain"):
        check_plan(load_plan(path))


def test_check_warns_when_the_envelope_is_tighter_than_the_lag_and_disturbance_allow(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The feasibility verdict (control/feasibility.py) with its numbers: keepable, marginal, not."""
    import json

    from offboard import cli
    from offboard.flight.check import check_plan

    hover = load_plan(FLIGHTS / "hover.toml")
    calm = check_plan(hover, disturbance="none")
    assert calm.warnings == [] and calm.verdict is not None and calm.verdict.verdict == "keepable"
    # +-0.3 m, +-0.6 m/s against the paper's d_v(t): px kept only with the barrier's added gain, vy within
    # the model's accuracy of its bound
    rep = check_plan(hover)  # the default: what demo flies
    assert rep.verdict is not None and rep.verdict.verdict == "marginal", rep.warnings
    assert [c.channel for c in rep.verdict.worst()] == ["vy"]
    px = rep.info["feasibility"]["channels"]["px"]
    assert px["margin_nominal"] < 0.0 < px["margin"] < 0.5
    assert rep.info["disturbance"] == "paper d_v"
    text = (FLIGHTS / "hover.toml").read_text()
    tight = text.replace(
        "[envelope.px]\nl_low = 1.0\nl_up = 1.0\nth0 = 1.0\nthinf = 0.3",
        "[envelope.px]\nl_low = 1.0\nl_up = 1.0\nth0 = 1.0\nthinf = 0.05",
    )
    assert tight != text
    assert check_plan(load_plan(_write(tmp_path, tight)), disturbance="none").warnings == []
    rep = check_plan(load_plan(_write(tmp_path, tight)), disturbance="paper")  # +-5 cm against d_v(t)
    px = [w for w in rep.warnings if "[envelope.px] not keepable: final half-width 0.05 m" in w]
    assert len(px) == 1 and "lag 0.106 s, dead time 0.04 s at 50 Hz" in px[0], rep.warnings
    est = rep.info["disturbance_error_estimate"][0][0]
    assert 0.05 < est < 1.0 and f"at the gain ceiling: {est:.2g})" in px[0]
    assert rep.info["feasibility"]["channels"]["px"]["verdict"] == "not_keepable"
    # a slower vehicle (0.25 s) leaves larger errors
    slow = text.replace(
        "rate_hz = 50\n", "rate_hz = 50\n[controller.gains]\nvehicle_tau_s = [0.25, 0.25, 0.1]\n", 1
    )
    rep = check_plan(load_plan(_write(tmp_path, slow)), disturbance="paper")
    assert any("[envelope.px]" in w and "lag 0.25 s" in w for w in rep.warnings)
    assert rep.info["disturbance_error_estimate"][0][0] > est
    # gains beyond what the vehicle's lag allows even without the barrier
    hot = text.replace("rate_hz = 50\n", "rate_hz = 50\nk_p_per_s = 4.0\nk_v_per_s = 8.0\n", 1)
    rep = check_plan(load_plan(_write(tmp_path, hot)), disturbance="none")
    assert any("axis x: the gains K_p = 4, K_v = 8 1/s lack the stated margin" in w for w in rep.warnings)
    assert cli.main(["check", str(FLIGHTS / "figure8.toml"), "--json", "--disturbance", "paper"]) == 0
    obj = json.loads(capsys.readouterr().out)
    ga, gb = obj["gain_ceiling_per_s"][0]
    assert 1.0 <= ga < 5.0 and 1.8 <= gb < 9.0 and obj["disturbance"] == "paper d_v"
    with pytest.raises(ConfigError, match="unknown disturbance"):
        check_plan(hover, disturbance="tornado")


def test_takeoff_table_defaults_and_overrides(tmp_path: Path) -> None:
    """[takeoff]: the ground hold (default 6 s) and the take-off envelope (constant 0.3 m / 0.8 m/s where
    a channel is not given), flattened into the log's config record."""
    plan = load_plan(_write(tmp_path, MIN))
    assert plan.takeoff.ground_hold_s == 6.0 and plan.takeoff.usde_k_s == 0.08
    assert [e.th0 for e in plan.takeoff.envelopes] == [0.3] * 3 + [0.8] * 3
    assert all(e.th0 == e.thinf for e in plan.takeoff.envelopes)
    text = MIN + "[takeoff]\nground_hold_s = 0\n[takeoff.envelope.py]\n"
    text += "l_low = 1\nl_up = 2\nth0 = 1\nthinf = 0.5\na_per_s = 2\n"
    plan = load_plan(_write(tmp_path, text))
    assert plan.takeoff.ground_hold_s == 0.0
    assert plan.takeoff.envelopes[1].l_up == 2.0 and plan.takeoff.envelopes[0].th0 == 0.3
    flat = plan.flatten()
    assert flat["takeoff.ground_hold_s"] == "0.0" and flat["takeoff.envelope.py.l_up"] == "2.0"
