"""The library examples of docs/library.md (examples/mavsdk_ppc.py: MAVSDK 4's native API;
examples/pymavlink_ppc.py: pymavlink) fly a short triangle on sim_bridge over real UDP, each with its own
MAVLink loop around offboard.Controller, and land. The sim runs at --speed 2 (the controller is on the
vehicle's clock; the examples' wall-clock timeouts are generous). The ground truth, sampled beside the flight,
shows the vehicle flew the path and stands disarmed on the ground at the end."""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from offboard import Controller
from offboard.config import FlightPlan, load_plan
from sim_bridge.estimator import EstimateErrorConfig
from sim_bridge.server import ServerConfig, SimServer
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import FLIGHTS

SPEED = 2.0
CORNERS_NED_M = [[2.0, 0.0, 0.0], [2.0, 2.0, 0.0], [0.0, 0.0, 0.0]]  # a triangle, 2 m up
pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]


def _plan() -> FlightPlan:
    plan = load_plan(FLIGHTS / "square.toml")  # its envelopes and controller, a shorter path: 7 s
    short = dataclasses.replace(plan.plan, takeoff_duration_s=3.0, settle_s=0.5)
    values = {"points_ned_m": CORNERS_NED_M, "speed_mps": 1.0}
    return dataclasses.replace(
        plan, plan=short, trajectory=dataclasses.replace(plan.trajectory, values=values)
    )


class Truth:
    """The simulator's ground truth, sampled at 20 Hz of wall time while the flight runs."""

    def __init__(self, sim: Simulation) -> None:
        self.sim = sim
        self.peak = np.full(3, -np.inf)  # the largest north, east and height reached
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            p = np.array(self.sim.truth.p_ned_m, dtype=float)
            self.peak = np.maximum(self.peak, [p[0], p[1], -p[2]])

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


@pytest.fixture
def vehicle(free_udp_port: int) -> Iterator[tuple[SimServer, int]]:
    # no boot offset or wander of the estimate (test_sim_fidelity.py covers those): estimate and truth agree
    # to the white noise, so the truth shows the tracking the examples report
    sim = Simulation(SimConfig(seed=11, speed_factor=SPEED, estimate_error=EstimateErrorConfig()))
    server = SimServer(
        sim,
        ServerConfig(
            bind_host="127.0.0.1", api_port=0, api_remote_port=free_udp_port, gcs_port=None, speed=SPEED
        ),
    )
    server.start()
    try:
        yield server, free_udp_port
    finally:
        server.stop()


def _check(result: Any, sim: Simulation, truth: Truth, plan: FlightPlan) -> None:
    ctl = Controller(plan)
    assert result.landed
    # every control step of the trajectory was made (50 Hz over track_s), none lost
    assert result.steps >= 0.95 * ctl.track_s * plan.controller.rate_hz, result.steps
    assert result.max_error_m < 0.3, result.max_error_m  # tracked, against the estimate
    assert result.rms_error_m < 0.12, result.rms_error_m
    # ... and the vehicle itself flew the triangle: 2 m north, 2 m east, 2 m up
    assert np.allclose(truth.peak, [2.0, 2.0, 2.0], atol=0.2), truth.peak
    assert sim.truth.on_ground and not sim.armed
    assert np.linalg.norm(sim.truth.p_ned_m[:2]) < 0.5  # the path ends where it began


def test_the_mavsdk_example_flies_the_plan_and_lands(vehicle: tuple[SimServer, int]) -> None:
    pytest.importorskip("mavsdk")
    from examples import mavsdk_ppc

    server, port = vehicle
    plan = _plan()
    truth = Truth(server.sim)
    try:
        result = mavsdk_ppc.fly(plan, f"udpin://127.0.0.1:{port}", timeout_s=60.0)
    finally:
        truth.stop()
    _check(result, server.sim, truth, plan)


def test_the_pymavlink_example_flies_the_plan_and_lands(vehicle: tuple[SimServer, int]) -> None:
    from examples import pymavlink_ppc

    server, port = vehicle
    plan = _plan()
    truth = Truth(server.sim)
    try:
        result = pymavlink_ppc.fly(plan, f"udpin:127.0.0.1:{port}", timeout_s=60.0)
    finally:
        truth.stop()
    _check(result, server.sim, truth, plan)
