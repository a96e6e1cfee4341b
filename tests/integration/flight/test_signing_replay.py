"""The client's signing against frames that are correctly signed but should not count (offboard/transport/
signing.py, docs/signing.md), over real UDP on loopback: a "vehicle" socket signs with pymavlink as PX4
1.17 would. Frames recorded on the vehicle's other link and replayed into ours, and a vehicle whose
signing clock was pushed a year ahead."""

from __future__ import annotations

import os
import socket
import time
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import development as mavlink

from offboard.transport.link import MavResult
from offboard.transport.mavlink import MavlinkLink
from sim_bridge.signing import signing_timestamp

KEY = bytes(range(32))
HOLD = 50593792  # AUTO.LOITER
OFFBOARD = 393216
POSCTL = 196608


def _signer(link_id: int, unix_s: float) -> Any:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key = KEY
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = signing_timestamp(unix_s)
    return mav


def _heartbeat(mav: Any, custom_mode: int) -> bytes:
    return bytes(mav.heartbeat_encode(2, 12, 129, custom_mode, 4).pack(mav))


def _our_stream_ahead(streams: dict[tuple[int, int, int], int]) -> bool:
    """The vehicle's replay table holds our stream (246/191) more than a day ahead of now."""
    day_ahead = signing_timestamp(time.time() + 86400.0)
    return any(k[1:] == (246, 191) and v > day_ahead for k, v in streams.items())


def _wait_mode(link: MavlinkLink, custom_mode: int) -> Any:
    hang_guard = time.monotonic() + 10.0
    while link.snapshot().custom_mode != custom_mode:
        assert time.monotonic() < hang_guard, link.snapshot()
        time.sleep(0.005)
    return link.snapshot()


def test_frames_replayed_from_the_vehicles_other_link_are_rejected() -> None:
    """Signed heartbeats recorded 30 s ago on the vehicle's GCS link (link id 0) and replayed into the
    flight's link are valid MAVLink (a new link id's stream may start up to a minute behind), yet older
    than what the vehicle already sent on the flight's link (id 1): all 40 are rejected, and the mode
    they claim (Hold) never reaches the client. A fresh frame on link 0 is still accepted."""
    link = MavlinkLink("udpin://127.0.0.1:0", signing_key=KEY)
    link.bind()
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    to = ("127.0.0.1", link.local_port)
    now = time.time()
    recorded = [_heartbeat(g, HOLD) for g in [_signer(0, now - 30.0)] for _ in range(40)]
    api = _signer(1, now)
    try:
        vehicle.sendto(_heartbeat(api, OFFBOARD), to)
        assert link.open(5.0).custom_mode == OFFBOARD
        for frame in recorded:
            vehicle.sendto(frame, to)
        vehicle.sendto(_heartbeat(api, POSCTL), to)  # after them, in order on loopback: an event
        tel = _wait_mode(link, POSCTL)
        assert tel.heartbeat_count == 2  # none of the 40 counted
        assert link._signing is not None and link._signing.cross_link_replays == 40
        gcs_now = _signer(0, time.time() + 1.0)  # the other link, live: newer than anything seen
        vehicle.sendto(_heartbeat(gcs_now, HOLD), to)
        assert _wait_mode(link, HOLD).heartbeat_count == 3
    finally:
        link.close()
        vehicle.close()


def test_a_vehicle_signing_a_year_ahead_names_it_when_a_command_is_not_acked() -> None:
    """One signed frame stamped a year ahead pushes the vehicle's signing clock there (the MAVLink
    library keeps the newest timestamp); our frames then look old to it and get no answer. The client
    says so instead of only "no COMMAND_ACK"."""
    link = MavlinkLink("udpin://127.0.0.1:0", signing_key=KEY, command_timeout_s=0.05, command_retries=1)
    link.bind()
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    try:
        vehicle.sendto(
            _heartbeat(_signer(1, time.time() + 365 * 86400.0), OFFBOARD), ("127.0.0.1", link.local_port)
        )
        link.open(5.0)
        res = link.command(400, [1.0])  # arm: the vehicle does not answer
    finally:
        link.close()
        vehicle.close()
    assert res.result is MavResult.TIMEOUT
    assert res.reason.startswith("no COMMAND_ACK after 2 tries (the vehicle's signing timestamp is 365"), (
        res.reason
    )
    assert "days ahead of this computer's clock" in res.reason


def test_a_future_frame_that_locked_the_vehicle_out_is_named_in_the_timeout() -> None:
    """A correctly signed frame stamped a year ahead, with our ids, reaches sim_bridge (signing
    required) after the client connected: the vehicle's replay table now holds our stream a year ahead,
    so every frame we send after it is turned away as a replay, and the vehicle's own frames (stamped by
    its clock) show nothing wrong. The command's timeout says what probably happened."""
    from sim_bridge.server import ServerConfig, SimServer
    from sim_bridge.simulation import SimConfig, Simulation

    link = MavlinkLink("udpin://127.0.0.1:0", signing_key=KEY, command_timeout_s=0.1, command_retries=1)
    link.bind()
    sim = Simulation(SimConfig(seed=1))
    sim.params.set("MAV_SIGN_CFG", 2.0)
    cfg = ServerConfig(
        bind_host="127.0.0.1", api_port=0, api_remote_port=link.local_port, gcs_port=None, signing_key=KEY
    )
    server = SimServer(sim, cfg)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.start()
    try:
        link.open(10.0)
        assert link.command(400, [0.0]).result is not MavResult.TIMEOUT  # answered: a refusal or not
        ours = mavlink.MAVLink(None, srcSystem=246, srcComponent=191)  # our ids and our link id
        ours.signing.secret_key, ours.signing.sign_outgoing = KEY, True
        ours.signing.link_id = link._conn.mav.signing.link_id  # (pymavlink numbers links per process)
        ours.signing.timestamp = signing_timestamp(time.time() + 365 * 86400.0)
        attacker.sendto(
            bytes(ours.heartbeat_encode(6, 8, 0, 0, 4).pack(ours)), ("127.0.0.1", server.api_port)
        )
        hang_guard = time.monotonic() + 10.0
        while not _our_stream_ahead(server.signing._streams):  # the vehicle took it: an event
            assert time.monotonic() < hang_guard
            time.sleep(0.01)
        res = link.command(400, [0.0])
    finally:
        server.stop()
        link.close()
        attacker.close()
    assert res.result is MavResult.TIMEOUT
    assert res.reason.startswith("no COMMAND_ACK after 2 tries (signed link: the vehicle probably turns"), (
        res.reason
    )
