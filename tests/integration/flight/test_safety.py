"""Issue 12's flight-safety defects, flown in process on a real sim_bridge Simulation through
tests/helpers/faulty_link.py (simulated time): invalid telemetry, the vehicle's clock wrapping or
restarting, a link outage shorter and longer than the link-loss timeout, added latency, and the flight's
statistics against its log. docs/safety.md describes the rules these flights check."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from offboard.clock import MS_WRAP
from offboard.config import GROUND_HOLD_S, FlightPlan, load_plan
from offboard.flight.machine import Phase
from offboard.flight.runner import FlightRunner
from offboard.flight.session import EXIT_ABORTED, EXIT_BREACH, print_result
from offboard.recording.reader import read_log
from offboard.review.summary import render_text, review
from offboard.transport.link import MAV_LANDED_STATE_ON_GROUND
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.faulty_link import FaultyInProcessLink
from tests.helpers.paths import FLIGHTS

TAKEOFF_S, SETTLE_S = 3.0, 0.5


def _plan(name: str = "hover", duration_s: float | None = 6.0, **failsafe: Any) -> FlightPlan:
    plan = load_plan(FLIGHTS / f"{name}.toml")
    p = dataclasses.replace(
        plan.plan,
        takeoff_duration_s=TAKEOFF_S,
        settle_s=SETTLE_S,
        duration_s=duration_s if duration_s is not None else plan.plan.duration_s,
    )
    return dataclasses.replace(plan, plan=p, failsafe=dataclasses.replace(plan.failsafe, **failsafe))


def _fly(plan: FlightPlan, sim: Simulation, log: Path | None = None, **faults: Any) -> tuple[Any, Any]:
    link = FaultyInProcessLink(sim, position_rate_hz=plan.controller.rate_hz, **faults)
    runner = FlightRunner(plan, link, log_path=log, record_raw=False)
    return runner.run(), link


def _events(log: Path) -> list[str]:
    return [m["message"] for m in read_log(log).messages("/events")]


def _track_start_s(sim_boot_s: float = 0.0) -> float:
    """Roughly when tracking starts in simulated time (prestream, OFFBOARD, arm, ground hold, takeoff,
    settle)."""
    return sim_boot_s + 1.5 + GROUND_HOLD_S + TAKEOFF_S + SETTLE_S


@pytest.mark.parametrize(
    ("bad", "why"),
    [((math.nan, math.nan, math.nan), "non-finite position"), ((1e38, -1e38, 1e38), "position beyond")],
)
def test_invalid_positions_in_flight_are_never_fed_and_end_in_an_abort(
    tmp_path: Path, bad: tuple[float, float, float], why: str
) -> None:
    """Defect 3: every position NaN (or +-1e38) ended `completed` with 0 samples (or commanded the tilt
    limit). Now: not a position, the link-loss path, and an abort naming the cause."""
    sim = Simulation(SimConfig(seed=2))
    log = tmp_path / "bad.mcap"
    res, _ = _fly(
        _plan(link_loss_timeout_s=2.0),
        sim,
        log,
        corrupt=lambda p, v: (np.array(bad), v),
        corrupt_from_s=_track_start_s() + 1.0,
    )
    assert res.outcome == "aborted"
    assert "no valid position from the vehicle for 2.0 s" in res.reason, res.reason
    assert "asked the vehicle to land" in res.reason
    assert res.extra["invalid_telemetry"] > 50 and res.extra["invalid_steps"] == 0
    # the controller never saw the bad numbers: every logged error is small
    errs = [m["position_m"] for m in read_log(log).messages("/control/error")]
    assert errs and max(abs(x) for e in errs for x in e) < 1.0
    texts = _events(log)
    assert sum(f"invalid telemetry ({why}" in t for t in texts) == 1, texts
    assert any("phase link_lost" in t for t in texts)
    assert sim.mode == "AUTO.LAND" or not sim.armed  # the vehicle was told to land, and does
    assert res.vehicle_left.startswith(("landing", "landed")), res.vehicle_left


def test_all_positions_nan_from_the_start_aborts_with_no_samples_and_nothing_sent() -> None:
    sim = Simulation(SimConfig(seed=2))
    plan = dataclasses.replace(
        _plan(), failsafe=dataclasses.replace(_plan().failsafe, position_timeout_s=1.0)
    )
    res, link = _fly(plan, sim, corrupt=lambda p, v: (np.full(3, math.nan), v), corrupt_from_s=0.0)
    assert res.outcome == "aborted" and "no valid LOCAL_POSITION_NED" in res.reason and res.samples == 0
    assert not sim.armed and link.setpoints_sent == 0
    assert res.vehicle_left == "landed, disarmed"


def test_time_boot_ms_wrapping_in_flight_is_not_a_reboot(tmp_path: Path) -> None:
    """Defect 4: the 32-bit millisecond counter wraps mid-flight (4294967295 -> 0): the flight goes on."""
    sim = Simulation(SimConfig(seed=4))
    wrap_at_s = _track_start_s() + 2.0
    offset = MS_WRAP - int(wrap_at_s * 1000)

    def boot(t_s: float, ms: int) -> int:
        return (ms + offset) % MS_WRAP

    log = tmp_path / "wrap.mcap"
    res, _ = _fly(_plan(), sim, log, boot_ms=boot)
    assert res.outcome == "completed", res.reason
    assert not sim.armed and sim.landed_state == MAV_LANDED_STATE_ON_GROUND
    stamps = [m["time_boot_ms"] for m in read_log(log).messages("/vehicle/local_position")]
    assert min(stamps) < 60_000 and max(stamps) > MS_WRAP - 60_000  # it did wrap in flight
    dts = np.diff([m["t_s"] for m in read_log(log).messages("/loop/timing")])
    assert dts.max() < 0.05  # no jump and no stall of the controller's clock at the wrap


def test_a_reboot_in_flight_aborts_with_hold_and_says_what_the_vehicle_was_left_in(tmp_path: Path) -> None:
    """Defect 4: the reboot abort sent no Hold and left the vehicle armed in OFFBOARD."""
    sim = Simulation(SimConfig(seed=4))
    reboot_at_s = _track_start_s() + 1.0

    def boot(t_s: float, ms: int) -> int:  # the vehicle's clock starts again from 0 (a reboot)
        return ms if t_s < reboot_at_s else int((t_s - reboot_at_s) * 1000) + 1

    log = tmp_path / "reboot.mcap"
    res, _ = _fly(_plan(), sim, log, boot_ms=boot)
    assert res.outcome == "aborted" and "rebooted" in res.reason
    assert sim.mode == "AUTO.LOITER" and sim.armed  # held, not left in OFFBOARD with nobody commanding
    assert res.vehicle_left == "holding in Hold mode, armed"
    assert any("command hold" in t for t in _events(log))


def test_a_2_s_outage_in_flight_holds_then_resumes_and_completes(tmp_path: Path) -> None:
    """Defect 5: a 2 s outage ended the mission and left the vehicle hovering with nobody commanding it."""
    sim = Simulation(SimConfig(seed=5))
    log = tmp_path / "outage.mcap"
    start = _track_start_s() + 1.0
    res, link = _fly(_plan(duration_s=5.0), sim, log, outages=[(start, 2.0)])
    texts = _events(log)
    assert res.flown, (res.reason, texts)
    assert not sim.armed and sim.landed_state == MAV_LANDED_STATE_ON_GROUND
    assert res.vehicle_left == "landed, disarmed"
    # blind re-sends until stale_telemetry_s (0.5 s at 50 Hz), then nothing until telemetry returned
    assert 0 < link.lost_setpoints <= 0.5 * 50 + 2
    assert any("phase link_lost" in t for t in texts) and any("phase resume" in t for t in texts)
    assert any("resuming track" in t for t in texts)
    # the vehicle held on its own during the outage (our Hold could not get through, so PX4's offboard-loss
    # failsafe: Position mode), then flew OFFBOARD again until the landing
    modes = [k for k, _ in itertools.groupby(m["mode"] for m in read_log(log).messages("/vehicle/status"))]
    assert modes[:5] == ["AUTO.LOITER", "OFFBOARD", "POSCTL", "OFFBOARD", "AUTO.LAND"], modes


def test_an_outage_longer_than_the_timeout_asks_the_link_loss_action(tmp_path: Path) -> None:
    sim = Simulation(SimConfig(seed=5))
    log = tmp_path / "lost.mcap"
    start = _track_start_s() + 1.0
    res, _ = _fly(_plan(link_loss_timeout_s=2.0, link_loss_action="hold"), sim, log, outages=[(start, 60.0)])
    assert res.outcome == "aborted" and "link_loss_timeout_s = 2" in res.reason, res.reason
    assert "asked the vehicle to hold" in res.reason
    assert res.vehicle_left.startswith("unknown (no telemetry for"), res.vehicle_left
    # nobody commands it, and it is not left in OFFBOARD: PX4's own offboard-loss failsafe (or our Hold)
    for _ in range(100):
        sim.step(0.02)
    assert sim.mode != "OFFBOARD"
    code = print_result(res, True, "fly")
    assert code == EXIT_ABORTED


def test_latency_that_breaks_the_envelope_ends_completed_with_breach_exit_3(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Defect 5: 200 ms of latency gave hundreds of envelope violations, yet exit 0."""
    sim = Simulation(SimConfig(seed=6))
    log = tmp_path / "late.mcap"
    res, _ = _fly(_plan("figure8", duration_s=None), sim, log, delay_samples=10)
    assert res.outcome == "completed_with_breach", (res.outcome, res.reason, res.envelope_violations)
    assert res.tracking_violations > 0 and res.vehicle_left == "landed, disarmed"
    code = print_result(res, False, "fly")
    out, err = capsys.readouterr()
    assert code == EXIT_BREACH
    assert "outcome: completed_with_breach" in out and "vehicle left: landed, disarmed" in out
    assert f"the envelope was not kept: {res.tracking_violations} envelope violation(s)" in err
    # `offboard review` reads the outcome back from the log
    text = render_text(review(read_log(log)))
    assert "outcome: completed_with_breach (landed and disarmed); vehicle left: landed, disarmed" in text


def test_the_results_statistics_are_those_of_the_log(tmp_path: Path) -> None:
    """The running accumulators (no list per control step) give the log's numbers."""
    sim = Simulation(SimConfig(seed=7))
    log = tmp_path / "stats.mcap"
    res, _ = _fly(_plan("figure8", duration_s=None), sim, log, delay_samples=6)
    r = read_log(log)
    phases = [(m["t_s"], m["phase"]) for m in r.messages("/flight/phase")]
    t0 = next(t for t, ph in phases if ph == Phase.TRACK.value)
    t1 = next(t for t, ph in phases if t > t0 and ph != Phase.TRACK.value)
    err = np.array([m["position_m"] for m in r.messages("/control/error") if t0 <= m["t_s"] < t1])
    env = [m["inside"] for m in r.messages("/control/envelope") if t0 <= m["t_s"] < t1]
    assert res.samples == len(err) > 100
    np.testing.assert_allclose(res.rms_position_m, np.sqrt(np.mean(err**2, axis=0)), rtol=1e-12)
    np.testing.assert_allclose(res.max_position_m, np.max(np.abs(err), axis=0), rtol=0)
    assert res.tracking_violations == env.count(False)
    summary = r.metadata["summary"]
    assert summary["outcome"] == res.outcome
    assert summary["vehicle_left"] == res.vehicle_left
