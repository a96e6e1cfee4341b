"""The link-fault hook on sim_bridge's sockets (sim_bridge/links.py FaultySocket, docs/faults.md) over real
UDP on loopback, with a SimServer in this process and a raw pymavlink client: each direction on its own,
and the fault clock that starts at the first arming."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import development as mavlink

from sim_bridge.faults import parse_faults
from sim_bridge.server import ServerConfig, SimServer
from sim_bridge.simulation import SimConfig, Simulation

pytestmark = pytest.mark.timeout(60)
REQUEST_MESSAGE, AUTOPILOT_VERSION, ARM = 512, 148, 400


class Client:
    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = int(self.sock.getsockname()[1])
        self.mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        self.server: tuple[str, int] | None = None

    def poll(self, seconds: float) -> list[Any]:
        """Every frame of every datagram for ``seconds``, each datagram parsed on its own."""
        out: list[Any] = []
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            self.server = addr
            p = mavlink.MAVLink(None)
            p.robust_parsing = True
            try:
                out += p.parse_buffer(data) or []
            except Exception:
                out.append(None)
        return out

    def command(self, cmd: int, *params: float) -> None:
        assert self.server is not None
        p = [*params, *([0.0] * (7 - len(params)))]
        self.sock.sendto(self.mav.command_long_encode(1, 1, cmd, 0, *p).pack(self.mav), self.server)


@pytest.fixture
def serve() -> Iterator[Any]:
    started: list[tuple[SimServer, Client]] = []

    def start(*faults: str, speed: float = 2.0) -> tuple[SimServer, Client]:
        client = Client()
        spec = parse_faults(list(faults))
        sim = Simulation(SimConfig.ideal(faults=spec, speed_factor=speed))
        srv = SimServer(
            sim,
            ServerConfig(
                bind_host="127.0.0.1",
                api_port=0,
                api_remote_port=client.port,
                gcs_port=None,
                speed=speed,
                faults=spec,
                fault_seed=5,
            ),
        )
        srv.start()
        started.append((srv, client))
        return srv, client

    yield start
    for srv, client in started:
        srv.stop()
        client.sock.close()


def _types(msgs: list[Any]) -> list[str]:
    return ["?" if m is None else m.get_type() for m in msgs]


def test_corrupt_down_reaches_the_client_as_frames_that_fail(serve: Any) -> None:
    _, client = serve("corrupt=1@down")
    kinds = _types(client.poll(0.6))
    assert len(kinds) > 50
    good = [k for k in kinds if k != "BAD_DATA" and k != "?" and not k.startswith("UNKNOWN_")]
    assert good == [], good[:10]


def test_loss_up_silences_the_commands_but_not_the_telemetry(serve: Any) -> None:
    srv, client = serve("loss=1@up")
    assert "HEARTBEAT" in _types(client.poll(0.5))
    client.command(REQUEST_MESSAGE, AUTOPILOT_VERSION)
    kinds = _types(client.poll(0.6))
    assert "HEARTBEAT" in kinds and "COMMAND_ACK" not in kinds and "AUTOPILOT_VERSION" not in kinds
    fs = srv.links["api"].sock
    assert fs.inb.counts["lost"] >= 1 and fs.out.counts["lost"] == 0


def test_duplicate_down_doubles_every_frame(serve: Any) -> None:
    _, client = serve("duplicate=1@down")
    msgs = [m for m in client.poll(0.6) if m is not None and m.get_type() == "ATTITUDE"]
    seqs = [m.get_seq() for m in msgs]
    assert len(msgs) > 20
    pairs = sum(1 for a, b in zip(seqs[::2], seqs[1::2], strict=False) if a == b)
    assert pairs >= len(seqs) // 2 - 1  # each frame (same sequence number) arrives twice in a row


def test_an_outage_starts_on_the_fault_clock_after_arming(serve: Any) -> None:
    srv, client = serve("outage=0.5:60", speed=2.0)
    assert "HEARTBEAT" in _types(client.poll(0.5))  # not armed yet: no window
    client.command(ARM, 1.0)
    assert "COMMAND_ACK" in _types(client.poll(0.2))  # armed at fault-clock 0, within 0.5 s of sim time
    client.poll(0.5)  # what was sent before the window; then 1 s of simulated time has passed
    assert srv.sim.fault_clock_s is not None and srv.sim.fault_clock_s > 0.5
    assert client.poll(0.4) == []
