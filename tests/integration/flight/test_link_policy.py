"""The client's udpin link talks to the vehicle only (offboard/transport/udpin.py, docs/signing.md "Who
the client talks to"), over real UDP on loopback against an in-process sim_bridge: hundreds of other
local senders during a flight change nothing and hear nothing, a vehicle that latched another sender
gets an error that says so, and a second client on a taken port is refused."""

from __future__ import annotations

import dataclasses
import json
import socket
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from offboard.config import load_plan
from offboard.errors import OffboardError
from offboard.flight.runner import FlightRunner
from offboard.flight.session import run_flight
from offboard.flight.setup import controller_config
from offboard.transport.mavlink import MavlinkLink
from sim_bridge.server import ServerConfig, SimServer
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import FLIGHTS

SPEED = 2.0  # light on a busy runner: the sim, the link and the runner share one process
FOREIGN = 300


class CountingSocket:
    """The link's socket, counting what it sends (every other call goes to the socket)."""

    def __init__(self, sock: socket.socket) -> None:
        self._sock = sock
        self.sent = 0

    def sendto(self, data: bytes, addr: Any) -> int:
        self.sent += 1
        return self._sock.sendto(data, addr)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sock, name)


def _short_hover() -> Any:
    plan = load_plan(FLIGHTS / "hover.toml")
    return dataclasses.replace(
        plan,
        plan=dataclasses.replace(plan.plan, takeoff_duration_s=2.0, settle_s=0.5, duration_s=1.5),
        failsafe=dataclasses.replace(plan.failsafe, command_timeout_s=1.0),  # patient when loaded
    )


def _server(sim_remote_port: int) -> SimServer:
    sim = Simulation(SimConfig(seed=5, speed_factor=SPEED))
    cfg = ServerConfig(
        bind_host="127.0.0.1", api_port=0, api_remote_port=sim_remote_port, gcs_port=None, speed=SPEED
    )
    return SimServer(sim, cfg)


def _foreign_senders(port: int, n: int) -> list[socket.socket]:
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        s.sendto(b"x", ("127.0.0.1", port))
        socks.append(s)
    return socks


def _received(socks: list[socket.socket]) -> int:
    got = 0
    for s in socks:
        while True:
            try:
                s.recv(65535)
            except BlockingIOError:
                break
            got += 1
    return got


@pytest.mark.timeout(180)
def test_three_hundred_foreign_senders_during_a_flight_are_dropped_and_hear_nothing(tmp_path: Path) -> None:
    """300 local sockets each send the client one byte once it flies (and again later): the flight
    completes, no thread dies, every frame goes out once, to the vehicle, and none of them receives a
    byte. (pymavlink's udpin sent each frame to all 301, and its heartbeat thread died iterating the
    growing set of senders.)"""
    link = MavlinkLink("udpin://127.0.0.1:0")
    link.bind()
    counting = CountingSocket(link._conn.port)
    link._conn.port = counting
    server = _server(link.local_port)
    died: list[str] = []
    old_hook = threading.excepthook
    threading.excepthook = lambda a: died.append(f"{a.thread.name if a.thread else '?'}: {a.exc_value!r}")
    foreign: list[socket.socket] = []
    orig_wait = link.wait_position

    def wait(after_seq: int, timeout_s: float) -> Any:
        tel = orig_wait(after_seq, timeout_s)
        if (
            len(foreign) < 2 * FOREIGN
            and tel.armed
            and tel.position_ned_m[2] < -0.5 * (1 + len(foreign) // FOREIGN)
        ):
            foreign.extend(_foreign_senders(link.local_port, FOREIGN))  # at 0.5 m, then 1 m up
        return tel

    link.wait_position = wait  # type: ignore[method-assign]
    server.start()
    try:
        result = FlightRunner(_short_hover(), link, log_path=tmp_path / "f.mcap", speed=SPEED).run()
    finally:
        threading.excepthook = old_hook
        server.stop()
        link.close()
    heard = _received(foreign)
    for s in foreign:
        s.close()
    # flown to the end (a tracking breach on a loaded runner is not this test's business)
    assert result.outcome in ("completed", "completed_with_breach"), result.reason
    assert not died, died  # no thread of the link (or any other) ended on an exception
    assert len(foreign) == 2 * FOREIGN
    # counted and dropped (a few of a burst may be lost in the kernel's socket buffer before)
    assert 0.5 * 2 * FOREIGN <= link.foreign_datagrams <= 2 * FOREIGN
    # each frame sent once, not once per sender (none before the vehicle's first heartbeat chose it)
    assert counting.sent == link.messages_out - link._conn.unsent
    assert heard == 0


def test_a_vehicle_that_latched_another_sender_gives_an_error_that_says_so(
    capsys: pytest.CaptureFixture[str], free_udp_port: int
) -> None:
    """sim_bridge, like PX4, latches the first address that sends to its API port: one datagram from
    another program first, and the vehicle's telemetry goes there. The client's reason names it."""
    decoy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    decoy.bind(("127.0.0.1", 0))
    server = _server(free_udp_port)  # streams to the client's port from the start, as PX4 to 14540
    server.start()
    link = MavlinkLink(f"udpin://127.0.0.1:{free_udp_port}")
    try:
        decoy.sendto(b"garbage", ("127.0.0.1", server.api_port))  # before the client is up
        hang_guard = time.monotonic() + 30.0
        while server.links["api"].remote != decoy.getsockname():  # the vehicle latched the decoy
            assert time.monotonic() < hang_guard
            time.sleep(0.01)
        link.bind()
        plan = _short_hover()
        plan = dataclasses.replace(plan, failsafe=dataclasses.replace(plan.failsafe, connect_timeout_s=1.0))
        code = run_flight(
            plan,
            link,
            controller_cfg=controller_config(plan),
            log_path=None,
            speed=SPEED,
            connection=link.url,
            json_out=True,
            command="fly",
        )
    finally:
        server.stop()
        link.close()
        decoy.close()
    out, _ = capsys.readouterr()
    reason = json.loads(out.strip().splitlines()[-1])["reason"]
    assert code != 0
    assert reason.startswith(f"no PX4 autopilot heartbeat on {link.url} within 1 s"), reason
    assert "nothing at all arrived" in reason and "latch" in reason and "restart the vehicle" in reason


def test_a_second_client_on_a_taken_port_is_refused_not_silently_bound() -> None:
    first = MavlinkLink("udpin://127.0.0.1:0")
    first.bind()
    try:
        second = MavlinkLink(f"udpin://127.0.0.1:{first.local_port}")
        with pytest.raises(OffboardError) as exc:
            second.bind()
        assert f"cannot listen on udpin 127.0.0.1:{first.local_port}: " in str(exc.value)
        assert "another offboard" in str(exc.value)
    finally:
        first.close()
