"""The gain ceiling (offboard/control/gain.py, docs/controller.md "The gain ceiling") and ppc near and outside
its envelope on a vehicle slower than sim_bridge's: 0.15-0.25 s of acceleration lag and 40 ms of dead time,
estimator noise, the paper's d_v(t), a sinusoidal wind and a push that drives the error out of the envelope
(tests/helpers/lagged_plant.py, an offline plant flown at 50 Hz)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from offboard.config import load_plan
from offboard.control import Envelope, PositionControllerConfig, make_position_controller
from offboard.control.chain import axis_ceiling, axis_params_from
from offboard.control.feasibility import PAPER_DISTURBANCE, envelope_feasibility
from offboard.control.gain import (
    DELAY_MARGIN_FACTOR,
    PHASE_MARGIN_DEG,
    AxisLoop,
    gain_ceiling,
    margins,
)
from offboard.flight.setup import controller_config
from offboard.trajectory import Figure8, Hover
from tests.helpers.lagged_plant import LaggedPlant, fly

FLIGHTS = Path(__file__).resolve().parents[3] / "flights"
SHIPPED = controller_config(load_plan(FLIGHTS / "figure8.toml"))
TIGHT = (Envelope(1.0, 1.0, 0.5, 0.05, 1.0),) * 3 + (
    Envelope(1.0, 1.0, 1.0, 0.25, 1.0),
) * 3  # +-5 cm, +-0.25 m/s
FIG8 = Figure8((0.0, 0.0, 0.0), 4.0, 2.0, 16.0, laps=2)
PUSH_END_S = 6.5
DURATION_S = 14.0
SEEDS = range(20)


def _loop(tau: float, dead: float, h: float = 0.02) -> AxisLoop:
    return AxisLoop(tau, dead, h, 0.15, tau, 0.05)


def test_the_ceiling_keeps_the_stated_margins_and_shrinks_with_lag_and_dead_time() -> None:
    prev = math.inf
    for tau, dead in ((0.1, 0.01), (0.15, 0.04), (0.2, 0.04), (0.25, 0.04)):
        loop = _loop(tau, dead)
        c = gain_ceiling(loop, 1.0, 1.8)
        assert c.nominal_ok and c.lam >= 1.0
        assert c.gmax_b < prev  # a slower vehicle leaves less room
        prev = c.gmax_b
        for ga, gb in ((c.gmax_a, c.gmax_b), (1.0, c.gmax_b), (c.gmax_a, 1.8)):
            stable, pm, dm = margins(loop, ga, gb)
            assert stable and pm >= PHASE_MARGIN_DEG - 0.5, (tau, dead, ga, gb, pm)
            assert dm >= DELAY_MARGIN_FACTOR * loop.delay_s * 0.98, (tau, dead, dm)
        # a little past the ceiling the stated margin is gone (the ceiling is the largest such gain)
        stable, pm, dm = margins(loop, 1.3 * c.gmax_a, 1.3 * c.gmax_b)
        assert not stable or pm < PHASE_MARGIN_DEG or dm < DELAY_MARGIN_FACTOR * loop.delay_s
    # far above the ceiling the sampled loop of a lagged vehicle is unstable: what the barrier used to reach
    assert not margins(_loop(0.25, 0.04), 25.0, 25.0)[0]
    # with twice the dead time the nominal gains themselves lack the margin: the barrier may add nothing
    c = gain_ceiling(_loop(0.25, 0.08), 1.0, 1.8)
    assert not c.nominal_ok and c.lam == 1.0 and (c.gmax_a, c.gmax_b) == (1.0, 1.8)


def test_the_ceiling_is_far_above_the_gains_on_a_vehicle_without_lag() -> None:
    c = gain_ceiling(AxisLoop(0.0, 0.0, 0.005, 0.01, 0.0, 0.01), 2.0, 2.0)  # Example 2's loop
    assert c.nominal_ok and c.gmax_b > 50.0


def test_ppc_caps_its_gains_at_the_ceiling_and_wppc_is_unchanged() -> None:
    cfg = dataclasses.replace(
        PositionControllerConfig(), actuator_tau_s=(0.25, 0.25, 0.25), dead_time_s=(0.04,) * 3
    )
    ppc = axis_params_from(cfg, 0, True)
    c = axis_ceiling(cfg, 0)
    assert ppc.gmax_a == c.gmax_a and ppc.gmax_b == c.gmax_b < 25.0
    wppc = axis_params_from(dataclasses.replace(cfg, variant="wppc"), 0, False)
    assert wppc.gmax_a == math.inf and wppc.gmax_b == math.inf
    capped = axis_params_from(dataclasses.replace(cfg, barrier_max_gain_v=1.9), 0, True)
    assert capped.gmax_b == 1.9  # the config's own cap, when lower, wins


def test_the_feasibility_estimate_grows_with_lag_and_disturbance() -> None:
    dist = list(PAPER_DISTURBANCE[0])
    slow = envelope_feasibility(_loop(0.25, 0.04), 1.0, 1.8, dist)
    fast = envelope_feasibility(_loop(0.1, 0.01), 1.0, 1.8, dist)
    assert slow.e_p_m > fast.e_p_m > 0.0 and slow.e_v_mps > fast.e_v_mps
    half = envelope_feasibility(_loop(0.25, 0.04), 1.0, 1.8, [(a / 2, w, p) for a, w, p in dist])
    assert half.e_p_m == pytest.approx(slow.e_p_m / 2)
    # the tight envelope (+-5 cm) is beyond what a 0.25 s vehicle can keep under d_v(t)
    assert slow.e_p_m > 0.05


def _flights(
    tau: float, envelopes: tuple[Envelope, ...], told: bool, ref: object = FIG8, **plant: object
) -> list:
    cfg = dataclasses.replace(SHIPPED, envelopes=envelopes)
    if told:  # the controller knows the vehicle's lag and dead time
        cfg = dataclasses.replace(
            cfg, actuator_tau_s=(tau,) * 3, vehicle_tau_s=(tau,) * 3, dead_time_s=(0.04,) * 3
        )
    kw: dict = {"push_mps2": (6.0, 0.0, 0.0), **plant}
    lp = LaggedPlant(tau_s=(tau,) * 3, dead_s=0.04, push_window_s=(6.0, PUSH_END_S), substeps=5, **kw)
    return [fly(lp, make_position_controller(cfg), ref.sample, DURATION_S, seed) for seed in SEEDS]  # type: ignore[attr-defined]


def _recovered(runs: list, within_s: float) -> None:
    for seed, r in zip(SEEDS, runs, strict=True):
        out = r.outside()
        assert np.any(out[(r.t >= 6.0) & (r.t < PUSH_END_S + 0.5)]), seed  # the push does drive it out
        back = r.t[(r.t >= PUSH_END_S) & ~out]
        assert back.size and back[0] - PUSH_END_S < within_s, seed  # back inside soon after the push
        late = r.t >= PUSH_END_S + within_s + 0.5
        assert np.mean(out[late]) < 0.1, (seed, np.mean(out[late]))  # and stays in (disturbance aside)


def _bounded(runs: list, tilt_rad: float, raw_max: float = 20.0) -> None:
    a_xy_max = 9.80665 * math.tan(tilt_rad) * (1.0 + 1e-9)
    for seed, r in zip(SEEDS, runs, strict=True):
        assert r.finite, seed
        assert np.max(np.abs(r.e_p)) < 1.5, (seed, np.max(np.abs(r.e_p)))  # no divergence
        assert np.max(np.hypot(r.accel_sp[:, 0], r.accel_sp[:, 1])) <= a_xy_max, seed  # within the tilt
        assert np.max(np.abs(r.accel_raw)) < raw_max, (seed, np.max(np.abs(r.accel_raw)))  # not 60-100 m/s^2
        late = r.t >= DURATION_S - 4.0
        assert np.sqrt(np.mean(r.e_p[late] ** 2)) < 0.4, seed


@pytest.mark.parametrize("told", [True, False], ids=["told", "defaults"])
@pytest.mark.parametrize("tau", [0.15, 0.25])
def test_shipped_envelopes_bounded_and_recovered_after_a_push(tau: float, told: bool) -> None:
    runs = _flights(tau, SHIPPED.envelopes, told)
    # not told, the controller computes its ceiling for sim_bridge's faster vehicle: still bounded, but the
    # raw demand peaks higher (up to ~25 m/s^2 over these seeds; 60-83 m/s^2 without any ceiling)
    _bounded(runs, SHIPPED.tilt_max_rad, 20.0 if told else 30.0)
    _recovered(runs, 2.0)


@pytest.mark.parametrize("tau", [0.15, 0.25])
def test_tight_envelopes_bounded_without_divergence(tau: float) -> None:
    """+-5 cm / +-0.25 m/s cannot be kept on this vehicle under d_v(t) (the feasibility estimate says so,
    and offboard check warns); the controller must still stay bounded and never fly away."""
    runs = _flights(tau, TIGHT, told=True)
    _bounded(runs, SHIPPED.tilt_max_rad)


@pytest.mark.parametrize("tau", [0.15, 0.25])
def test_tight_envelopes_recovered_after_a_push_where_they_can_be_kept(tau: float) -> None:
    """Hover in a 1 m/s sinusoidal wind with noise (no d_v): +-5 cm can be kept; after a 3 m/s^2 push for
    0.5 s the error is back inside within 2.5 s, at the ceiling gain, and stays."""
    runs = _flights(tau, TIGHT, True, Hover((0.0, 0.0, 0.0)), paper_scale=0.0, wind_amp_mps=1.0,
                    push_mps2=(3.0, 0.0, 0.0))  # fmt: skip
    _bounded(runs, SHIPPED.tilt_max_rad)
    _recovered(runs, 2.5)
