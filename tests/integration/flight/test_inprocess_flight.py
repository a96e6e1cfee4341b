"""Fast flights on the in-process link: the same machine, controller and recorder as over MAVLink, on a
real sim_bridge Simulation stepped directly (no sockets)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from offboard.config import FlightPlan, load_plan
from offboard.flight.runner import FlightRunner
from offboard.flight.setup import controller_config
from offboard.recording.reader import read_log
from offboard.transport.inprocess import InProcessLink
from offboard.transport.link import MAV_LANDED_STATE_ON_GROUND
from sim_bridge.params import HomeConfig
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import FLIGHTS

CONTRACT_TOPICS = [
    "/vehicle/local_position",
    "/vehicle/attitude",
    "/vehicle/status",
    "/reference",
    "/setpoint",
    "/control/error",
    "/control/envelope",
    "/control/usde",
    "/control/critic",
    "/loop/timing",
    "/flight/phase",
    "/mavlink/in",
    "/mavlink/out",
    "/events",
    "/pose",
    "/tf",
]


def _short(plan: FlightPlan, duration_s: float | None = None) -> FlightPlan:
    p = dataclasses.replace(
        plan.plan,
        takeoff_duration_s=3.0,
        settle_s=0.5,
        duration_s=duration_s if duration_s is not None else plan.plan.duration_s,
    )
    return dataclasses.replace(plan, plan=p)


def _fly(plan: FlightPlan, sim: Simulation, log: Path | None = None) -> tuple[FlightRunner, object]:
    link = InProcessLink(sim, position_rate_hz=plan.controller.rate_hz)
    runner = FlightRunner(plan, link, log_path=log, record_raw=False)
    return runner, runner.run()


@pytest.mark.parametrize("name", ["hover", "figure8", "square"])
def test_inprocess_flight_lands_disarmed_inside_the_envelope(name: str) -> None:
    plan = load_plan(FLIGHTS / f"{name}.toml")
    plan = _short(plan, 4.0 if name == "hover" else None)
    sim = Simulation(SimConfig(seed=3))
    _runner, res = _fly(plan, sim)
    assert res.outcome == "completed", res.reason
    assert res.reason == "landed and disarmed"
    assert not sim.armed and sim.landed_state == MAV_LANDED_STATE_ON_GROUND
    assert res.envelope_violations == 0
    assert res.samples > 0.9 * 50 * (4.0 if name == "hover" else res.duration_s - 15.0) * 0.5
    assert max(res.max_position_m) < 0.3
    assert res.extra["missed_steps"] == 0


def test_references_are_relative_to_the_start_position_and_log_has_every_topic(tmp_path: Path) -> None:
    plan = _short(load_plan(FLIGHTS / "hover.toml"), 3.0)
    start = (3.0, -2.0, 0.0)
    sim = Simulation(SimConfig(seed=1, home=HomeConfig(start_ned_m=start)))
    log = tmp_path / "hover.mcap"
    _runner, res = _fly(plan, sim, log)
    assert res.outcome == "completed", res.reason
    assert res.log == str(log)
    fl = read_log(log)
    assert fl.finished
    counts = {t: fl.count(t) for t in CONTRACT_TOPICS}
    missing = [t for t, n in counts.items() if n == 0 and not t.startswith("/mavlink")]
    assert not missing, f"topics never written: {missing}"
    assert fl.metadata["summary"]["outcome"] == "completed"
    assert fl.metadata["run"]["variant"] == "ppc"
    assert fl.metadata["config"]["trajectory.kind"] == "hover"
    refs = fl.messages("/reference")
    p0 = np.array(refs[0]["position_ned_m"])
    assert np.allclose(p0[:2], start[:2], atol=0.1)  # the reference starts where the vehicle stood
    hover = np.array(refs[-1]["position_ned_m"])
    assert np.allclose(hover, [start[0], start[1], p0[2] - plan.plan.takeoff_height_m], atol=0.1)
    # exactly what went out: acceleration only, LOCAL_NED
    sps = fl.messages("/setpoint")
    assert {m["type_mask"] for m in sps} == {3135} and {m["frame"] for m in sps} == {1}
    phases = [m["phase"] for m in fl.messages("/flight/phase")]
    assert phases == [
        "connect",
        "wait_position",
        "prestream",
        "offboard",
        "arm",
        "takeoff",
        "track",
        "land",
        "wait_disarm",
        "done",
    ]


def test_one_setpoint_per_position_step_while_streaming(tmp_path: Path) -> None:
    plan = _short(load_plan(FLIGHTS / "hover.toml"), 2.0)
    sim = Simulation(SimConfig(seed=2))
    link = InProcessLink(sim, position_rate_hz=50.0)
    log = tmp_path / "hover.mcap"
    runner = FlightRunner(plan, link, log_path=log, record_raw=False)
    res = runner.run()
    assert res.outcome == "completed", res.reason
    fl = read_log(log)
    controlled = fl.count("/control/error")  # one per controlled step
    assert controlled > 0 and fl.count("/setpoint") == link.setpoints_sent
    # prestream (1 s) + offboard + arm steps stream zeros, the take-off's ground hold its hold setpoint;
    # every controlled step sent exactly one setpoint
    hold = 50 * plan.takeoff.ground_hold_s
    assert controlled + hold <= link.setpoints_sent <= controlled + hold + 50 * 1.5 + 10


def test_the_runner_flies_the_controller_config_it_is_given(tmp_path: Path) -> None:
    """fly and demo build the plan's controller config once, before anything starts, and hand it over."""
    plan = _short(load_plan(FLIGHTS / "hover.toml"), 2.0)
    cfg = dataclasses.replace(controller_config(plan), variant="pid")  # the plan's own is ppc
    link = InProcessLink(Simulation(SimConfig(seed=1)), position_rate_hz=50.0)
    log = tmp_path / "pid.mcap"
    res = FlightRunner(plan, link, log_path=log, record_raw=False, controller_cfg=cfg).run()
    assert res.outcome == "completed", res.reason
    critic = read_log(log).messages("/control/critic")
    assert critic and all(m["weights"] == [] for m in critic)  # pid has no critic weights; ppc has


def test_refused_arming_aborts_with_the_vehicles_reason() -> None:
    plan = _short(load_plan(FLIGHTS / "hover.toml"), 2.0)
    sim = Simulation(SimConfig(seed=1))
    # Flight termination (MAV_CMD_DO_FLIGHTTERMINATION) before the flight: PX4 then refuses to arm, with
    # its one health text (ending in a tab, as PX4's event texts do; the link strips it).
    sim.command_long(185, [1.0] + [math.nan] * 6, 255, 190)
    _runner, res = _fly(plan, sim)
    assert res.outcome == "aborted"
    assert (
        res.reason
        == "arm refused: TEMPORARILY_REJECTED (Arming denied: Resolve system health failures first)"
    ), res.reason
    assert not sim.armed


def test_interrupt_in_flight_lands_and_disarms() -> None:
    plan = _short(load_plan(FLIGHTS / "hover.toml"), 30.0)
    sim = Simulation(SimConfig(seed=1))
    link = InProcessLink(sim, position_rate_hz=50.0)
    runner = FlightRunner(plan, link, record_raw=False)
    orig = link.wait_position

    def wait(after_seq: int, timeout_s: float) -> object:
        tel = orig(after_seq, timeout_s)
        if sim.time_s > 8.0 and runner.interrupts == 0:
            runner.interrupt()  # what the SIGINT handler does
        return tel

    link.wait_position = wait  # type: ignore[method-assign]
    res = runner.run()
    assert res.outcome == "aborted" and res.reason == "interrupted: landed and disarmed"
    assert not sim.armed and sim.landed_state == MAV_LANDED_STATE_ON_GROUND
    assert sim.time_s < 30.0  # it did not fly the rest of the plan


def test_px4_variant_sends_the_reference_to_px4s_position_controller(tmp_path: Path) -> None:
    """The ``px4`` variant: while tracking, every setpoint is the reference as position + velocity +
    acceleration (type_mask 3072), and the vehicle's own position controller (sim_bridge's stand-in of
    PX4's) keeps the error small; before OFFBOARD and on the ground the stream stays acceleration-only."""
    plan = load_plan(FLIGHTS / "figure8.toml")
    plan = _short(dataclasses.replace(plan, controller=dataclasses.replace(plan.controller, variant="px4")))
    sim = Simulation(SimConfig(seed=2))
    log = tmp_path / "px4.mcap"
    _runner, res = _fly(plan, sim, log)
    assert res.outcome == "completed", res.reason
    assert max(res.max_position_m) < 0.5
    data = read_log(log)
    sps = data.messages("/setpoint")
    masks = {m["type_mask"] for m in sps}
    assert masks == {3135, 3072}
    refs = {round(m["t_s"], 6): m for m in data.messages("/reference")}
    tracked = [m for m in sps if m["type_mask"] == 3072 and round(m["t_s"], 6) in refs]
    assert len(tracked) > 100
    for m in tracked[::25]:
        r = refs[round(m["t_s"], 6)]
        assert m["position_ned_m"] == pytest.approx(r["position_ned_m"], abs=1e-9)
        assert m["velocity_ned_mps"] == pytest.approx(r["velocity_ned_mps"], abs=1e-9)
        assert m["acceleration_ned_mps2"] == pytest.approx(r["acceleration_ned_mps2"], abs=1e-9)
    # the critic and estimator are PX4's business here: nothing learnt, nothing estimated
    assert all(not m["weights"] for m in data.messages("/control/critic"))
