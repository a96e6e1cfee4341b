"""Take-off in a steady wind on sim_bridge over real UDP (docs/takeoff.md): sim_bridge's sihsim_quadx with
PX4 SIH's wind (3.35 m/s, SIH_WIND_N = 3, SIH_WIND_E = 1.5), its autopilot keeping the tilt at
MPC_TILTMAX_LND through PX4's take-off ramp. With the plan's ground hold the vehicle stays on the ground
through the ramp and climbs under the disturbance estimate with the full tilt: the true downwind drift
during the climb and the settle stays within 0.3 m and no step leaves the take-off envelope. Without it
(``ground_hold_s = 0``, the take-off before the fix) it drifts metres, as on PX4 (3.4 m measured)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from offboard.config import load_plan
from offboard.flight.machine import Phase
from offboard.flight.records import FlightResult
from offboard.flight.runner import FlightRunner
from offboard.transport.mavlink import MavlinkLink
from sim_bridge.links import ServerConfig
from sim_bridge.server import SimServer
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import FLIGHTS

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

SPEED = 1.0  # real time: the in-thread sim and the runner share the interpreter
AIR_NED_MPS = (-3.0, -1.5, 0.0)  # the air's velocity: SIH_WIND_N = 3, SIH_WIND_E = 1.5 (wind FROM N-NE)
DOWNWIND = np.array(AIR_NED_MPS[:2]) / np.hypot(*AIR_NED_MPS[:2])


def _takeoff(ground_hold_s: float | None) -> tuple[FlightResult, float]:
    """One hover flight (1 s of tracking); returns its result and the largest true downwind displacement
    from the climb's start over the take-off (climb and settle), m."""
    plan = load_plan(FLIGHTS / "hover.toml")
    plan = dataclasses.replace(plan, plan=dataclasses.replace(plan.plan, duration_s=1.0))
    if ground_hold_s is not None:
        takeoff = dataclasses.replace(plan.takeoff, ground_hold_s=ground_hold_s)
        plan = dataclasses.replace(plan, takeoff=takeoff)
    sim = Simulation(SimConfig(airframe="sihsim_quadx", disturbance="wind", wind_ned_mps=AIR_NED_MPS, seed=4))
    link = MavlinkLink("udpin://127.0.0.1:0")
    link.bind()
    server = SimServer(
        sim,
        ServerConfig(
            bind_host="127.0.0.1", api_port=0, api_remote_port=link.local_port, gcs_port=None, speed=SPEED
        ),
    )
    start: list[np.ndarray] = []
    drift: list[float] = []

    def on_step(t_s: float, phase: Phase, ref: Any, out: Any) -> None:
        if phase is not Phase.TAKEOFF:
            return
        with server.lock:
            p = np.array(server.sim.truth.p_ned_m[:2])
        if not start:
            start.append(p)
        drift.append(float(DOWNWIND @ (p - start[0])))

    server.start()
    try:
        res = FlightRunner(plan, link, speed=SPEED, on_step=on_step, connection=link.url).run()
    finally:
        server.stop()
    assert drift, res.reason
    return res, max(drift)


def test_takeoff_in_wind_keeps_within_the_takeoff_envelope() -> None:
    res, drift_m = _takeoff(None)  # the plan's default ground hold
    assert res.outcome == "completed", res.reason
    assert drift_m <= 0.3, drift_m
    assert res.steps_outside_takeoff == 0
    assert res.tracking_violations == 0


def test_takeoff_without_the_ground_hold_drifts_as_on_px4() -> None:
    """The cause, reproduced: in the air during PX4's ramp at 12 deg of tilt, 3.35 m/s of wind wins."""
    res, drift_m = _takeoff(0.0)
    assert res.flown, res.reason
    assert drift_m > 1.0, drift_m
    assert res.steps_outside_takeoff > 0
