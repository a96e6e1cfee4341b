"""offboard.Controller keeps the flight runner's schedule: a real in-process flight (FlightRunner, the flight
machine, sim_bridge's Simulation) is logged to MCAP and every call the runner makes on its controller is
written down; the library's Controller, given the logged positions and velocities from the arming step on,
makes the same calls (reset, take-off and plan envelopes, envelope restart) at the same vehicle times and
sends the same setpoints, ground hold included, bit for bit."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from offboard import Controller
from offboard.config import load_plan
from offboard.control import make_position_controller
from offboard.flight.runner import FlightRunner
from offboard.flight.setup import controller_config
from offboard.recording.reader import read_log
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

    def set_envelopes(self, envelopes: Any) -> None:
        self.calls.append(("set_envelopes", tuple(envelopes)))
        self._inner.set_envelopes(envelopes)

    def restart_envelope(self, t_s: float) -> None:
        self.calls.append(("restart_envelope", t_s))
        self._inner.restart_envelope(t_s)

    def set_usde_k(self, k_s: float) -> None:  # (its effect shows in every step's output)
        self._inner.set_usde_k(k_s)

    def step(self, t_s: float, p: np.ndarray, v: np.ndarray, ref: Any) -> Any:
        self.calls.append(("step", t_s))
        return self._inner.step(t_s, p, v, ref)


class Mirror:
    """The library's Controller with its calls on the inner controller written down the same way."""

    def __init__(self, lib: Controller) -> None:
        self.calls: list[tuple[Any, ...]] = []
        inner = lib._controller
        for name in ("reset", "set_envelopes", "restart_envelope", "step"):
            setattr(inner, name, self._wrap(name, getattr(inner, name)))

    def _wrap(self, name: str, fn: Any) -> Any:
        def call(*args: Any) -> Any:
            self.calls.append((name, tuple(args[0])) if name == "set_envelopes" else (name, args[0]))
            return fn(*args)

        return call


@pytest.mark.parametrize("name", ["square", "figure8"])
def test_the_library_controller_replays_the_runners_flight_exactly(name: str, tmp_path: Path) -> None:
    plan = load_plan(FLIGHTS / f"{name}.toml")
    short = dataclasses.replace(plan.plan, takeoff_duration_s=3.0, settle_s=0.5)
    plan = dataclasses.replace(plan, plan=short)
    # the runner filters the velocity outside the controller; the library inside: both see the logged samples
    cfg = controller_config(plan)
    made: list[Recorded] = []

    def factory(c: Any) -> Recorded:
        made.append(Recorded(c))
        return made[-1]

    sim = Simulation(SimConfig(seed=5))
    link = InProcessLink(sim, position_rate_hz=plan.controller.rate_hz)
    log_path = tmp_path / "flight.mcap"
    runner = FlightRunner(plan, link, log_path=log_path, controller_cfg=cfg, controller_factory=factory)
    res = runner.run()
    assert res.outcome in ("completed", "completed_with_breach"), res.reason
    log = read_log(log_path)
    t_arm = next(m["t_s"] for m in log.messages("/flight/phase") if m["phase"] == "takeoff")
    positions = log.messages("/vehicle/local_position")
    sent = {m["t_s"]: m["acceleration_ned_mps2"] for m in log.messages("/setpoint")}
    last_step = max(c[1] for c in made[0].calls if c[0] == "step")

    lib = Controller(plan, cfg)
    assert lib.ground_hold_s > 0  # (the shipped default: the ground hold is part of the replay)
    mirror = Mirror(lib)
    phases = []
    for m in positions:
        if m["t_s"] > last_step:
            break
        p, v = np.array(m["position_ned_m"]), np.array(m["velocity_ned_mps"])
        if m["t_s"] < t_arm:  # streaming before OFFBOARD and arming: the velocity filter learns
            lib.observe(m["t_s"], p, v)
            continue
        out = lib.step(m["t_s"], p, v)
        phases.append(out.phase)
        assert out.accel_sp_ned_mps2.tolist() == sent[m["t_s"]], (m["t_s"], out.phase)
    assert phases[0] == "ground" and {"takeoff", "settle", "track"} <= set(phases)
    assert mirror.calls == made[0].calls  # reset, envelopes, restart, steps: the same, at the same times
    assert [c[0] for c in mirror.calls if c[0] != "step"] == [
        "reset",
        "set_envelopes",
        "set_envelopes",
        "restart_envelope",
    ]
    # the runner landed where the library says done
    assert not lib.done and last_step - lib.track_start_t_s >= lib.track_s - 1.5 / plan.controller.rate_hz
