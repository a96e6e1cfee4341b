"""Signed flights (docs/signing.md): sim_bridge as a child process signing with a key, our MAVLink link
signing with it, real UDP on loopback at a raised speed. A third socket injects unsigned commands and
setpoints and replays our own signed frames during the flight; the client without the key, or with the
wrong one, gets a one-line error naming the cause; bad key files are one-line errors naming the file."""

from __future__ import annotations

import dataclasses
import json
import math
import socket
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import development as mavlink

from offboard.config import FlightPlan, load_plan
from offboard.flight.runner import FlightRunner
from offboard.flight.session import SimChild, sim_command
from offboard.transport.mavlink import MavlinkLink
from offboard.transport.signing import load_key
from tests.helpers.cli import run_offboard
from tests.helpers.paths import ROOT

FLIGHTS = ROOT / "flights"
SPEED = 4.0
pytestmark = [pytest.mark.slow, pytest.mark.timeout(180)]


def _hover(duration_s: float, **failsafe: Any) -> FlightPlan:
    plan = load_plan(FLIGHTS / "hover.toml")
    p = dataclasses.replace(plan.plan, takeoff_duration_s=3.0, settle_s=0.5, duration_s=duration_s)
    return dataclasses.replace(plan, plan=p, failsafe=dataclasses.replace(plan.failsafe, **failsafe))


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "vehicle.key"
    path.write_text("offboard signing test passphrase\n")
    return path


def _summary(child: SimChild) -> str:
    lines = [ln for ln in child._lines if "signing rejected" in ln]
    return lines[-1] if lines else ""


def _count(summary: str, kind: str) -> int:
    at = summary.find(kind + " ")
    return int(summary[at + len(kind) + 1 :].split(",")[0].rstrip(")")) if at >= 0 else 0


def test_signed_flight_ignores_injected_and_replayed_messages(key_file: Path) -> None:
    key = load_key(key_file)
    link = MavlinkLink("udpin://127.0.0.1:0", signing_key=key)
    link.bind()
    captured: list[bytes] = []  # our own signed frames, as they went out
    write = link._conn.write

    def tap(buf: bytes) -> Any:
        captured.append(bytes(buf))
        return write(buf)

    link._conn.write = tap
    child = SimChild(sim_command(link.local_port, SPEED, "none", 1, signing_key_file=key_file))
    try:
        child.wait_ready(60.0)
        assert child.ready is not None and child.ready["signing"] == "required"
        api = ("127.0.0.1", int(child.ready["api_port"]))
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        evil = mavlink.MAVLink(None, srcSystem=246, srcComponent=191)  # even with our ids, unsigned
        sent = {"unsigned": 0, "replayed": 0}
        started: list[float] = []

        def attack() -> None:
            replays = [f for f in captured if f[0] == 0xFD and f[2] & 1][-200:]
            end = time.monotonic() + 1.5
            while time.monotonic() < end:
                for msg in (
                    evil.command_long_encode(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0),  # forced disarm
                    evil.command_long_encode(1, 1, 176, 0, 1 | 128, 4, 3, 0, 0, 0, 0),  # to Hold
                    evil.set_position_target_local_ned_encode(  # 6 m/s^2 east, as a flown setpoint
                        0, 1, 1, 1, 3135, 0, 0, 0, 0, 0, 0, 0, 6.0, 0, math.nan, math.nan
                    ),
                ):
                    attacker.sendto(msg.pack(evil), api)
                    sent["unsigned"] += 1
                for frame in replays[:10]:
                    attacker.sendto(frame, api)
                    sent["replayed"] += 1
                replays = replays[10:] + replays[:10]
                time.sleep(0.02)

        plan = _hover(4.0)
        runner = FlightRunner(plan, link, log_path=None, speed=SPEED, connection=link.url)
        orig = link.wait_position

        z0: list[float] = []

        def wait(after_seq: int, timeout_s: float) -> Any:
            tel = orig(after_seq, timeout_s)
            if not z0 and math.isfinite(tel.position_ned_m[2]):
                z0.append(float(tel.position_ned_m[2]))  # on the ground (the estimate's z has an offset)
            if not started and tel.armed and z0 and tel.position_ned_m[2] < z0[0] - 1.8:
                started.append(time.monotonic())
                threading.Thread(target=attack, daemon=True).start()
            return tel

        link.wait_position = wait  # type: ignore[method-assign]
        res = runner.run()
        attacker.close()
    finally:
        child.stop()
    assert started, f"never got airborne: {res.outcome}: {res.reason}"
    assert res.outcome == "completed", res.reason
    assert res.envelope_violations == 0, res.to_json_dict()
    assert max(res.max_position_m) < 0.3, res.max_position_m  # stayed where planned
    summary = _summary(child)
    print(f"sent {sent}; vehicle: {summary}; max error {res.max_position_m} m")
    assert sent["unsigned"] > 100 and sent["replayed"] > 100
    assert _count(summary, "unsigned") >= sent["unsigned"], summary  # every one of them turned away
    assert _count(summary, "replayed") >= sent["replayed"], summary


def _offboard(*args: str, timeout: float = 90.0) -> tuple[subprocess.CompletedProcess[str], float]:
    t0 = time.monotonic()
    r = run_offboard(*args, timeout=timeout)
    return r, time.monotonic() - t0


def test_no_key_or_the_wrong_key_is_a_one_line_error_not_a_hang(
    key_file: Path, tmp_path: Path, free_udp_port: int
) -> None:
    plan = tmp_path / "p.toml"
    plan.write_text(
        (FLIGHTS / "hover.toml").read_text().replace("[failsafe]\n", "[failsafe]\nconnect_timeout_s = 20.0\n")
    )
    wrong = tmp_path / "wrong.key"
    wrong.write_text("ab" * 32 + "\n")
    child = SimChild(sim_command(free_udp_port, SPEED, "none", 1, signing_key_file=key_file))
    url = f"udpin://127.0.0.1:{free_udp_port}"
    try:
        child.wait_ready(60.0)
        base = ["fly", str(plan), "--connect", url, "--no-log", "--json", "--speed", str(SPEED)]
        for extra, cause in [
            ([], "the vehicle signs its messages and no --signing-key was given"),
            (
                ["--signing-key", str(wrong)],
                "the vehicle signs its messages and the wrong --signing-key was given",
            ),
        ]:
            r, took_s = _offboard(*base, *extra)
            assert r.returncode == 1, r.stderr
            err = [ln for ln in r.stderr.splitlines() if ln.strip()]
            assert len(err) == 1 and cause in err[0] and url in err[0], r.stderr
            assert "Traceback" not in r.stderr
            assert json.loads(r.stdout.strip().splitlines()[-1])["outcome"] == "aborted"
            assert took_s < 20.0, took_s  # named well inside the connect timeout, not after it
    finally:
        child.stop()
    assert "bad signature" in _summary(child) or "unsigned" in _summary(child)


def test_signing_key_file_errors_are_one_line_errors_naming_the_file(tmp_path: Path) -> None:
    empty = tmp_path / "empty.key"
    empty.write_text("")
    zero = tmp_path / "zero.key"
    zero.write_text("0" * 64)
    two = tmp_path / "two.key"
    two.write_text("one\ntwo\n")
    hover = str(FLIGHTS / "hover.toml")
    cases = [
        (["fly", hover, "--connect", "udpin://127.0.0.1:0"], tmp_path / "missing.key", "No such file"),
        (["demo", hover], empty, "empty"),
        (["identify", "--connect", "udpin://127.0.0.1:0"], zero, "all-zero key"),
        (["fly", hover], two, "2 lines"),
        (["demo", hover], tmp_path, "not a regular file"),
    ]
    for argv, path, why in cases:
        r, _ = _offboard(*argv, "--signing-key", str(path), timeout=60.0)
        assert r.returncode == 2, (argv, r.stderr)
        err = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(err) == 1 and f"--signing-key {path}" in err[0] and why in err[0], r.stderr


def test_a_key_against_a_vehicle_that_does_not_sign_names_that(key_file: Path) -> None:
    """PX4 before 1.17 (or one without a key) sends unsigned frames: a link given a key turns them away
    and says why, rather than waiting out the connect timeout for a heartbeat."""
    from offboard.transport.signing import SigningError
    from sim_bridge.server import ServerConfig, SimServer
    from sim_bridge.simulation import SimConfig, Simulation

    link = MavlinkLink("udpin://127.0.0.1:0", signing_key=load_key(key_file))
    link.bind()
    server = SimServer(
        Simulation(SimConfig.ideal()),
        ServerConfig(api_port=0, api_remote_port=link.local_port, gcs_port=None),
    )
    server.start()
    try:
        t0 = time.monotonic()
        with pytest.raises(SigningError, match="the vehicle does not sign its messages"):
            link.open(30.0)
        assert time.monotonic() - t0 < 5.0  # two of its 1 Hz heartbeats, not the 30 s timeout
    finally:
        link.close()
        server.stop()
