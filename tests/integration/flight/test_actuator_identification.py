"""Identification of the vehicle's acceleration response on sim_bridge, the data behind the controller's
``actuator_tau_s`` (docs/controller.md, "The actuator model").

In-process flight: take off and hover under the default controller, then, 2 s into the hover, replace
the setpoint by open-loop acceleration steps (+A for 1 s, -A for 1 s, 0) on one axis and record the
*measured* velocity (LOCAL_POSITION_NED, what the controller sees, noise off). A first-order response
a' = (u - a)/tau with the setpoint held over each 20 ms sample is fitted to it (grid over tau, linear
least squares for the initial velocity and a constant drift at each tau)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from offboard.config import load_plan
from offboard.control import PositionControllerConfig
from offboard.flight.machine import Phase
from offboard.flight.runner import FlightRunner
from offboard.transport.inprocess import InProcessLink
from sim_bridge.estimator import EstimateErrorConfig
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import FLIGHTS


def _step_response(axis: int, amp_mps2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    plan = load_plan(FLIGHTS / "hover.toml")
    plan = dataclasses.replace(plan, plan=dataclasses.replace(plan.plan, duration_s=6.0))
    # noise off: neither white noise nor the PX4-like estimate error (sim_bridge/estimator.py)
    sim = Simulation(
        SimConfig(seed=0, position_noise_m=0.0, velocity_noise_mps=0.0, estimate_error=EstimateErrorConfig())
    )
    link = InProcessLink(sim, position_rate_hz=50.0)
    runner = FlightRunner(plan, link, record_raw=False)
    orig_send = link.send_accel_ned
    rows: list[tuple[float, float, float]] = []
    t_track: list[float] = []

    def send(accel: np.ndarray, time_boot_ms: int) -> object:
        if runner.phase is Phase.TRACK:
            t = sim.time_s
            if not t_track:
                t_track.append(t)
            tr = t - t_track[0]
            if 2.0 <= tr < 5.0:
                u = amp_mps2 if 2.5 <= tr < 3.5 else -amp_mps2 if 3.5 <= tr < 4.5 else 0.0
                accel = np.zeros(3)
                accel[axis] = u
                lp = sim.local_position()
                rows.append((tr, u, (lp.vx, lp.vy, lp.vz)[axis]))
        return orig_send(accel, time_boot_ms)

    link.send_accel_ned = send  # type: ignore[method-assign]
    res = runner.run()
    assert res.flown, res.reason  # the steps may leave the envelope (completed_with_breach)
    d = np.array(rows)
    return d[:, 0], d[:, 1], d[:, 2]


def _fit_tau(t: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """(tau, rms residual m/s) of the first-order fit; the velocity sample at t_i is taken before u_i."""
    best = (math.inf, math.nan)
    for tau in np.arange(0.005, 0.4, 0.0025):
        x = np.zeros(len(t))  # integral of the modelled applied acceleration up to each sample
        a = 0.0
        for i in range(1, len(t)):
            h, w = t[i] - t[i - 1], u[i - 1]
            e = math.exp(-h / tau)
            x[i] = x[i - 1] + w * h + (a - w) * tau * (1.0 - e)
            a = w + (a - w) * e
        basis = np.column_stack([np.ones(len(t)), t - t[0]])
        coef, *_ = np.linalg.lstsq(basis, v - x, rcond=None)
        rms = float(np.sqrt(np.mean((basis @ coef + x - v) ** 2)))
        if rms < best[0]:
            best = (rms, float(tau))
    return best[1], best[0]


@pytest.mark.parametrize(("axis", "lo_s", "hi_s"), [(0, 0.10, 0.20), (2, 0.0, 0.04)])
def test_identified_lag_and_the_controllers_model(axis: int, lo_s: float, hi_s: float) -> None:
    t, u, v = _step_response(axis, 1.0)
    tau, rms = _fit_tau(t, u, v)
    assert lo_s <= tau <= hi_s, tau  # measured: 0.147 s horizontal, ~0.01 s vertical
    assert rms < 0.03, rms
    # the default model is no faster than the vehicle (a slower model adds delay margin, see the docstring)
    assert PositionControllerConfig().actuator_tau_s[axis] >= tau
