"""The fault matrix of docs/faults.md: `offboard fly` (the real CLI, a child process) against sim_bridge
(a child process with `--fault ...`) over real UDP on loopback, at a raised simulation speed, one case per
row. Each case checks the exit code, the outcome, that the log was finished, and the state the vehicle was
left in: the first HEARTBEAT the vehicle sends after `offboard fly` has exited (read on the port the
flight used, where the vehicle still sends) must never be armed in OFFBOARD, since nobody commands it any
more. The faults a flight must ride out (loss, latency, duplication, reordering, corruption) fly as one
row, all at once: each alone was a row of its own until the suite's time asked for fewer flights."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from offboard.flight.session import SimChild, sim_command
from offboard.recording.reader import read_log
from tests.helpers.paths import ROOT

pytestmark = [pytest.mark.slow, pytest.mark.timeout(180)]

SPEED = 3.0
SEED = 1
PX4_CUSTOM_MODE_OFFBOARD = 6 << 16  # main mode 6 (docs/px4.md §2)
MAV_MODE_FLAG_SAFETY_ARMED = 128


@dataclass(frozen=True)
class Case:
    faults: tuple[str, ...]
    outcomes: tuple[str, ...]  # the expected outcome (any of these)
    exit_codes: tuple[int, ...]
    flown: bool  # the plan was flown to the end: landed and disarmed
    reason: str = ""  # the start of the reason, when the outcome is aborted


# Fault times count in simulated seconds from the first arming (docs/faults.md): the plan below arms at
# 0, climbs for 3 s from about 1 s, settles 0.5 s and hovers for 8 s, so 6-8 s is mid-hover.
MATRIX: dict[str, Case] = {
    "none": Case((), ("completed",), (0,), True),
    # the faults a flight must ride out, all at once (one flight instead of four; docs/faults.md)
    "loss_latency_duplicate_reorder_corrupt": Case(
        ("loss=0.05", "latency=30", "jitter=10", "duplicate=0.2", "reorder=0.2", "corrupt=0.05"),
        ("completed",),
        (0,),
        True,
    ),
    "latency_200ms": Case(("latency=200", "jitter=20"), ("completed_with_breach",), (3,), True),
    "freeze_3s": Case(("freeze=6:3",), ("completed_with_breach",), (3,), True),
    "outage_2s": Case(("outage=6:2",), ("completed", "completed_with_breach"), (0, 3), True),
    "outage_10s": Case(("outage=6:10",), ("aborted",), (1,), False),
    "offboard_loss": Case(
        ("outage=6:8@up",), ("aborted",), (1,), False, reason="vehicle left OFFBOARD (now POSCTL)"
    ),
    "pilot_mode_posctl": Case(
        ("mode=7:POSCTL",), ("aborted",), (1,), False, reason="vehicle left OFFBOARD (now POSCTL)"
    ),
    "reboot": Case(("reboot=7",), ("aborted",), (1,), False, reason="vehicle rebooted"),
    # the crash may end in an auto-disarm first
    "motor_failure": Case(("motor=7:1",), ("completed_with_breach", "aborted"), (3, 1), False),
    "battery_critical": Case(
        ("battery=7",), ("aborted",), (1,), False, reason="vehicle left OFFBOARD (now AUTO.LOITER)"
    ),
}

PLAN = """
[plan]
name = "fault_hover"
takeoff_height_m = 2.0
takeoff_duration_s = 3.0
settle_s = 0.5
duration_s = 8.0

[takeoff]
ground_hold_s = 0.0  # the climb at arming: the fault times below are counted from it

[trajectory]
kind = "hover"
position_ned_m = [0.0, 0.0, 0.0]

[controller]
variant = "ppc"
rate_hz = 50
"""
ENVELOPE = """
[envelope.{ch}]
l_low = 1.0
l_up = 1.0
th0 = {th0}
thinf = {thinf}
a_per_s = 0.5
"""
TAIL = """
[limits]
tilt_max_deg = 35.0

[failsafe]
stale_telemetry_s = 1.0
on_breach = "continue"
"""


def _plan(tmp_path: Path) -> Path:
    text = PLAN
    for ch in ("px", "py", "pz"):
        text += ENVELOPE.format(ch=ch, th0=1.0, thinf=0.3)
    for ch in ("vx", "vy", "vz"):
        text += ENVELOPE.format(ch=ch, th0=2.0, thinf=0.6)
    path = tmp_path / "fault_hover.toml"
    path.write_text(text + TAIL)
    return path


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _first_heartbeat(port: int, timeout_s: float) -> Any:
    """The vehicle's first HEARTBEAT on our (former) port, read without sending anything."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=254)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if msg is not None and msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1:
                return msg
        return None
    finally:
        conn.close()


def fly_with_faults(tmp_path: Path, faults: tuple[str, ...]) -> dict[str, Any]:
    """sim-bridge --fault ... and `offboard fly` against it; the CLI's result, exit code, log and the
    vehicle's state after the flight."""
    port = _free_port()
    argv = sim_command(port, SPEED, "none", SEED) + [a for f in faults for a in ("--fault", f)]
    child = SimChild(argv)
    try:
        child.wait_ready(60.0)
        log = tmp_path / "flight.mcap"
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        r = subprocess.run(
            [sys.executable, "-m", "offboard", "fly", str(_plan(tmp_path)), "--connect",
             f"udpin://127.0.0.1:{port}", "--speed", f"{SPEED:g}", "--log", str(log), "--json"],
            capture_output=True,
            text=True,
            timeout=150,
            env=env,
            cwd=ROOT,
        )  # fmt: skip
        # the vehicle still sends to the port the flight used: its first heartbeat after we left (a
        # both-way outage may still be on: wait for its end, 10 s of simulated time at most)
        hb = _first_heartbeat(port, 12.0 / SPEED + 3.0)
    finally:
        child.stop()
    lines = [ln for ln in r.stdout.splitlines() if ln.strip()]
    assert lines, f"no output; stderr: {r.stderr[-2000:]}"
    assert "Traceback" not in r.stderr, r.stderr[-2000:]
    return {"rc": r.returncode, "result": json.loads(lines[-1]), "stderr": r.stderr, "log": log, "hb": hb}


@pytest.mark.parametrize("name", list(MATRIX))
def test_fault_matrix(tmp_path: Path, name: str) -> None:
    case = MATRIX[name]
    run = fly_with_faults(tmp_path, case.faults)
    res, rc, hb = run["result"], run["rc"], run["hb"]
    summary = f"{name}: rc {rc}, {res}"
    fl = read_log(run["log"])
    assert fl.finished, f"the log was not finished: {summary}"
    assert fl.metadata["summary"]["outcome"] == res["outcome"], summary
    assert res["outcome"] in case.outcomes, summary
    assert rc in case.exit_codes, summary
    assert case.exit_codes[case.outcomes.index(res["outcome"])] == rc, summary
    if case.reason:
        assert res["reason"].startswith(case.reason), summary
    if res["outcome"] == "completed":
        assert res["envelope_violations"] == 0, summary
    assert hb is not None, f"no heartbeat from the vehicle after the flight: {summary}"
    armed = bool(hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
    left = f"armed={armed} custom_mode={hb.custom_mode:#x}"
    assert not (armed and hb.custom_mode == PX4_CUSTOM_MODE_OFFBOARD), f"left armed in OFFBOARD: {left}"
    if case.flown:
        assert not armed, f"the plan was flown but the vehicle is still armed: {left}; {summary}"


def test_a_bad_fault_spec_is_a_one_line_error_naming_the_token() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "sim_bridge", "--fault", "loss=0.1", "--fault", "outage=10"],
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )
    assert r.returncode == 2
    last = r.stderr.strip().splitlines()[-1]
    assert last == "sim-bridge: error: argument --fault: fault 'outage=10': expected START:DURATION", last
    assert "Traceback" not in r.stderr
