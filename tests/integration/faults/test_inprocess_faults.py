"""Faults on the in-process link (offboard/transport/inprocess.py, docs/faults.md): the same fault model as
sim-bridge's sockets on positions and setpoints, and the simulation's vehicle faults, flown by the real
runner with no sockets. Seeded, so each flight is repeatable."""

from __future__ import annotations

import dataclasses
from typing import Any

from offboard.config import load_plan
from offboard.flight.runner import FlightRunner
from offboard.transport.inprocess import InProcessLink
from sim_bridge.faults import parse_faults
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import FLIGHTS


def _fly(*faults: str, seed: int = 2) -> tuple[Any, Simulation, InProcessLink]:
    base = load_plan(FLIGHTS / "hover.toml")
    plan = dataclasses.replace(
        base, plan=dataclasses.replace(base.plan, takeoff_duration_s=3.0, settle_s=0.5, duration_s=6.0)
    )
    spec = parse_faults(list(faults))
    sim = Simulation(SimConfig(seed=seed, faults=spec))
    link = InProcessLink(sim, position_rate_hz=50.0, faults=spec, fault_seed=seed)
    res = FlightRunner(plan, link, record_raw=False).run()
    return res, sim, link


def test_loss_and_jitter_are_flown_through_and_repeat_with_the_seed() -> None:
    res, sim, link = _fly("loss=0.05", "jitter=15")
    assert res.outcome == "completed", res.reason
    assert not sim.armed
    assert link._down is not None and link._up is not None
    lost_down, lost_up = link._down.counts["lost"], link._up.counts["lost"]
    assert lost_down > 10 and lost_up > 10  # about 5 % of ~700 each way
    again, _, link2 = _fly("loss=0.05", "jitter=15")
    assert (again.samples, again.rms_position_m) == (res.samples, res.rms_position_m)
    assert link2._down is not None and link2._down.counts == link._down.counts


def test_the_setpoints_lost_for_longer_than_com_of_loss_t_end_in_px4s_fallback() -> None:
    res, sim, _ = _fly("outage=6:4@up")
    assert res.outcome == "aborted"
    assert res.reason.startswith("vehicle left OFFBOARD (now POSCTL)"), res.reason
    assert sim.armed and sim.mode == "POSCTL"  # PX4 holds position; nobody fights it


def test_a_reboot_in_process_aborts_and_the_vehicle_is_disarmed() -> None:
    res, sim, _ = _fly("reboot=7")
    assert res.outcome == "aborted" and res.reason.startswith("vehicle rebooted"), res.reason
    assert not sim.armed and sim.mode == "AUTO.LOITER"
