"""SET_MESSAGE_INTERVAL against a running simulation (issue 12, defect 2): the stream table changes under
the server's lock, HEARTBEAT's interval is PX4's own, and intervals shorter than 4 ms (250 Hz) are clamped."""

from __future__ import annotations

import itertools
import logging
import math
import socket
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import development as mavlink

from sim_bridge.server import ServerConfig, SimServer
from sim_bridge.simulation import SimConfig, Simulation

NAN = math.nan


@pytest.fixture
def served(request: pytest.FixtureRequest) -> Iterator[tuple[SimServer, socket.socket, Any]]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    server = SimServer(
        Simulation(SimConfig.ideal()),
        ServerConfig(
            bind_host="127.0.0.1",
            api_port=0,
            api_remote_port=sock.getsockname()[1],
            gcs_port=None,
            speed=request.param if hasattr(request, "param") else 2.0,
        ),
    )
    server.start()
    sock.connect(("127.0.0.1", server.api_port))
    try:
        yield server, sock, mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    finally:
        server.stop()
        sock.close()


def _ack(sock: socket.socket, command: int, timeout_s: float = 2.0) -> Any:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            data = sock.recv(65535)
        except TimeoutError:
            continue
        for m in parser.parse_buffer(data) or []:
            if m.get_type() == "COMMAND_ACK" and m.command == command:
                return m
    return None


@pytest.mark.parametrize("served", [20.0], indirect=True)
def test_hammered_intervals_never_break_a_simulation_tick(
    served: tuple[SimServer, socket.socket, Any], caplog: pytest.LogCaptureFixture
) -> None:
    """A thread switching streams off and on as fast as UDP carries it, while the simulation thread sends
    them: before the fix every collision was a RuntimeError (dictionary changed size during iteration)
    logged as a failed simulation step, and the tick was lost."""
    server, sock, mav = served
    caplog.set_level(logging.ERROR, logger="sim_bridge.server")
    switch_s = sys.getswitchinterval()
    sys.setswitchinterval(1e-5)  # threads change hands often: the race shows in seconds, not hours
    stop = threading.Event()
    sent = [0]

    def hammer() -> None:
        msgids = (30, 31, 33, 74, 83, 85, 105, 111, 141, 331)
        for rnd in itertools.count():
            if stop.is_set():
                return
            interval_us = -1.0 if rnd % 2 else 20000.0  # off, then on again: the table resizes
            for mid in msgids:
                sock.send(mav.command_long_encode(1, 1, 511, 0, mid, interval_us, 0, 0, 0, 0, 0).pack(mav))
                sent[0] += 1

    t = threading.Thread(target=hammer, daemon=True)
    t.start()
    try:
        time.sleep(2.0)
    finally:
        stop.set()
        t.join(2.0)
        sys.setswitchinterval(switch_s)
    failed = [r for r in caplog.records if "simulation step failed" in r.getMessage()]
    assert sent[0] > 2000
    assert server.sim.time_s > 1.0
    assert failed == [], f"{len(failed)} lost ticks: {failed[0].exc_info}"


def test_intervals_below_4_ms_are_clamped_to_250_hz(served: tuple[SimServer, socket.socket, Any]) -> None:
    server, sock, mav = served
    sock.send(mav.command_long_encode(1, 1, 511, 0, 32, 100.0, 0, 0, 0, 0, 0).pack(mav))  # 10 kHz asked
    ack = _ack(sock, 511)
    assert ack is not None and ack.result == 0  # accepted, as PX4 accepts it, and served at its top rate
    assert server.links["api"].intervals_s[32] == pytest.approx(0.004)
    sock.send(mav.command_long_encode(1, 1, 510, 0, 32, 0, 0, 0, 0, 0, 0).pack(mav))
    assert _ack(sock, 510) is not None
    assert server.links["api"].intervals_s[32] == pytest.approx(0.004)


def test_heartbeat_interval_is_refused_as_px4_refuses_it(
    served: tuple[SimServer, socket.socket, Any],
) -> None:
    server, sock, mav = served
    sock.send(mav.command_long_encode(1, 1, 511, 0, 0, 1000.0, 0, 0, 0, 0, 0).pack(mav))
    ack = _ack(sock, 511)
    assert ack is not None and ack.result == 4  # MAV_RESULT_FAILED (PX4: set_message_interval refuses 0)
    assert server.links["api"].intervals_s[0] == pytest.approx(1.0)
