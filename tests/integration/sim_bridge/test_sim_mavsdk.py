"""Interoperability: the real MAVSDK library (``mavsdk`` 4.x, the native C++ core) flies sim_bridge.

MAVSDK binds ``udpin://0.0.0.0:PORT`` and waits for the vehicle to speak first, as with PX4 SITL; the
sim's API link sends to that port. The sim runs at --speed 5 (MAVSDK's timeouts are wall-clock: the
heartbeat keeps >= 1 Hz of wall clock, COM_OF_LOSS_T is scaled like PX4_SIM_SPEED_FACTOR does).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import Autopilot, ComponentType, Configuration, Mavsdk, log_subscribe, log_unsubscribe  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import AccelerationNed, Offboard, PositionNedYaw, VelocityNedYaw  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry  # noqa: E402

from sim_bridge.estimator import EstimateErrorConfig  # noqa: E402
from sim_bridge.server import ServerConfig, SimServer  # noqa: E402
from sim_bridge.simulation import SimConfig, Simulation  # noqa: E402

SPEED = 5.0


def _wait(pred: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")


@pytest.fixture
def flight(free_udp_port: int) -> Iterator[tuple[SimServer, Any]]:
    port = free_udp_port
    # the protocol is under test here: no boot offset or wander of the estimate
    # (tests/integration/sim_bridge/test_sim_fidelity.py covers those), so estimate and truth agree to the
    # white noise
    sim = Simulation(SimConfig(seed=11, speed_factor=SPEED, estimate_error=EstimateErrorConfig()))
    server = SimServer(
        sim, ServerConfig(bind_host="127.0.0.1", api_port=0, api_remote_port=port, gcs_port=None, speed=SPEED)
    )
    mavsdk_log = logging.getLogger("mavsdk")
    # MAVSDK's own log lines go to Python logging (pytest shows them with a failure) instead of the terminal
    log_subscribe(lambda level, msg, file, line: mavsdk_log.log(10 + 10 * int(level), msg) or True)
    drone = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    drone.add_any_connection(f"udpin://0.0.0.0:{port}")
    server.start()
    try:
        yield server, drone
    finally:
        server.stop()
        drone.destroy()
        log_unsubscribe()


@pytest.mark.slow
@pytest.mark.timeout(150)
def test_mavsdk_discovers_arms_flies_offboard_lands_and_disarms(flight: tuple[SimServer, Any]) -> None:
    server, drone = flight
    sim = server.sim
    system = drone.first_autopilot(15.0)
    assert system is not None, "MAVSDK did not discover the vehicle"
    assert system.has_autopilot() and system.is_connected()
    assert system.autopilot_type() == Autopilot.PX4
    telemetry = Telemetry(system)
    action = Action(system)
    offboard = Offboard(system)
    try:
        # telemetry: health from SYS_STATUS, mode from HEARTBEAT, landed state, local position
        _wait(
            lambda: telemetry.health().is_armable and telemetry.health().is_local_position_ok,
            15.0,
            "armable + local position ok",
        )
        _wait(lambda: telemetry.health().is_home_position_ok, 15.0, "home position")
        assert telemetry.flight_mode() == FlightMode.HOLD
        assert telemetry.landed_state() == LandedState.ON_GROUND and not telemetry.armed()
        pv = telemetry.position_velocity_ned()
        assert abs(pv.position.down_m) < 0.2

        # position setpoints: take off to 3 m in offboard
        offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -3.0, 0.0))
        offboard.start()  # DO_SET_MODE while disarmed: accepted
        _wait(lambda: telemetry.flight_mode() == FlightMode.OFFBOARD, 10.0, "OFFBOARD in the heartbeat")
        action.arm()
        _wait(lambda: telemetry.armed(), 5.0, "armed")
        _wait(
            lambda: (
                abs(telemetry.position_velocity_ned().position.down_m + 3.0) < 0.15 and telemetry.in_air()
            ),
            20.0,
            "hover at 3 m",
        )
        assert abs(sim.truth.p_ned_m[2] + 3.0) < 0.3

        # velocity setpoints: 1 m/s north
        offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
        _wait(
            lambda: abs(telemetry.position_velocity_ned().velocity.north_m_s - 1.0) < 0.1, 15.0, "1 m/s north"
        )
        assert telemetry.flight_mode() == FlightMode.OFFBOARD

        # acceleration setpoints: brake at 1 m/s^2 (NED, gravity excluded)
        offboard.set_acceleration_ned(AccelerationNed(-1.0, 0.0, 0.0))
        _wait(lambda: telemetry.position_velocity_ned().velocity.north_m_s < 0.2, 10.0, "braking")
        assert sim.truth.v_ned_mps[0] < 0.5 and abs(sim.truth.v_ned_mps[2]) < 0.5
        north = telemetry.position_velocity_ned().position.north_m
        assert north > 0.5  # it flew north
        offboard.set_position_ned(PositionNedYaw(north, 0.0, -3.0, 0.0))
        _wait(lambda: max(abs(v) for v in sim.truth.v_ned_mps) < 0.3, 15.0, "settled")

        # land and auto-disarm
        action.land()
        _wait(lambda: telemetry.flight_mode() == FlightMode.LAND, 5.0, "LAND")
        _wait(lambda: telemetry.landed_state() == LandedState.ON_GROUND, 30.0, "touchdown")
        _wait(lambda: not telemetry.armed(), 15.0, "auto-disarm")
        assert sim.truth.on_ground and sim.truth.p_ned_m[2] == 0.0
        assert not sim.armed and abs(sim.truth.p_ned_m[0] - north) < 1.0
        assert math.isfinite(telemetry.position_velocity_ned().position.north_m)
    finally:
        offboard.destroy()
        action.destroy()
        telemetry.destroy()
