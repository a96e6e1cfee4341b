"""The in-thread sim_bridge server behind a raw pymavlink client, shared by the wire tests here."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from sim_bridge.server import ServerConfig, SimServer
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.sim_client import Client


@pytest.fixture
def bridge() -> Iterator[tuple[SimServer, Client]]:
    client = Client()
    sim = Simulation(SimConfig.ideal())
    server = SimServer(
        sim,
        ServerConfig(
            bind_host="127.0.0.1", api_port=0, api_remote_port=client.port, gcs_port=None, speed=2.0
        ),
    )
    server.start()
    client.server = ("127.0.0.1", server.api_port)
    try:
        yield server, client
    finally:
        server.stop()
        client.close()
