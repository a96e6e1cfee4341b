"""offboard.Controller keeps the flight runner's schedule: a real in-process flight (FlightRunner, the flight
machine, sim_bridge's Simulation) records every call the runner makes on its controller; the library's
Controller, given the same positions and velocities at the same vehicle times, makes the same calls
(reset, envelope restart) and returns the same setpoints, bit for bit."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from offboard import Controller
from offboard.config import load_plan
from offboard.control import make_position_controller
from offboard.flight.runner import FlightRunner
from offboard.flight.setup import controller_config
from offboard.transport.inprocess import InProcessLink
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import FLIGHTS


class Recorded:
    """The runner's controller, with every call it receives written down."""

    def __init__(self, cfg: Any) -> None:
        self._inner = make_position_controller(cfg)
        self.variant = self._inner.variant
        self.calls: list[tuple[Any, ...]] = []

    def reset(self, t_s: float, p: np.ndarray, v: np.ndarray, ref: Any) -> None:
        self.calls.append(("reset", t_s))
        self._inner.reset(t_s, p, v, ref)

    def restart_envelope(self, t_s: float) -> None:
        self.calls.append(("restart_envelope", t_s))
        self._inner.restart_envelope(t_s)

    def step(self, t_s: float, p: np.ndarray, v: np.ndarray, ref: Any) -> Any:
        out = self._inner.step(t_s, p, v, ref)
        self.calls.append(("step", t_s, p.copy(), v.copy(), ref.p_ned_m.copy(), out.accel_sp_ned_mps2.copy()))
        return out


@pytest.mark.parametrize("name", ["square", "figure8"])
def test_the_library_controller_replays_the_runners_flight_exactly(name: str) -> None:
    plan = load_plan(FLIGHTS / f"{name}.toml")
    plan = dataclasses.replace(
        plan, plan=dataclasses.replace(plan.plan, takeoff_duration_s=3.0, settle_s=0.5)
    )
    # the runner filters the velocity outside the controller: off here, so the recorded v is what both see
    cfg = dataclasses.replace(controller_config(plan), velocity_consistency_tau_s=0.0)
    made: list[Recorded] = []

    def factory(c: Any) -> Recorded:
        made.append(Recorded(c))
        return made[-1]

    sim = Simulation(SimConfig(seed=5))
    link = InProcessLink(sim, position_rate_hz=plan.controller.rate_hz)
    res = FlightRunner(plan, link, controller_cfg=cfg, controller_factory=factory, record_raw=False).run()
    assert res.outcome in ("completed", "completed_with_breach"), res.reason
    calls = made[0].calls
    steps = [c for c in calls if c[0] == "step"]
    assert len(steps) > 500

    lib = Controller(plan, cfg)
    mine: list[tuple[Any, ...]] = []
    for _, t_s, p, v, ref_p, accel in steps:
        out = lib.step(t_s, p, v)
        mine.append(("step", t_s, ref_p, accel, out))
    # the same reset and envelope restart, at the same vehicle times
    assert [c[:2] for c in calls if c[0] != "step"] == [
        ("reset", steps[0][1]),
        ("restart_envelope", next(o[1] for o in mine if o[4].phase == "track")),
    ]
    for _, t_s, ref_p, accel, out in mine:
        assert np.array_equal(out.reference.p_ned_m, ref_p), t_s
        assert np.array_equal(out.accel_sp_ned_mps2, accel), t_s
    # the runner stopped stepping where the library says done (it lands then)
    assert not mine[-1][4].done
    assert mine[-1][4].t_s - lib.track_start_t_s >= lib.track_s - 1.5 / plan.controller.rate_hz
