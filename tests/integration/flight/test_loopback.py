"""Loopback integration: sim_bridge as a child process over real UDP on ephemeral ports, at a raised
speed, flown by the real runner (MAVLink link, machine, ppc controller, recorder). Plus the failsafes:
stale telemetry (sim stopped), the vehicle leaving OFFBOARD (a second client commands Hold), a refused
command, no vehicle, and Ctrl-C."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("sim_bridge.server", reason="sim_bridge's MAVLink server has not landed")

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from offboard.config import FlightPlan, load_plan
from offboard.flight.runner import FlightResult, FlightRunner
from offboard.flight.session import SimChild, sim_command
from offboard.recording.reader import read_log
from offboard.transport.mavlink import CATCH_UP, MavlinkLink
from tests.helpers.cli import run_offboard
from tests.helpers.interrupt import interrupt_while_tracking
from tests.helpers.paths import ROOT

FLIGHTS = ROOT / "flights"
SPEED = 2.0
pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]


def _short(plan: FlightPlan, duration_s: float | None = None, **failsafe: Any) -> FlightPlan:
    p = dataclasses.replace(
        plan.plan,
        takeoff_duration_s=3.0,
        settle_s=0.5,
        duration_s=duration_s if duration_s is not None else plan.plan.duration_s,
    )
    fs = dataclasses.replace(plan.failsafe, **failsafe)
    return dataclasses.replace(plan, plan=p, failsafe=fs)


class Vehicle:
    """sim_bridge child + our link bound first on an ephemeral port (the sim sends to it)."""

    def __init__(self, speed: float = SPEED, disturbance: str = "none") -> None:
        self.link = MavlinkLink("udpin://127.0.0.1:0")
        self.link.bind()
        self.child = SimChild(sim_command(self.link.local_port, speed, disturbance, 1))
        self.child.wait_ready(60.0)
        assert self.child.ready is not None
        self.api_port = int(self.child.ready["api_port"])
        self.speed = speed

    def other_client(self) -> Any:
        """A second pymavlink client talking to the vehicle's API port (a pilot's GCS, say). Our link speaks
        first, so the vehicle latches us as its partner (PX4 replies only to the first peer)."""
        self.link.open(10.0)
        time.sleep(0.3)  # our first HEARTBEAT (sent on the vehicle's first) has gone out
        return mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{self.api_port}", source_system=250, source_component=190
        )

    def close(self) -> None:
        self.child.stop()
        self.link.close()


@pytest.fixture
def vehicle() -> Any:
    v = Vehicle()
    yield v
    v.close()


def _run(
    plan: FlightPlan, v: Vehicle, log: Path | None = None, hook: Any = None
) -> tuple[FlightRunner, FlightResult]:
    runner = FlightRunner(plan, v.link, log_path=log, speed=v.speed, connection=v.link.url)
    if hook is not None:
        hook(runner)
    return runner, runner.run()


# The paper plan flies the first 20 s of its (stretched) 40 s reference here, to keep the suite short.
FLOWN = [("hover", 3.0), ("figure8", None), ("paper_example2", 20.0)]


@pytest.mark.parametrize(("name", "duration_s"), FLOWN)
def test_loopback_flight_lands_disarmed_with_zero_violations(
    vehicle: Vehicle, tmp_path: Path, name: str, duration_s: float | None
) -> None:
    plan = _short(load_plan(FLIGHTS / f"{name}.toml"), duration_s)
    log = tmp_path / f"{name}.mcap"
    _, res = _run(plan, vehicle, log)
    assert res.outcome == "completed", res.reason
    assert res.envelope_violations == 0, res.to_json_dict()
    assert res.samples > 0
    tel = vehicle.link.snapshot()  # the link is closed, its last snapshot stays
    assert not tel.armed and tel.landed_state == 1
    fl = read_log(log)
    assert fl.finished and fl.metadata["summary"]["outcome"] == "completed"
    assert fl.count("/mavlink/in") > 0 and fl.count("/mavlink/out") > 0
    outs = fl.messages("/mavlink/out")
    assert any(m["name"] == "SET_POSITION_TARGET_LOCAL_NED" for m in outs)


def test_stale_telemetry_stops_the_controller_and_aborts(vehicle: Vehicle) -> None:
    plan = _short(load_plan(FLIGHTS / "hover.toml"), 30.0, command_retries=0, link_loss_timeout_s=1.0)
    orig = vehicle.link.wait_position
    stopped = []

    def wait(after_seq: int, timeout_s: float) -> Any:
        tel = orig(after_seq, timeout_s)
        if not stopped and tel.armed and tel.position_ned_m[2] < -1.0:
            os.kill(vehicle.child.proc.pid, signal.SIGSTOP)  # the vehicle (link) goes silent mid-air
            stopped.append(time.monotonic())
        return tel

    vehicle.link.wait_position = wait  # type: ignore[method-assign]
    try:
        _, res = _run(plan, vehicle)
    finally:
        if stopped:
            os.kill(vehicle.child.proc.pid, signal.SIGCONT)
    assert stopped, "never got airborne"
    assert res.outcome == "aborted"
    # the link-loss policy (docs/safety.md): Hold, no telemetry within link_loss_timeout_s, then land
    assert res.reason.startswith("no valid position from the vehicle for 1.0 s (link_loss_timeout_s = 1)")
    assert res.reason.endswith("asked the vehicle to land"), res.reason
    assert res.vehicle_left.startswith("unknown (no telemetry for"), res.vehicle_left


def test_vehicle_leaving_offboard_is_not_fought(vehicle: Vehicle, tmp_path: Path) -> None:
    plan = _short(load_plan(FLIGHTS / "hover.toml"), 30.0)
    log = tmp_path / "left.mcap"
    pilot = vehicle.other_client()
    orig = vehicle.link.wait_position
    done: list[bool] = []

    def wait(after_seq: int, timeout_s: float) -> Any:
        tel = orig(after_seq, timeout_s)
        if not done and tel.armed and tel.position_ned_m[2] < -1.0:
            # the pilot switches to Hold (DO_SET_MODE 1, 4, 3) from another ground station
            pilot.mav.command_long_send(1, 1, 176, 0, 1 | 128, 4, 3, 0, 0, 0, 0)
            done.append(True)
        return tel

    vehicle.link.wait_position = wait  # type: ignore[method-assign]
    _, res = _run(plan, vehicle, log)
    pilot.close()
    assert done
    assert res.outcome == "aborted"
    assert res.reason == "vehicle left OFFBOARD (now AUTO.LOITER): stopped commanding", res.reason
    # What went out after the decision: heartbeats only, no setpoint and no command (no fight for OFFBOARD).
    fl = read_log(log)
    t_abort = next(m["t_s"] for m in fl.messages("/flight/phase") if m["phase"] == "aborted")
    after = {m["name"] for m in fl.messages("/mavlink/out") if m["t_s"] > t_abort + 1e-6}
    assert after <= {"HEARTBEAT"}, after
    assert vehicle.link.snapshot().mode == "AUTO.LOITER"


def test_refused_command_aborts_with_the_vehicles_reason(vehicle: Vehicle) -> None:
    plan = _short(load_plan(FLIGHTS / "hover.toml"), 3.0)
    pilot = vehicle.other_client()
    pilot.mav.command_long_send(1, 1, 185, 0, 1, 0, 0, 0, 0, 0, 0)  # flight termination: arming is refused
    time.sleep(0.3)
    _, res = _run(plan, vehicle)
    pilot.close()
    assert res.outcome == "aborted"
    assert res.reason.startswith("arm refused: TEMPORARILY_REJECTED"), res.reason
    assert "Arming denied" in res.reason


_offboard = run_offboard


def test_no_vehicle_is_a_one_line_error_naming_the_url(tmp_path: Path, free_udp_port: int) -> None:
    plan = tmp_path / "p.toml"
    plan.write_text(
        (FLIGHTS / "hover.toml").read_text().replace("[failsafe]\n", "[failsafe]\nconnect_timeout_s = 1.0\n")
    )
    url = f"udpin://127.0.0.1:{free_udp_port}"
    r = _offboard("fly", str(plan), "--connect", url, "--no-log", "--json")
    assert r.returncode != 0
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(err) == 1 and url in err[0] and "heartbeat" in err[0], r.stderr
    assert "Traceback" not in r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["outcome"] == "aborted" and url in summary["reason"]


def test_bad_url_and_bad_plan_are_one_line_errors(tmp_path: Path) -> None:
    r = _offboard("fly", str(FLIGHTS / "hover.toml"), "--connect", "udpin://nowhere")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "udpin://nowhere" in r.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text('[trajectory]\nkind = "hover"\n[plan]\nduration_s = 1\n[controller]\nrate_hz = 999\n')
    r = _offboard("check", str(bad))
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert f"{bad}: [controller] rate_hz: must be in [1, 250] Hz" in r.stderr


def test_demo_json_and_ctrl_c_lands_then_exits_non_zero(tmp_path: Path) -> None:
    log = tmp_path / "demo.mcap"
    argv = [sys.executable, "-m", "offboard", "demo", str(FLIGHTS / "hover.toml"), "--speed", str(SPEED)]
    code, out, err = interrupt_while_tracking(
        [*argv, "--disturbance", "none", "--log", str(log), "--json"], log
    )
    assert code == 1, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["outcome"] == "aborted"
    assert summary["reason"] == "interrupted: landed and disarmed"
    assert summary["log"] == str(log)
    fl = read_log(log)
    assert fl.finished
    phases = [m["phase"] for m in fl.messages("/flight/phase")]
    assert phases[-3:] == ["land", "wait_disarm", "aborted"]
    status = fl.messages("/vehicle/status")
    assert status[-1]["armed"] is False
    assert math.isfinite(summary["duration_s"])
    # demo asks for a real-time control thread; the log says what it got
    sched = fl.metadata["summary"]["control_thread"]
    assert sched == "SCHED_FIFO 10" or sched.startswith("normal (SCHED_FIFO 10 not permitted"), sched


def test_unwritable_log_and_unbindable_address_are_user_errors_before_flying(
    tmp_path: Path, free_udp_port: int
) -> None:
    # Nothing listens: if either check came after connecting, this would wait for a vehicle and abort (1).
    plan = tmp_path / "p.toml"
    plan.write_text(
        (FLIGHTS / "hover.toml").read_text().replace("[failsafe]\n", "[failsafe]\nconnect_timeout_s = 5.0\n")
    )
    existing = tmp_path / "old.mcap"
    existing.write_bytes(b"a previous flight")
    url = f"udpin://127.0.0.1:{free_udp_port}"
    r = _offboard("fly", str(plan), "--connect", url, "--log", str(existing), timeout=20.0)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and str(existing) in r.stderr and "already exists" in r.stderr
    assert existing.read_bytes() == b"a previous flight"
    r = _offboard("fly", str(plan), "--connect", "udpin://192.0.2.1:14540", "--no-log", timeout=20.0)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "udpin://192.0.2.1:14540" in r.stderr
    assert "Traceback" not in r.stderr


def test_fly_prints_the_plan_check_warnings_before_flying(tmp_path: Path, free_udp_port: int) -> None:
    plan = tmp_path / "p.toml"
    plan.write_text(
        (FLIGHTS / "hover.toml")
        .read_text()
        .replace("tilt_max_deg = 35.0", "tilt_max_deg = 50.0")
        .replace("[failsafe]\n", "[failsafe]\nconnect_timeout_s = 1.0\n")
    )
    url = f"udpin://127.0.0.1:{free_udp_port}"
    r = _offboard("fly", str(plan), "--connect", url, "--no-log")
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 2, r.stderr
    assert lines[0].startswith("offboard fly: warning: ") and "tilt_max_deg = 50" in lines[0]
    assert url in lines[1] and "heartbeat" in lines[1]
    assert "fly: feasibility under none: keepable" in r.stdout  # the verdict before take-off, on stdout


def test_position_handler_runs_on_the_reader_thread_for_every_position_in_order(vehicle: Vehicle) -> None:
    link = vehicle.link
    link.open(10.0)
    assert link.set_message_interval(32, 100.0).accepted
    calls: list[tuple[int, str]] = []

    def handler(tel: Any) -> None:
        calls.append((tel.position_seq, threading.current_thread().name))
        if len(calls) == 3:
            raise RuntimeError("a failing handler must not stop the reader")

    link.set_position_handler(handler)
    time.sleep(0.6)
    tel = link.wait_position(link.snapshot().position_seq, 1.0)
    assert calls and calls[-1][0] >= tel.position_seq  # waiters wake only after the handler has run
    link.set_position_handler(None)
    n = len(calls)
    time.sleep(0.2)
    assert len(calls) == n  # removed: no more calls
    seqs = [s for s, _ in calls]
    assert len(seqs) > 10 and seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # every one, in order
    assert {name for _, name in calls} == {"offboard-rx"}


def test_runner_steps_on_the_reader_thread_and_re_sends_from_its_own(vehicle: Vehicle) -> None:
    plan = _short(load_plan(FLIGHTS / "hover.toml"), 30.0, command_retries=0, link_loss_timeout_s=1.0)
    link = vehicle.link
    orig_send, orig_wait = link.send_accel_ned, link.wait_position
    sent: list[tuple[int, str]] = []
    stopped: list[float] = []

    def send(accel: Any, time_boot_ms: int) -> None:
        sent.append((time_boot_ms, threading.current_thread().name))
        orig_send(accel, time_boot_ms)

    def wait(after_seq: int, timeout_s: float) -> Any:
        tel = orig_wait(after_seq, timeout_s)
        if not stopped and tel.armed and tel.position_ned_m[2] < -1.0:
            os.kill(vehicle.child.proc.pid, signal.SIGSTOP)  # silence: the runner's thread re-sends
            stopped.append(time.monotonic())
        return tel

    link.send_accel_ned = send  # type: ignore[method-assign]
    link.wait_position = wait  # type: ignore[method-assign]
    try:
        _, res = _run(plan, vehicle)
    finally:
        if stopped:
            os.kill(vehicle.child.proc.pid, signal.SIGCONT)
    assert res.outcome == "aborted", res.reason
    assert res.reason.startswith("no valid position from the vehicle"), res.reason
    first = {}
    for boot, name in sent:
        first.setdefault(boot, name)
    # each position's own setpoint went out from the reader thread, except those received before the
    # runner's loop started: the runner's thread answers them (each in turn up to CATCH_UP behind, else
    # the newest), however many the start-up's commands let arrive
    names = list(first.values())
    lead = names.index("offboard-rx")
    assert lead <= CATCH_UP and names[lead:] == ["offboard-rx"] * (len(names) - lead), names[:10]
    resent = [name for i, (boot, name) in enumerate(sent) if any(b == boot for b, _ in sent[:i])]
    assert resent and set(resent) == {threading.main_thread().name}  # the silence: re-sent by the runner


def _reader_policy(link: MavlinkLink) -> int:
    deadline = time.monotonic() + 5.0
    while link.scheduling == "normal" and link._control_priority > 0 and time.monotonic() < deadline:
        time.sleep(0.01)  # the reader thread sets its own scheduling when it starts
    reader = next(t for t in link._threads if t.name == "offboard-rx")  # this link's, not another's
    assert reader.is_alive() and reader.native_id is not None
    return os.sched_getscheduler(reader.native_id)


@pytest.mark.skipif(not hasattr(os, "sched_getscheduler"), reason="no POSIX scheduling API")
def test_the_control_thread_asks_for_sched_fifo_and_says_what_it_got() -> None:
    link = MavlinkLink("udpin://127.0.0.1:0", control_priority=10)
    link.bind()
    try:
        policy = _reader_policy(link)
        if link.scheduling == "SCHED_FIFO 10":
            assert policy == os.SCHED_FIFO
            assert os.sched_getscheduler(0) != os.SCHED_FIFO  # only that thread, not the caller's
        else:  # not permitted here: it says so, and why, and the thread runs as before
            assert link.scheduling.startswith("normal (SCHED_FIFO 10 not permitted:"), link.scheduling
            assert policy == os.SCHED_OTHER
    finally:
        link.close()
    plain = MavlinkLink("udpin://127.0.0.1:0")  # what --no-realtime builds
    plain.bind()
    try:
        assert _reader_policy(plain) == os.SCHED_OTHER and plain.scheduling == "normal"
    finally:
        plain.close()


@pytest.mark.skipif(not hasattr(os, "sched_getscheduler"), reason="no POSIX scheduling API")
def test_a_refused_priority_leaves_the_control_thread_normal_and_says_why() -> None:
    link = MavlinkLink("udpin://127.0.0.1:0", control_priority=1000)  # beyond SCHED_FIFO's range: EINVAL
    link.bind()
    try:
        policy = _reader_policy(link)
        assert link.scheduling.startswith("normal (SCHED_FIFO 1000 "), link.scheduling
        assert policy == os.SCHED_OTHER
        assert all(t.is_alive() for t in link._threads)  # its reader (and heartbeat) still run
    finally:
        link.close()


def test_a_short_silence_in_the_air_holds_then_resumes_over_mavlink(vehicle: Vehicle, tmp_path: Path) -> None:
    """The link-loss policy over the wire (docs/safety.md): the vehicle goes silent for 1 s of wall time in
    the air (SIGSTOP), we stop and ask for Hold; when it speaks again we stream, switch back to OFFBOARD
    and finish the plan."""
    plan = _short(load_plan(FLIGHTS / "hover.toml"), 6.0)
    orig = vehicle.link.wait_position
    stopped: list[float] = []

    def wait(after_seq: int, timeout_s: float) -> Any:
        tel = orig(after_seq, timeout_s)
        if not stopped and tel.armed and tel.position_ned_m[2] < -1.0:
            os.kill(vehicle.child.proc.pid, signal.SIGSTOP)
            stopped.append(time.monotonic())
            threading.Timer(1.0, os.kill, (vehicle.child.proc.pid, signal.SIGCONT)).start()
        return tel

    vehicle.link.wait_position = wait  # type: ignore[method-assign]
    log = tmp_path / "silence.mcap"
    _, res = _run(plan, vehicle, log)
    assert stopped, "never got airborne"
    texts = [m["message"] for m in read_log(log).messages("/events")]
    assert res.flown, (res.reason, texts)
    assert any("phase link_lost" in t for t in texts) and any("resuming" in t for t in texts), texts
    assert res.vehicle_left == "landed, disarmed"
