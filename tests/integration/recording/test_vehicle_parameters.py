"""The vehicle's parameters at connect, over real UDP loopback: MavlinkLink against sim_bridge's
SimServer through a small UDP relay that loses chosen PARAM_VALUE frames (so the retries of missing
indices are exercised on the wire), and a whole flight against a vehicle whose parameters never come
(a warning, and the flight flies on)."""

from __future__ import annotations

import dataclasses
import os
import socket
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import development as mavlink

from offboard.config import load_plan
from offboard.flight.runner import FlightRunner
from offboard.recording.reader import read_log
from offboard.transport.mavlink import MavlinkLink
from sim_bridge.params import SPEC_BY_NAME
from sim_bridge.server import ServerConfig, SimServer
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import FLIGHTS

SPEED = 4.0


class Relay:
    """UDP between the sim (its API link sends here) and our link; ``drop(msg)`` -> True loses a frame
    on its way from the sim."""

    def __init__(self, drop: Callable[[Any], bool]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.sim_addr: tuple[str, int] | None = None
        self.link_addr: tuple[str, int] | None = None
        self.dropped: list[int] = []
        self._drop = drop
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self, sim_port: int, link_port: int) -> None:
        self.sim_addr, self.link_addr = ("127.0.0.1", sim_port), ("127.0.0.1", link_port)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            if addr == self.sim_addr:
                msgs = [m for m in (self._parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
                if any(self._drop(m) for m in msgs):
                    self.dropped.append(msgs[0].get_msgId())
                    continue
                assert self.link_addr is not None
                self.sock.sendto(data, self.link_addr)
            else:
                assert self.sim_addr is not None
                self.sock.sendto(data, self.sim_addr)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self.sock.close()


@pytest.fixture
def relayed() -> Iterator[Callable[[Callable[[Any], bool]], tuple[SimServer, MavlinkLink, Relay]]]:
    made: list[tuple[SimServer, MavlinkLink, Relay]] = []

    def make(drop: Callable[[Any], bool]) -> tuple[SimServer, MavlinkLink, Relay]:
        relay = Relay(drop)
        sim = Simulation(SimConfig(seed=5, speed_factor=SPEED))
        server = SimServer(
            sim,
            ServerConfig(
                bind_host="127.0.0.1", api_port=0, api_remote_port=relay.port, gcs_port=None, speed=SPEED
            ),
        )
        link = MavlinkLink("udpin://127.0.0.1:0")
        link.bind()
        server.start()  # (what it sends before the relay runs waits in the relay's socket)
        relay.start(server.api_port, link.local_port)
        made.append((server, link, relay))
        return server, link, relay

    yield make
    for server, link, relay in made:
        server.stop()
        link.close()
        relay.close()


def test_lost_parameters_are_read_again_by_index_and_all_arrive(relayed: Any) -> None:
    lost_once = {3, 17, 40}
    seen: set[int] = set()

    def drop(m: Any) -> bool:
        if m.get_type() == "PARAM_VALUE" and m.param_index in lost_once and m.param_index not in seen:
            seen.add(m.param_index)
            return True
        return False

    server, link, _relay = relayed(drop)
    link.open(10.0)
    params = link.read_parameters(timeout_s=10.0)
    assert sorted(seen) == sorted(lost_once)  # they really were lost on the wire
    assert params.complete and params.count == len(server.sim.params.names())
    assert params.requests == 1 + len(lost_once)  # the list, then one read per lost index
    expected = server.sim.params.as_dict()
    assert set(params.values) == set(expected)
    for name, value in expected.items():
        got = params.values[name]
        if SPEC_BY_NAME[name].is_int:  # byte-wise integers come back as the integers they are
            assert isinstance(got, int) and got == int(value), name
        else:
            assert got == pytest.approx(value, rel=1e-6), name


def test_a_parameter_that_never_comes_is_reported_missing_within_the_bound(relayed: Any) -> None:
    _server, link, _relay = relayed(lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == 5)
    link.open(10.0)
    params = link.read_parameters(timeout_s=10.0)
    assert params.answered and not params.complete
    assert params.missing_indices == [5]
    assert params.requests == 1 + 3  # three rounds of reads for index 5, then it gives up
    assert params.duration_s < 10.0
    assert "1 indices never came" in params.describe()


def test_a_vehicle_that_sends_no_parameters_is_flown_anyway_with_a_warning(
    relayed: Any, tmp_path: Path
) -> None:
    _server, link, relay = relayed(lambda m: m.get_type() == "PARAM_VALUE")
    plan = load_plan(FLIGHTS / "hover.toml")
    plan = dataclasses.replace(
        plan, plan=dataclasses.replace(plan.plan, takeoff_duration_s=2.0, settle_s=0.5, duration_s=1.0)
    )
    log_path = tmp_path / "silent.mcap"
    result = FlightRunner(plan, link, log_path=log_path, speed=SPEED).run()
    assert result.outcome == "completed", result
    assert relay.dropped  # PARAM_VALUEs were sent and lost
    log = read_log(log_path)
    warnings = [e["message"] for e in log.messages("/events") if e["level"] == 3]
    assert any("did not answer PARAM_REQUEST_LIST" in w for w in warnings), warnings
    assert log.count("/vehicle/parameters") == 0
