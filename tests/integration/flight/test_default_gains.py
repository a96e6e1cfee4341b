"""The shipped plans fly the controller's defaults, and the defaults fly: in-process flights on a real
sim_bridge Simulation with its estimator's white noise (seeded), across seeds and with added loop delay
(the estimator output delay: everything the loop sees arrives that much later), plus a flight whose
telemetry turns non-finite. The limit-cycle and delay tests fly the white-noise estimate they were written
for (no PX4-like offset, wander or in-air velocity error: ``IDEAL``); the same hover with sim_bridge's
default, PX4-like estimate error is its own test."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from offboard.config import FlightPlan, load_plan
from offboard.flight.machine import Phase
from offboard.flight.runner import FlightRunner
from offboard.flight.setup import controller_config
from offboard.recording.reader import read_log
from offboard.transport.inprocess import InProcessLink
from sim_bridge.estimator import EstimateErrorConfig
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import FLIGHTS

SIM_DELAY_S = SimConfig().estimator_delay_s  # sim_bridge's own estimator delay (10 ms)


IDEAL = EstimateErrorConfig()  # white noise only (the estimate error model switched off)


def _fly(
    plan: FlightPlan,
    seed: int,
    added_delay_s: float = 0.0,
    disturbance: str = "none",
    estimate_error: EstimateErrorConfig | None = IDEAL,
) -> Any:
    extra = {} if estimate_error is None else {"estimate_error": estimate_error}
    sim = Simulation(
        SimConfig(seed=seed, disturbance=disturbance, estimator_delay_s=SIM_DELAY_S + added_delay_s, **extra)
    )
    runner = FlightRunner(
        plan, InProcessLink(sim, position_rate_hz=plan.controller.rate_hz), record_raw=False
    )
    return runner.run()


@pytest.mark.parametrize("path", sorted(FLIGHTS.glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_plans_use_the_controller_defaults(path: Path) -> None:
    raw = tomllib.loads(path.read_text())
    ctl = raw.get("controller", {})
    assert "usde_k_s" not in ctl and "k_p_per_s" not in ctl and "k_v_per_s" not in ctl
    assert not ctl.get("gains"), ctl.get("gains")
    cfg = controller_config(load_plan(path))
    assert cfg.usde_k_s == 0.15 and cfg.actuator_tau_s == (0.25, 0.25, 0.1)


@pytest.mark.parametrize("seed", range(6))
def test_hover_with_default_gains_and_noise_has_no_envelope_violation(seed: int) -> None:
    res = _fly(load_plan(FLIGHTS / "hover.toml"), seed)
    assert res.outcome == "completed", res.reason
    assert res.envelope_violations == 0
    assert max(res.max_position_m) < 0.1, res.max_position_m  # no limit cycle (it was +-0.3 m)
    assert max(res.rms_position_m) < 0.03, res.rms_position_m


@pytest.mark.parametrize("seed", range(3))
def test_hover_with_the_px4_like_estimate_error_stays_inside(seed: int) -> None:
    """sim_bridge's default estimate: a boot offset, a slow wander and, in the air, a velocity error and a
    vertical velocity bias as PX4 SIH's EKF2 shows (sim_bridge/estimator.py). The velocity consistency
    filter (offboard/control/velocity.py) takes out the bias; the in-air velocity error (0.5 s Gauss-Markov)
    remains. Measured: max |e_z| 0.11-0.15 m (0.24-0.30 m without the filter), 0 violations."""
    res = _fly(load_plan(FLIGHTS / "hover.toml"), seed, estimate_error=None)
    assert res.outcome == "completed", res.reason
    assert res.envelope_violations == 0
    assert max(res.max_position_m) < 0.25, res.max_position_m
    assert max(res.rms_position_m) < 0.06, res.rms_position_m


@pytest.mark.parametrize("added_delay_s", [0.06, 0.08])
def test_default_loop_tolerates_added_delay(added_delay_s: float) -> None:
    plan = load_plan(FLIGHTS / "hover.toml")
    for seed in (0, 1, 2):
        res = _fly(plan, seed, added_delay_s)
        assert res.outcome == "completed", res.reason
        assert res.envelope_violations == 0, (seed, res.envelope_violations)
        assert max(res.max_position_m) < 0.1, (seed, res.max_position_m)


def test_figure8_with_the_paper_disturbance_and_added_delay_stays_inside() -> None:
    """The paper's d_v(t) (up to ~3 m/s^2 at up to 4 rad/s) on the figure-8, with 80 ms added delay."""
    res = _fly(load_plan(FLIGHTS / "figure8.toml"), 1, 0.08, disturbance="paper")
    assert res.outcome == "completed", res.reason
    # while tracking; the take-off's own envelope (0.3 m / 0.8 m/s, docs/takeoff.md) is not kept under the
    # full d_v with its vertical part and 80 ms more delay (108 steps; 31 without the delay): counted apart
    assert res.breach["steps_outside"] == 0, res.breach
    assert float(np.linalg.norm(res.rms_position_m)) < 0.3, res.rms_position_m


def test_non_finite_telemetry_is_not_fed_to_the_controller_and_is_logged(tmp_path: Path) -> None:
    plan = load_plan(FLIGHTS / "hover.toml")
    plan = dataclasses.replace(plan, plan=dataclasses.replace(plan.plan, duration_s=3.0))
    sim = Simulation(SimConfig(seed=1))
    link = InProcessLink(sim, position_rate_hz=50.0)
    log = tmp_path / "nan.mcap"
    valid: list[bool] = []  # per control step, from the runner's step hook
    runner = FlightRunner(
        plan, link, log_path=log, record_raw=False, on_step=lambda t, ph, ref, out: valid.append(out.valid)
    )
    orig_wait, orig_send = link.wait_position, link.send_accel_ned
    sent: list[np.ndarray] = []
    poisoned = [0]

    def wait(after_seq: int, timeout_s: float) -> Any:
        tel = orig_wait(after_seq, timeout_s)
        if runner.phase is Phase.TRACK and poisoned[0] < 5:
            poisoned[0] += 1  # five samples in a row: NaN position, then inf velocity
            bad = np.full(3, math.nan) if poisoned[0] < 4 else tel.position_ned_m
            vel = tel.velocity_ned_mps if poisoned[0] < 4 else np.array([math.inf, 0.0, 0.0])
            return dataclasses.replace(tel, position_ned_m=bad, velocity_ned_mps=vel)
        return tel

    def send(accel: np.ndarray, time_boot_ms: int) -> Any:
        sent.append(np.array(accel, dtype=float))
        return orig_send(accel, time_boot_ms)

    link.wait_position = wait  # type: ignore[method-assign]
    link.send_accel_ned = send  # type: ignore[method-assign]
    res = runner.run()
    assert poisoned[0] == 5
    assert res.outcome == "completed", res.reason
    assert all(np.all(np.isfinite(a)) for a in sent)
    # Non-finite telemetry is not a position (issue 12, defect 3): never the controller's input; the last
    # setpoint is re-sent as in a silence, and one event says so (and one when it is valid again).
    assert res.extra["invalid_telemetry"] == 5 and res.extra["invalid_steps"] == 0
    assert valid.count(False) == 0 and len(valid) > 100
    assert res.envelope_violations == 0 and all(math.isfinite(x) for x in res.rms_position_m)
    texts = [m["message"] for m in read_log(log).messages("/events")]
    assert sum("invalid telemetry (non-finite" in t for t in texts) == 1, texts
    assert any("valid telemetry again after 5 invalid position(s)" in t for t in texts), texts
