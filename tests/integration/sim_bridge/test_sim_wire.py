"""sim_bridge's MAVLink behaviour with raw pymavlink over real UDP loopback (ephemeral ports)."""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import pytest

from sim_bridge.server import ServerConfig, SimServer
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import ROOT
from tests.helpers.sim_client import Client

NAN = math.nan
HOLD, OFFBOARD = 50593792, 393216


def _is(name: str) -> Callable[[Any], bool]:
    return lambda m: m.get_type() == name


def test_streams_start_at_once_with_px4_heartbeat(bridge: tuple[SimServer, Client]) -> None:
    server, client = bridge
    hb = client.recv_until(_is("HEARTBEAT"))  # we never sent anything: it streams to the remote port
    assert hb is not None
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.system_status, hb.mavlink_version) == (
        2,
        12,
        29,
        HOLD,
        3,
        3,
    )
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert all(raw[0] == 0xFD for raw in client.raw)  # MAVLink 2 from the first packet
    assert server.api_port > 0 and server.ports == {"api": server.api_port}


def test_sequence_numbers_advance_by_one_per_frame(bridge: tuple[SimServer, Client]) -> None:
    # PX4 numbers every frame on a link (mod 256); clients measure loss from the gaps.
    _, client = bridge
    msgs = client.collect(1.5)
    seqs = [m.get_seq() for m in msgs]
    assert len(seqs) > 300, "expected several hundred frames in 1.5 s of default streams"
    steps = {(b - a) % 256 for a, b in itertools.pairwise(seqs)}
    assert steps == {1}, f"sequence steps seen: {sorted(steps)[:10]}"


def test_default_onboard_stream_rates(bridge: tuple[SimServer, Client]) -> None:
    _, client = bridge
    msgs = client.collect(1.5)
    by_type: dict[str, list[Any]] = {}
    for m in msgs:
        by_type.setdefault(m.get_type(), []).append(m)
    for name in (
        "SYS_STATUS",
        "GPS_RAW_INT",
        "ATTITUDE",
        "ATTITUDE_QUATERNION",
        "LOCAL_POSITION_NED",
        "GLOBAL_POSITION_INT",
        "EXTENDED_SYS_STATE",
        "HOME_POSITION",
        "ALTITUDE",
        "BATTERY_STATUS",
        "HIGHRES_IMU",
        "ODOMETRY",
        "VFR_HUD",
        "TIMESYNC",
    ):
        assert name in by_type, f"{name} not streamed"

    def rate(name: str) -> float:
        ts = [m.time_boot_ms for m in by_type[name]]
        return (len(ts) - 1) / ((ts[-1] - ts[0]) / 1000.0)

    assert rate("ATTITUDE") == pytest.approx(100.0, rel=0.1)  # in simulated time
    assert rate("LOCAL_POSITION_NED") == pytest.approx(30.0, rel=0.15)
    assert rate("GLOBAL_POSITION_INT") == pytest.approx(50.0, rel=0.1)
    sys_status = by_type["SYS_STATUS"][-1]
    assert sys_status.onboard_control_sensors_health & 268435456  # PREARM_CHECK: armable
    assert sys_status.onboard_control_sensors_present & 32  # GPS
    assert by_type["EXTENDED_SYS_STATE"][-1].landed_state == 1
    assert by_type["TIMESYNC"][-1].tc1 == 0  # a request from the vehicle


def test_set_message_interval_up_to_250_hz(bridge: tuple[SimServer, Client]) -> None:
    _, client = bridge
    client.recv_until(_is("HEARTBEAT"))
    ack = client.command(511, 32, 4000)  # LOCAL_POSITION_NED every 4 ms
    assert ack is not None and ack.result == 0
    assert (ack.target_system, ack.target_component) == (245, 190)
    lpn = [m for m in client.collect(1.0) if m.get_type() == "LOCAL_POSITION_NED"]
    ts = [m.time_boot_ms for m in lpn[5:]]
    assert len(ts) > 100
    assert (len(ts) - 1) / ((ts[-1] - ts[0]) / 1000.0) == pytest.approx(250.0, rel=0.05)
    assert client.command(511, 30, -1).result == 0  # ATTITUDE off
    client.collect(0.2)
    assert not [m for m in client.collect(0.5) if m.get_type() == "ATTITUDE"]
    assert client.command(511, 30, 0).result == 0  # back to default
    assert client.recv_until(_is("ATTITUDE"), 1.0) is not None
    assert client.command(511, 9999, 1000).result == 4  # unknown message: FAILED


def test_request_message_and_capabilities(bridge: tuple[SimServer, Client]) -> None:
    _, client = bridge
    client.recv_until(_is("HEARTBEAT"))
    client.send(client.mav.command_long_encode(1, 1, 512, 0, 148, NAN, NAN, NAN, NAN, NAN, NAN))
    got = client.recv_until(lambda m: m.get_type() in ("AUTOPILOT_VERSION", "COMMAND_ACK"))
    assert got is not None and got.get_type() == "AUTOPILOT_VERSION"  # the message first, then the ACK
    assert got.capabilities == 0xE8FF & ~32
    assert got.flight_sw_version >> 24 == 1 and (got.flight_sw_version >> 16) & 0xFF == 16
    ack = client.recv_until(_is("COMMAND_ACK"))
    assert ack.command == 512 and ack.result == 0
    ack = client.command(512, 242)
    assert ack.result == 0
    assert client.command(512, 7777).result == 2  # unknown: DENIED
    # legacy REQUEST_AUTOPILOT_CAPABILITIES, accepted even at target_system 0
    client.send(client.mav.command_long_encode(0, 0, 520, 0, 1, 0, 0, 0, 0, 0, 0))
    assert client.recv_until(_is("AUTOPILOT_VERSION")) is not None


def test_command_routing_and_acks(bridge: tuple[SimServer, Client]) -> None:
    _, client = bridge
    client.recv_until(_is("HEARTBEAT"))
    assert client.command(400, 1, target=(0, 0), timeout_s=0.6) is None  # broadcast: dropped (<= 1.16)
    assert client.command(400, 1, target=(2, 1), timeout_s=0.4) is None  # another system
    assert client.command(400, 1, target=(1, 77), timeout_s=0.4) is None  # another component
    assert client.command(31010).result == 3  # unknown command: UNSUPPORTED
    # arming in OFFBOARD without a setpoint stream
    assert client.command(176, 1, 6, 0).result == 0
    hb = client.recv_until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == OFFBOARD)
    assert hb is not None and hb.base_mode == 1 and hb.system_status == 0
    ack = client.command(400, 1, target=(1, 0))
    assert ack.result == 1
    # PX4 1.16 SIH's exact words, in two chunks of one text id (50 characters each; the tab marks a text
    # that also went out as an EVENT)
    first = client.recv_until(_is("STATUSTEXT"))
    second = client.recv_until(_is("STATUSTEXT"))
    assert first is not None and second is not None
    words = "Arming denied: Resolve system health failures firs"
    assert (first.severity, first.text, first.chunk_seq) == (2, words, 0)
    assert (second.text, second.chunk_seq) == ("t\t", 1) and second.id == first.id != 0
    # with a stream, it arms
    client.send(
        client.mav.set_position_target_local_ned_encode(0, 1, 1, 1, 3135, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    )
    assert client.command(400, 1).result == 0
    hb = client.recv_until(lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & 128)
    assert hb is not None and hb.base_mode == 145 and hb.system_status == 4
    # COMMAND_INT is routed the same way
    client.send(client.mav.command_int_encode(1, 1, 0, 400, 0, 0, 0, NAN, NAN, NAN, 0, 0, NAN))
    ack = client.recv_until(_is("COMMAND_ACK"))
    assert ack.command == 400 and ack.result == 0  # disarm on the ground
    # SET_MODE (msg 11) answers as DO_SET_MODE
    client.send(client.mav.set_mode_encode(1, 1, HOLD))
    ack = client.recv_until(_is("COMMAND_ACK"))
    assert ack.command == 176 and ack.result == 0
    assert client.recv_until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == HOLD) is not None


def test_parameters_list_read_set_take_effect(bridge: tuple[SimServer, Client]) -> None:
    server, client = bridge
    client.recv_until(_is("HEARTBEAT"))
    client.send(client.mav.param_request_list_encode(1, 1))
    values = {}
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        for m in client.poll():
            if m.get_type() == "PARAM_VALUE":
                values[m.param_id] = m
        if values and len(values) == next(iter(values.values())).param_count:
            break
    assert "COM_OF_LOSS_T" in values and "MPC_THR_HOVER" in values
    assert len(values) == values["COM_OF_LOSS_T"].param_count
    assert values["COM_OF_LOSS_T"].param_value == pytest.approx(2.0)  # scaled by --speed 2
    # integers travel byte-wise, as PX4 sends them
    pv = values["COM_OBL_RC_ACT"]
    assert pv.param_type == 6 and struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 0
    client.send(client.mav.param_set_encode(1, 1, b"MPC_THR_HOVER", 0.55, 9))
    pv = client.recv_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MPC_THR_HOVER")
    assert pv.param_value == pytest.approx(0.55)
    assert server.sim.autopilot.params["MPC_THR_HOVER"] == pytest.approx(0.55)
    as_float = struct.unpack("<f", struct.pack("<i", 4))[0]
    client.send(client.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", as_float, 6))
    pv = client.recv_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OBL_RC_ACT")
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 4
    assert server.sim.params["COM_OBL_RC_ACT"] == 4.0
    # read-only and out-of-range values are refused: the reply carries the value still in force
    seven = struct.unpack("<f", struct.pack("<i", 7))[0]
    client.send(client.mav.param_set_encode(1, 1, b"MAV_SYS_ID", seven, 6))
    pv = client.recv_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MAV_SYS_ID")
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 1
    client.send(client.mav.param_set_encode(1, 1, b"MPC_THR_HOVER", 5.0, 9))
    pv = client.recv_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MPC_THR_HOVER")
    assert pv.param_value == pytest.approx(0.55)
    client.send(client.mav.param_request_read_encode(1, 1, b"MPC_THR_HOVER", -1))
    pv = client.recv_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MPC_THR_HOVER")
    assert pv.param_value == pytest.approx(0.55)


def test_timesync_and_ping_answered(bridge: tuple[SimServer, Client]) -> None:
    _, client = bridge
    client.recv_until(_is("HEARTBEAT"))
    client.send(client.mav.timesync_encode(0, 123456789))
    reply = client.recv_until(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == 123456789)
    assert reply is not None and reply.tc1 > 0
    client.send(client.mav.ping_encode(42, 7, 0, 0))
    pong = client.recv_until(lambda m: m.get_type() == "PING" and m.seq == 7)
    assert pong is not None and (pong.target_system, pong.target_component) == (245, 190)


def test_bad_input_never_hurts(bridge: tuple[SimServer, Client]) -> None:
    server, client = bridge
    client.recv_until(_is("HEARTBEAT"))
    good = client.mav.command_long_encode(1, 1, 400, 0, 1, NAN, NAN, NAN, NAN, NAN, NAN).pack(client.mav)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(good)
    unknown[7:10] = (60000).to_bytes(3, "little")  # msgid nobody knows
    for junk in (os.urandom(300), b"\xfd", good[:12], bytes(bad_crc), bytes(unknown), b"", b"\xfe\x09" * 40):
        client.send_raw(junk)
    client.send(
        client.mav.set_position_target_local_ned_encode(
            0, 1, 1, 1, 0, math.inf, NAN, -math.inf, NAN, math.inf, NAN, math.inf, 1e38, NAN, math.inf, NAN
        )
    )
    time.sleep(0.2)
    assert not server.sim.armed  # the bad-CRC copy of the arm command did nothing
    ack = client.command(176, 1, 4, 3)  # the vehicle still answers
    assert ack is not None and ack.result == 0
    assert client.recv_until(_is("HEARTBEAT")) is not None
    assert server.links["api"].bad_count > 0


def test_latches_the_first_peer() -> None:
    first, second = Client(), Client()
    sim = Simulation(SimConfig.ideal())
    server = SimServer(
        sim,
        ServerConfig(
            bind_host="127.0.0.1",
            api_port=0,
            api_remote_port=first.port,
            gcs_port=0,
            gcs_remote_port=first.port,
            speed=1.0,
        ),
    )
    with server:
        first.server = second.server = ("127.0.0.1", server.api_port)
        assert first.recv_until(_is("HEARTBEAT")) is not None
        ack = second.command(176, 1, 4, 3)  # the second client speaks first on the API link
        assert ack is not None
        first.collect(0.3)
        assert second.recv_until(_is("HEARTBEAT")) is not None
        # from now on the API link talks to `second` only; the GCS link still streams to `first`
        got = [m for m in first.collect(0.5) if m.get_type() == "HEARTBEAT"]
        assert got  # from the GCS link
        assert server.links["api"].remote == ("127.0.0.1", second.port)
        assert server.gcs_port and server.gcs_port != server.api_port
    first.close()
    second.close()


def test_speed_factor_runs_sim_time_faster_with_wall_clock_heartbeats() -> None:
    """--speed 5 on a wall clock the test moves: one second of it, in 20 steps each waited for (an
    event, so a busy runner only makes the test slower), is 5 s of simulated time and no more; the
    heartbeats follow simulated time (1 Hz: 5 or 6 with the first), not the 1 per wall second floor."""
    client = Client()
    sim = Simulation(SimConfig.ideal())
    wall_s = [0.0]
    config = ServerConfig(
        bind_host="127.0.0.1", api_port=0, api_remote_port=client.port, gcs_port=None, speed=5.0
    )
    with SimServer(sim, config, wall_clock=lambda: wall_s[0]) as server:
        client.server = ("127.0.0.1", server.api_port)
        hbs = [client.recv_until(lambda m: m.get_type() == "HEARTBEAT", 30.0)]  # its clock is read
        assert hbs[0] is not None
        sim0_s = sim.time_s
        for k in range(1, 21):
            wall_s[0] = 0.05 * k
            hang_guard = time.monotonic() + 30.0
            while sim.time_s < sim0_s + 5.0 * wall_s[0] - 0.5 * sim.dt_s:
                assert time.monotonic() < hang_guard, (k, sim.time_s)
                hbs += [m for m in client.poll() if m.get_type() == "HEARTBEAT"]  # reads as it goes
        hbs += [m for m in client.collect(0.3) if m.get_type() == "HEARTBEAT"]
        assert sim.time_s == pytest.approx(sim0_s + 5.0, abs=sim.dt_s)  # the clock stood: so did it
    assert 5 <= len(hbs) <= 6
    client.close()


def test_cli_prints_where_it_listens_and_exits_cleanly_on_sigint() -> None:
    client = Client()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sim_bridge",
            "--bind",
            "127.0.0.1",
            "--api-port",
            "0",
            "--gcs-port",
            "0",
            "--api-remote-port",
            str(client.port),
            "--gcs-remote-port",
            str(client.port),
            "--speed",
            "2",
            "--seed",
            "3",
            "--disturbance",
            "gusts",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )
    try:
        assert proc.stdout is not None
        lines = []
        info = None
        for _ in range(10):
            line = proc.stdout.readline()
            lines.append(line)
            if line.startswith("SIM_BRIDGE_READY "):
                info = json.loads(line.split(" ", 1)[1])
                break
        assert info is not None, lines
        assert info["api_port"] > 0 and info["api_remote"] == f"127.0.0.1:{client.port}"
        assert any("listening on" in ln and "sending to" in ln for ln in lines)
        hb = client.recv_until(_is("HEARTBEAT"))
        assert hb is not None and hb.autopilot == 12
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
        assert "stopped" in out
        assert proc.returncode == 0, err
        assert "Traceback" not in err
    finally:
        if proc.poll() is None:
            proc.kill()
        client.close()


def test_cli_help_and_bad_options() -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run(
        [sys.executable, "-m", "sim_bridge", "--help"],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=30,
    )
    assert out.returncode == 0
    for opt in (
        "--api-port",
        "--gcs-port",
        "--api-remote-port",
        "--gcs-remote-port",
        "--speed",
        "--airframe",
        "--disturbance",
        "--wind",
        "--position-noise",
        "--velocity-noise",
        "--estimator-delay",
        "--seed",
        "--no-noise",
        "--param",
        "--bind",
        "--remote-host",
    ):
        assert opt in out.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "sim_bridge", "--disturbance", "storm"],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=30,
    )
    assert bad.returncode == 2 and "unknown disturbance 'storm'" in bad.stderr
    assert "Traceback" not in bad.stderr
    bad = subprocess.run(
        [sys.executable, "-m", "sim_bridge", "--param", "NOPE=1"],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=30,
    )
    assert bad.returncode == 2 and "unknown PX4 parameter 'NOPE'" in bad.stderr
    # a port in use: one line, exit 2
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", 0))
    port = blocker.getsockname()[1]
    bad = subprocess.run(
        [sys.executable, "-m", "sim_bridge", "--bind", "127.0.0.1", "--api-port", str(port), "--no-gcs"],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=30,
    )
    blocker.close()
    assert bad.returncode == 2 and f"cannot bind api link to 127.0.0.1:{port}" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_global_position_target_is_flown_in_the_local_frame(bridge: tuple[SimServer, Client]) -> None:
    server, client = bridge
    client.recv_until(_is("HEARTBEAT"))
    h = server.sim.home
    lat = int((h.lat_deg + math.degrees(4.0 / 6371000.0)) * 1e7)  # 4 m north of home
    lon = int(h.lon_deg * 1e7)

    def send() -> None:
        client.send(
            client.mav.set_position_target_global_int_encode(
                0, 1, 1, 6, 2552, lat, lon, 3.0, 0, 0, 0, 0, 0, 0, 0.0, 0
            )
        )

    send()
    assert client.command(176, 1, 6, 0).result == 0
    assert client.command(400, 1).result == 0
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        send()
        client.collect(0.05)
        p = server.sim.truth.p_ned_m
        if abs(p[0] - 4.0) < 0.3 and abs(p[2] + 3.0) < 0.3:
            break
    p = server.sim.truth.p_ned_m
    assert abs(p[0] - 4.0) < 0.3 and abs(p[1]) < 0.3 and abs(p[2] + 3.0) < 0.3


def test_gcs_link_uses_sitl_gcs_rates() -> None:
    api, gcs = Client(), Client()
    sim = Simulation(SimConfig.ideal())
    with SimServer(
        sim,
        ServerConfig(
            bind_host="127.0.0.1",
            api_port=0,
            api_remote_port=api.port,
            gcs_port=0,
            gcs_remote_port=gcs.port,
            speed=2.0,
        ),
    ):
        msgs = gcs.collect(1.2)
    by: dict[str, list[int]] = {}
    for m in msgs:
        if hasattr(m, "time_boot_ms"):
            by.setdefault(m.get_type(), []).append(m.time_boot_ms)

    def rate(name: str) -> float:
        ts = by[name]
        return (len(ts) - 1) / ((ts[-1] - ts[0]) / 1000.0)

    assert rate("ATTITUDE") == pytest.approx(50.0, rel=0.1)  # 15 Hz normal mode, 50 Hz SITL override
    assert rate("LOCAL_POSITION_NED") == pytest.approx(50.0, rel=0.1)
    assert "HIGHRES_IMU" not in by  # not a GCS-link stream
    api.close()
    gcs.close()


def test_cli_exits_cleanly_on_sigterm() -> None:
    client = Client()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sim_bridge",
            "--bind",
            "127.0.0.1",
            "--api-port",
            "0",
            "--no-gcs",
            "--api-remote-port",
            str(client.port),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )
    try:
        assert proc.stdout is not None
        for _ in range(10):
            if proc.stdout.readline().startswith("SIM_BRIDGE_READY "):
                break
        assert client.recv_until(_is("HEARTBEAT")) is not None
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=10)
        assert proc.returncode == 0 and "Traceback" not in err
    finally:
        if proc.poll() is None:
            proc.kill()
        client.close()


def test_pymavlink_mavutil_client_flies_it_like_px4_sitl() -> None:
    """The everyday pymavlink flow: mavutil udpin, wait_heartbeat, PX4 mode names, arm, offboard."""
    from pymavlink import mavutil

    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    master = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    sim = Simulation(SimConfig.ideal())
    try:
        with SimServer(
            sim,
            ServerConfig(bind_host="127.0.0.1", api_port=0, api_remote_port=port, gcs_port=None, speed=4.0),
        ):
            hb = master.wait_heartbeat(timeout=5)
            assert hb is not None and master.target_system == 1 and hb.get_srcComponent() == 1
            assert master.flightmode == "LOITER"
            nan = math.nan

            def setpoint() -> None:
                master.mav.set_position_target_local_ned_send(
                    0, 1, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, 3576, 0, 0, -2.0, 0, 0, 0, 0, 0, 0, nan, nan
                )

            setpoint()
            master.set_mode_px4("OFFBOARD", None, None)
            ack = master.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
            assert ack is not None and ack.command == 176 and ack.result == 0
            master.arducopter_arm()
            ack = master.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
            assert ack is not None and ack.command == 400 and ack.result == 0
            deadline = time.monotonic() + 15.0
            lpn = None
            while time.monotonic() < deadline:
                setpoint()
                msg = master.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1)
                if msg is not None:
                    lpn = msg
                    if abs(msg.z + 2.0) < 0.1 and master.flightmode == "OFFBOARD" and master.motors_armed():
                        break
            assert lpn is not None and abs(lpn.z + 2.0) < 0.1
            assert master.flightmode == "OFFBOARD" and master.motors_armed()
    finally:
        master.close()


def test_every_streamable_message_can_be_requested(bridge: tuple[SimServer, Client]) -> None:
    from sim_bridge.server import STREAMABLE

    _, client = bridge
    client.recv_until(_is("HEARTBEAT"))
    for mid in sorted(STREAMABLE | {148, 435}):
        client.send(client.mav.command_long_encode(1, 1, 512, 0, mid, 0, NAN, NAN, NAN, NAN, NAN))
        got = client.recv_until(lambda m, mid=mid: m.get_msgId() == mid, 2.0)
        assert got is not None, f"message {mid} not delivered"
        ack = client.recv_until(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 512, 2.0)
        assert ack is not None and ack.result == 0, mid
