"""Missions, geofences and MAVLink FTP against sim_bridge: refused at once (sim_bridge/mission.py), seen
on the wire with raw pymavlink and through the real MAVSDK (``mavsdk`` 4.x from PyPI) over UDP loopback."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from typing import Any

import pytest

from sim_bridge.server import ServerConfig, SimServer
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.sim_client import Client

MAV_MISSION_UNSUPPORTED, MAV_MISSION_ACCEPTED = 3, 0


def _ack(client: Client, timeout_s: float = 0.5) -> Any:
    return client.recv_until(lambda m: m.get_type() == "MISSION_ACK" and m.target_system == 245, timeout_s)


def test_mission_fence_and_rally_uploads_are_refused_with_unsupported(
    bridge: tuple[SimServer, Client],
) -> None:
    _, client = bridge
    for mission_type in (0, 1, 2):
        client.send(client.mav.mission_count_encode(1, 1, 3, mission_type))
        ack = _ack(client)
        assert ack is not None, f"no MISSION_ACK for mission_type {mission_type}"
        assert (ack.type, ack.mission_type, ack.target_component) == (
            MAV_MISSION_UNSUPPORTED,
            mission_type,
            190,
        )
    item = client.mav.mission_item_int_encode(1, 1, 0, 6, 16, 0, 1, 0, 0, 0, 0, 473977420, 85455940, 10.0, 0)
    client.send(item)
    assert _ack(client).type == MAV_MISSION_UNSUPPORTED
    client.send(client.mav.mission_clear_all_encode(1, 1, 0))
    assert _ack(client).type == MAV_MISSION_ACCEPTED  # nothing stored: clearing it succeeds
    client.send(client.mav.mission_request_list_encode(1, 1, 1))
    count = client.recv_until(lambda m: m.get_type() == "MISSION_COUNT", 0.5)
    assert count is not None and (count.count, count.mission_type) == (0, 1)
    # another system's upload is not ours to answer
    client.send(client.mav.mission_count_encode(7, 1, 3, 0))
    assert _ack(client, 0.3) is None


def _ftp(client: Client, seq: int, opcode: int, session: int = 0) -> None:
    header = seq.to_bytes(2, "little") + bytes((session, opcode, 0, 0, 0, 0)) + bytes(4)
    client.send(client.mav.file_transfer_protocol_encode(0, 1, 1, list(header.ljust(251, b"\0"))))


def test_ftp_requests_get_a_nak_at_once_and_answers_are_not_answered(
    bridge: tuple[SimServer, Client],
) -> None:
    _, client = bridge
    _ftp(client, seq=41, opcode=3, session=2)  # ListDirectory
    nak = client.recv_until(lambda m: m.get_type() == "FILE_TRANSFER_PROTOCOL", 0.5)
    assert nak is not None, "no FTP answer"
    p = bytes(nak.payload)
    assert int.from_bytes(p[0:2], "little") == 42  # the request's seq + 1
    assert (p[2], p[3], p[4], p[5], p[12]) == (
        2,
        129,
        1,
        3,
        7,
    )  # session, NAK, size 1, req opcode, UnknownCommand
    assert (nak.target_system, nak.target_component) == (245, 190)
    _ftp(client, seq=50, opcode=129)  # a NAK from the client is no request
    assert client.recv_until(lambda m: m.get_type() == "FILE_TRANSFER_PROTOCOL", 0.3) is None


mavsdk = pytest.importorskip("mavsdk")


@pytest.fixture
def mavsdk_bridge(free_udp_port: int) -> Iterator[Any]:
    from mavsdk import ComponentType, Configuration, Mavsdk, log_subscribe, log_unsubscribe

    sim = Simulation(SimConfig(seed=3, speed_factor=5.0))
    server = SimServer(
        sim,
        ServerConfig(
            bind_host="127.0.0.1", api_port=0, api_remote_port=free_udp_port, gcs_port=None, speed=5.0
        ),
    )
    mavsdk_log = logging.getLogger("mavsdk")
    log_subscribe(lambda level, msg, file, line: mavsdk_log.log(10 + 10 * int(level), msg) or True)
    drone = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    drone.add_any_connection(f"udpin://0.0.0.0:{free_udp_port}")
    server.start()
    try:
        system = drone.first_autopilot(15.0)
        assert system is not None, "MAVSDK did not discover the vehicle"
        yield system
    finally:
        server.stop()
        drone.destroy()
        log_unsubscribe()


def _refusal(call: Any) -> BaseException | None:
    try:
        call()
    except Exception as exc:  # MAVSDK reports the refusal as an exception carrying its result
        return exc
    return None


@pytest.mark.slow
@pytest.mark.timeout(60)
def test_mavsdk_mission_geofence_and_ftp_are_answered_with_a_refusal(mavsdk_bridge: Any) -> None:
    """Each request is answered (UNSUPPORTED / the refusal): unanswered, MAVSDK would report TIMEOUT after
    its retries. The answer, not a wall-clock bound, is the check (a busy runner only delays it)."""
    from mavsdk.plugins.ftp import Ftp, FtpResult
    from mavsdk.plugins.geofence import FenceType, Geofence, GeofenceData, GeofenceResult, Point, Polygon
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan, MissionResult

    system = mavsdk_bridge
    mission, fence, ftp = Mission(system), Geofence(system), Ftp(system)
    try:
        item = MissionItem(
            latitude_deg=47.3977420,
            longitude_deg=8.5455940,
            relative_altitude_m=10.0,
            speed_m_s=2.0,
            is_fly_through=True,
            gimbal_pitch_deg=float("nan"),
            gimbal_yaw_deg=float("nan"),
            camera_action=MissionItem.CameraAction.NONE,
            loiter_time_s=float("nan"),
            camera_photo_interval_s=float("nan"),
            acceptance_radius_m=1.0,
            yaw_deg=float("nan"),
            camera_photo_distance_m=float("nan"),
            vehicle_action=MissionItem.VehicleAction.NONE,
        )
        err = _refusal(lambda: mission.upload_mission(MissionPlan([item, item])))
        assert err is not None and err.args[0] == MissionResult.UNSUPPORTED, err

        corners = [Point(47.39, 8.54), Point(47.40, 8.54), Point(47.40, 8.55), Point(47.39, 8.55)]
        err = _refusal(
            lambda: fence.upload_geofence(GeofenceData([Polygon(corners, FenceType.INCLUSION)], []))
        )
        assert err is not None and err.args[0] == GeofenceResult.ERROR, err  # MAVSDK's name for the refusal

        err = _refusal(lambda: ftp.list_directory("/fs/microsd"))
        assert err is not None and err.args[0] == FtpResult.UNSUPPORTED, err
    finally:
        ftp.destroy()
        fence.destroy()
        mission.destroy()
