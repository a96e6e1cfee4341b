"""Real PX4 v1.16 SITL (SIH) flown by the real client: the runner (MAVLink link, machine, controller,
recorder) or ``offboard fly`` as a subprocess. Each test boots its own PX4 instance (its own number) and
stops it, whatever happens (the ``px4_sitl`` fixture in tests/conftest.py).

Flights: hover, figure-8 and the paper's plan, each landed and disarmed by PX4. Failsafes: the offboard
stream stopping (PX4 falls back to Position after COM_OF_LOSS_T), a pilot's mode change (to Hold) from
the PX4 shell, an arming refusal (ESC check on a vehicle with no ESC telemetry) and Ctrl-C (land, then
disarm).
Plans are shortened (3 s takeoff, 0.5 s settle) to keep the suite at a few minutes on 2 cores.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from offboard.config import FlightPlan, load_plan
from offboard.flight.machine import Phase
from offboard.flight.runner import FlightResult, FlightRunner
from offboard.px4sitl import Px4Sitl, instance_in_use
from offboard.recording.reader import read_log
from offboard.transport.mavlink import MavlinkLink
from tests.helpers.cli import run_offboard
from tests.helpers.interrupt import interrupt_while_tracking
from tests.helpers.paths import ROOT

FLIGHTS = ROOT / "flights"
pytestmark = [pytest.mark.slow, pytest.mark.timeout(150)]


def _short(plan: FlightPlan, duration_s: float | None = None) -> FlightPlan:
    p = dataclasses.replace(
        plan.plan,
        takeoff_duration_s=3.0,
        settle_s=0.5,
        duration_s=duration_s if duration_s is not None else plan.plan.duration_s,
    )
    return dataclasses.replace(plan, plan=p)


class _Flight:
    """The runner on a PX4 instance, with a watcher thread that calls ``on_track(runner)`` once, when the
    flight reaches the track phase (and ``airborne_s`` into it)."""

    def __init__(self, px4: Px4Sitl, plan: FlightPlan, log: Path | None) -> None:
        self.px4 = px4
        self.link = MavlinkLink(px4.offboard_url, vehicle_sysid=px4.sysid)
        self.link.bind()
        self.runner = FlightRunner(plan, self.link, log_path=log, connection=px4.offboard_url)
        self.fired: list[float] = []

    def run(
        self, on_track: Callable[[FlightRunner], None] | None = None, after_s: float = 1.0
    ) -> FlightResult:
        stop = threading.Event()

        def watch() -> None:
            while not stop.is_set():
                if self.runner.phase is Phase.TRACK:
                    time.sleep(after_s)
                    if on_track is not None and self.runner.phase is Phase.TRACK:
                        self.fired.append(time.monotonic())
                        on_track(self.runner)
                    return
                time.sleep(0.05)

        watcher = threading.Thread(target=watch, name="test-watch", daemon=True)
        watcher.start()
        try:
            return self.runner.run()
        finally:
            stop.set()
            watcher.join(timeout=5.0)


# The paper plan flies the first 20 s of its 40 s reference, as in tests/integration/flight/test_loopback.py.
# Bounds on
# the rms position error per axis (against the estimate), loose on purpose: real PX4's estimate is noisier
# than sim_bridge's (docs/px4.md), and on a loaded machine lockstep SIH can run 0.7 s of vehicle time in a
# burst with no LOCAL_POSITION_NED (seen once: figure-8 rms y 0.42 m, otherwise 0.10-0.15 m). On the paper
# plan the controller saturates (rms y 0.62-0.67 m, the envelope left for 9 s).
FLOWN = [("hover", 3.0, 1, 0.5), ("figure8", None, 2, 0.6), ("paper_example2", 20.0, 3, 1.0)]


@pytest.mark.parametrize(("name", "duration_s", "instance", "rms_bound_m"), FLOWN)
def test_px4_flight_tracks_lands_and_disarms(
    px4_sitl: Any, tmp_path: Path, name: str, duration_s: float | None, instance: int, rms_bound_m: float
) -> None:
    px4 = px4_sitl(instance)
    plan = _short(load_plan(FLIGHTS / f"{name}.toml"), duration_s)
    log = tmp_path / f"{name}.mcap"
    flight = _Flight(px4, plan, log)
    res = flight.run()
    assert res.outcome == "completed", res.reason
    assert res.reason == "landed and disarmed"
    assert res.samples > 0.9 * plan.controller.rate_hz * (duration_s or 16.0), res.to_json_dict()
    assert max(res.rms_position_m) < rms_bound_m, res.to_json_dict()
    tel = flight.link.snapshot()
    assert not tel.armed and tel.landed_state == 1  # PX4 landed (AUTO.LAND) and disarmed itself
    assert tel.sysid == px4.sysid
    fl = read_log(log)
    assert fl.finished and fl.metadata["summary"]["outcome"] == "completed"
    assert fl.metadata["summary"]["autopilot_version"].startswith("1.16.")
    modes = [m["mode"] for m in fl.messages("/vehicle/status")]
    assert "OFFBOARD" in modes and "AUTO.LAND" in modes
    outs = fl.messages("/mavlink/out")
    assert any(m["name"] == "SET_POSITION_TARGET_LOCAL_NED" for m in outs)


def _phase_t(fl: Any, phase: str) -> float:
    return next(m["t_s"] for m in fl.messages("/flight/phase") if m["phase"] == phase)


def test_px4_offboard_loss_falls_back_to_position_and_the_client_stops(px4_sitl: Any, tmp_path: Path) -> None:
    px4 = px4_sitl(4)
    plan = _short(load_plan(FLIGHTS / "hover.toml"), 30.0)
    log = tmp_path / "loss.mcap"
    flight = _Flight(px4, plan, log)
    send = flight.link.send_accel_ned
    silent = threading.Event()

    def maybe_send(accel: Any, time_boot_ms: int) -> None:
        if not silent.is_set():
            send(accel, time_boot_ms)

    flight.link.send_accel_ned = maybe_send  # type: ignore[method-assign]
    t0 = time.monotonic()
    res = flight.run(lambda runner: silent.set())
    assert flight.fired, "never reached the track phase"
    assert res.outcome == "aborted"
    assert res.reason == "vehicle left OFFBOARD (now POSCTL): stopped commanding", res.reason
    took_s = time.monotonic() - flight.fired[0]
    assert took_s < 6.0, took_s  # COM_OF_LOSS_T = 1 s, then the heartbeat shows it
    tel = flight.link.snapshot()
    assert tel.mode == "POSCTL" and tel.armed  # PX4 holds position in the air: it is in charge now
    assert tel.system_status == 5  # MAV_STATE_CRITICAL: a failsafe is active
    fl = read_log(log)
    assert fl.finished and fl.metadata["summary"]["reason"] == res.reason
    # PX4's own word (STATUSTEXT) is in the log, before the client's decision
    t_abort = _phase_t(fl, "aborted")
    said = [m for m in fl.messages("/events") if m["message"] == "vehicle: Failsafe activated"]
    assert said and said[0]["t_s"] <= t_abort, [m["message"] for m in fl.messages("/events")]
    assert time.monotonic() - t0 < 60.0


def test_px4_pilot_mode_change_stops_commanding_at_once(px4_sitl: Any, tmp_path: Path) -> None:
    px4 = px4_sitl(5)
    plan = _short(load_plan(FLIGHTS / "hover.toml"), 30.0)
    log = tmp_path / "pilot.mcap"
    flight = _Flight(px4, plan, log)
    # The pilot selects Hold in PX4's shell (POSCTL would be refused: it needs manual control, which SITL
    # has not; only the failsafe may fall back to it).
    res = flight.run(lambda runner: px4.shell("commander", "mode", "auto:loiter"))
    assert flight.fired, "never reached the track phase"
    assert res.outcome == "aborted"
    assert res.reason == "vehicle left OFFBOARD (now AUTO.LOITER): stopped commanding", res.reason
    assert time.monotonic() - flight.fired[0] < 4.0
    # What went out after the decision: heartbeats only, no setpoint and no command (no fight for OFFBOARD).
    fl = read_log(log)
    t_abort = _phase_t(fl, "aborted")
    after = {m["name"] for m in fl.messages("/mavlink/out") if m["t_s"] > t_abort + 1e-6}
    assert after <= {"HEARTBEAT"}, after
    assert flight.link.snapshot().mode == "AUTO.LOITER"
    assert "Disarmed" not in px4.shell("commander", "status")  # still flying, in PX4's hands


def _offboard(*args: str, timeout: float = 90.0) -> subprocess.CompletedProcess[str]:
    return run_offboard(*args, timeout=timeout)


def test_px4_refused_arm_exits_1_with_px4s_reason(px4_sitl: Any) -> None:
    px4 = px4_sitl(6, params={"COM_ARM_CHK_ESCS": 1})  # SIH has no ESC telemetry: arming is refused
    r = _offboard("fly", str(FLIGHTS / "hover.toml"), "--connect", px4.offboard_url, "--no-log", "--json")
    assert r.returncode == 1, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["outcome"] == "aborted" and summary["samples"] == 0
    # PX4's own words, whole (a STATUSTEXT in two chunks). PX4 sends "Preflight Fail: ..." and then
    # "Arming denied: ..." (docs/px4.md); which one is the newest when the ACK comes depends on timing.
    texts = ("Preflight Fail: ESC telemetry missing", "Arming denied: Resolve system health failures first")
    reason = summary["reason"]
    assert reason in [f"arm refused: TEMPORARILY_REJECTED ({t})" for t in texts], reason
    assert summary["vehicle_left"] == "landed, disarmed"
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert err == [f"offboard fly: aborted: {reason} (left: landed, disarmed)"], r.stderr
    assert "Disarmed" in px4.shell("commander", "status")


def test_px4_ctrl_c_lands_waits_for_disarm_and_finishes_the_log(px4_sitl: Any, tmp_path: Path) -> None:
    px4 = px4_sitl(7)
    log = tmp_path / "ctrl_c.mcap"
    plan = str(FLIGHTS / "hover.toml")
    argv = [sys.executable, "-m", "offboard", "fly", plan, "--connect", px4.offboard_url, "--log", str(log)]
    code, out, err = interrupt_while_tracking([*argv, "--json"], log)
    assert code == 1, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["outcome"] == "aborted"
    assert summary["reason"] == "interrupted: landed and disarmed"
    fl = read_log(log)
    assert fl.finished
    assert [m["phase"] for m in fl.messages("/flight/phase")][-3:] == ["land", "wait_disarm", "aborted"]
    status = fl.messages("/vehicle/status")
    assert status[-1]["armed"] is False
    assert "AUTO.LAND" in {m["mode"] for m in status}
    z = np.array([m["position_ned_m"][2] for m in fl.messages("/vehicle/local_position")])
    assert z.min() < -1.0  # it was airborne when interrupted
    assert "Disarmed" in px4.shell("commander", "status")


def test_px4_demo_flies_real_px4_and_records_the_ground_truth(px4_sitl_root: Path, tmp_path: Path) -> None:
    log = tmp_path / "demo.mcap"
    plan = tmp_path / "hover3.toml"  # hover 3 s, not 10
    plan.write_text((FLIGHTS / "hover.toml").read_text().replace("duration_s = 10.0", "duration_s = 3.0"))
    demo = ["demo", str(plan), "--px4", str(px4_sitl_root), "--px4-instance", "8"]
    r = _offboard(*demo, "--log", str(log), "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["outcome"] == "completed" and summary["log"] == str(log)
    assert not instance_in_use(8)  # PX4 was stopped
    fl = read_log(
        log, topics=["/vehicle/ground_truth", "/vehicle/local_position", "/flight/phase", "/events"]
    )
    assert "PX4 SITL SIH instance 8" in fl.metadata["run"]["connection"]
    truth = fl.messages("/vehicle/ground_truth")
    assert len(truth) > 20 * 15  # 25 Hz for the whole flight
    assert any("ground truth: local origin" in m["message"] for m in fl.messages("/events"))
    # On the ground before arming, truth and estimate agree (same local origin): horizontally within a few
    # cm, vertically within EKF2's height error.
    t_arm = _phase_t(fl, "arm")
    ground = [m for m in truth if m["t_s"] < t_arm and m["position_ned_m"][0] is not None]
    tt = np.array([m["t_s"] for m in ground])
    pt = np.array([m["position_ned_m"] for m in ground])
    lp = [m for m in fl.messages("/vehicle/local_position") if tt[0] <= m["t_s"] < t_arm]
    assert len(tt) > 10 and lp
    est = np.array([m["position_ned_m"] for m in lp])
    true_at = np.column_stack([np.interp([m["t_s"] for m in lp], tt, pt[:, k]) for k in range(3)])
    off = np.median(np.abs(est - true_at), axis=0)
    assert np.all(off < [0.15, 0.15, 0.6]), off  # (EKF2's height at rest: seen -0.39 .. +0.03 m off)
    # offboard review reports the error against the truth beside the one against the estimate
    rv = _offboard("review", str(log), "--json")
    assert rv.returncode == 0, rv.stderr
    res = json.loads(rv.stdout)
    assert res["truth"]["steps"] > 0.9 * res["position_error"]["n"]
    assert all(0.0 < x < 1.0 for x in res["rms_position_truth_m"]), res["truth"]
    text = _offboard("review", str(log)).stdout
    assert "position vs truth [m]" in text and "estimate - truth [m]" in text
    cmp = _offboard("compare", str(log), str(log), "--json")
    assert cmp.returncode == 0, cmp.stderr
    row = json.loads(cmp.stdout)["metrics"]["rms_position_truth_m.y"]
    assert row["a"] == row["b"] == res["rms_position_truth_m"][1] and row["delta"] == 0.0
