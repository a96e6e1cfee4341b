"""The actuator model of ppc/wppc (docs/controller.md, eq. (A1)-(A5)) and the non-finite input guard."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.control import VARIANTS, PositionControllerConfig, make_position_controller
from offboard.control.chain import FF_LEAD_MAX, AxisParams, axis_params_from, axis_post, axis_pre, axis_reset
from offboard.control.output import NONFINITE_HOLD_S
from offboard.errors import ConfigError
from offboard.trajectory import Circle, RefSample

DIST = np.array([0.5, -0.4, 0.3])  # constant unknown disturbance, m/s^2


def _fly_lagged(model_tau_s: float, plant_tau_s: float = 0.15, steps: int = 1500) -> tuple[float, float]:
    """Point mass whose applied acceleration follows the setpoint with a first-order lag plant_tau_s (the
    horizontal axes; z at once), tracking a circle at 50 Hz with a constant disturbance. Returns (rms of the
    USDE error over the last 10 s, rms position error over the last 10 s)."""
    tau = (model_tau_s, model_tau_s, 0.0)
    ctl = make_position_controller(PositionControllerConfig(variant="ppc", actuator_tau_s=tau))
    traj = Circle([0, 0, -2], 2.0, 8.0, laps=5, ramp_s=2.0)
    p, v, a, t = np.array([2.0, 0.0, -2.0]), np.zeros(3), np.zeros(3), 0.0
    ctl.reset(t, p, v, traj.sample(t))
    dh_err, e_p = [], []
    lag = np.array([plant_tau_s, plant_tau_s, 0.0])
    for i in range(steps):
        out = ctl.step(t, p, v, traj.sample(t))
        u = out.accel_sp_ned_mps2
        for _ in range(20):  # 1 ms plant steps
            h = 0.001
            a = np.where(lag > 0, u + (a - u) * np.exp(-h / np.maximum(lag, 1e-9)), u)
            v = v + (a + DIST) * h
            p = p + v * h
        t += 0.02
        if i >= steps - 500:
            dh_err.append(out.delta_hat_mps2[:2] - DIST[:2])
            e_p.append(out.e_p_m[:2])
    return float(np.sqrt(np.mean(np.square(dh_err)))), float(np.sqrt(np.mean(np.square(e_p))))


def test_modelled_lag_keeps_the_lag_out_of_the_disturbance_estimate() -> None:
    dh_model, ep_model = _fly_lagged(0.15)
    dh_none, ep_none = _fly_lagged(0.0)
    # without the model, the lag error u_applied - u_cmd lands in delta_hat
    assert dh_model < 0.05, dh_model
    assert dh_none > 3 * dh_model, (dh_none, dh_model)
    # and with the reference led through the model (A5) the lag costs no tracking either (without the model
    # the estimate cancels the lag's effect too, but by a loop through the lag that limit-cycles with
    # noise and link delay: tests/integration/flight/test_default_gains.py)
    assert ep_model < ep_none, (ep_model, ep_none)


def test_feed_forward_lead_is_bounded_at_a_reference_jump() -> None:
    par = axis_params_from(PositionControllerConfig(), 0, True)
    st = axis_reset(0.0, 0.0)
    pre = axis_pre(par, st, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    st, _ = axis_post(par, st, pre, 0.0, 0.0, 0.0, 0.0, 1.0, False)
    pre = axis_pre(par, st, 0.02, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    st, _ = axis_post(par, st, pre, 0.02, 0.0, 0.0, 0.0, 1.0, False)
    assert st.adp == 0.0
    lead = [
        axis_pre(par, st, 0.04, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0, a, 1.0).u_d - a for a in (0.1, 50.0, -50.0)
    ]
    assert lead[0] == pytest.approx(par.tau_act * 0.1 / 0.02, rel=1e-9)  # tau x_bd'' below the bound
    assert lead[1] == pytest.approx(FF_LEAD_MAX) and lead[2] == pytest.approx(-FF_LEAD_MAX)


def test_uf_is_the_exact_filter_of_the_modelled_applied_input() -> None:
    """eq. (A1)-(A3): one axis step against a fine numerical integration of uf' = (a_m - uf)/k with
    a_m' = (w - a_m)/tau, including the tau == k limit."""
    cfg = PositionControllerConfig(actuator_tau_s=(0.2, 0.15, 0.1), usde_k_s=0.15)
    ref = (0.0, 0.0, 0.0, 0.0)
    for axis in range(3):
        par = axis_params_from(cfg, axis, True)
        st = axis_reset(0.0, 0.0)
        # first step: command w = 2 applied from now on
        pre = axis_pre(par, st, 0.0, 0.0, 0.0, 0.0, *ref, 1.0)
        st, _ = axis_post(par, st, pre, 0.0, 0.0, 0.0, 2.0, 1.0, False)
        h = 0.05
        pre = axis_pre(par, st, h, h, 0.0, 0.0, *ref, 1.0)
        n = 200000
        dt = h / n
        am = uf = 0.0
        k, tau = par.k_usde, par.tau_act
        for _ in range(n):  # midpoint rule
            am_mid = 2.0 + (am - 2.0) * math.exp(-dt / 2 / tau)
            uf_mid = uf + dt / 2 * (am - uf) / k
            am = 2.0 + (am - 2.0) * math.exp(-dt / tau)
            uf = uf + dt * (am_mid - uf_mid) / k
        assert pre.am == pytest.approx(am, rel=1e-9)
        assert pre.uf == pytest.approx(uf, rel=1e-6), axis


def test_zero_tau_is_the_printed_usde() -> None:
    """tau = 0: the filter takes the held command as applied (the former behaviour)."""
    par = axis_params_from(PositionControllerConfig(actuator_tau_s=0.0), 0, True)
    assert isinstance(par, AxisParams) and par.tau_act == 0.0
    st = axis_reset(0.0, 0.0)
    pre = axis_pre(par, st, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    st, _ = axis_post(par, st, pre, 0.0, 0.0, 0.0, 1.5, 1.0, False)
    pre = axis_pre(par, st, 0.02, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    phi = math.exp(-0.02 / par.k_usde)
    assert pre.uf == pytest.approx((1.0 - phi) * 1.5, rel=1e-12)


@pytest.mark.parametrize("bad", [-0.1, (0.1, 0.1), (0.1, math.nan, 0.1), "fast"])
def test_actuator_tau_is_validated(bad: object) -> None:
    with pytest.raises(ConfigError, match="actuator_tau_s"):
        PositionControllerConfig(actuator_tau_s=bad)  # type: ignore[arg-type]


# --- non-finite input guard ------------------------------------------------------------------------------

REF = RefSample(np.array([0.0, 0.0, -2.0]), np.array([0.5, 0.0, 0.0]), np.zeros(3))
NAN3 = np.full(3, math.nan)


def _ctl(variant: str):  # type: ignore[no-untyped-def]
    ctl = make_position_controller(PositionControllerConfig(variant=variant))
    ctl.reset(0.0, np.array([0.3, -0.2, -1.8]), np.zeros(3), REF)
    return ctl


# the variants that compute an acceleration (px4 sends the reference; its hold has its own test below)
ACCEL_VARIANTS = tuple(v for v in VARIANTS if v != "px4")


@pytest.mark.parametrize("variant", ACCEL_VARIANTS)
def test_non_finite_input_holds_the_last_setpoint_and_leaves_the_state_alone(variant: str) -> None:
    a, b = _ctl(variant), _ctl(variant)
    p, v = np.array([0.3, -0.2, -1.8]), np.array([0.1, 0.0, 0.0])
    for i in range(1, 6):
        oa = a.step(0.02 * i, p, v, REF)
        b.step(0.02 * i, p, v, REF)
    assert oa.valid and np.all(np.isfinite(oa.accel_sp_ned_mps2)) and np.any(oa.accel_sp_ned_mps2 != 0)
    bad_inputs = [
        (NAN3, v, REF),
        (p, np.array([0.0, math.inf, 0.0]), REF),
        (p, v, RefSample(np.array([0.0, math.nan, -2.0]), REF.v_ned_mps, REF.a_ned_mps2)),
        (p, v, RefSample(REF.p_ned_m, REF.v_ned_mps, np.array([-math.inf, 0.0, 0.0]))),
    ]
    for j, (pp, vv, rr) in enumerate(bad_inputs):
        out = a.step(0.12 + 0.02 * j, pp, vv, rr)
        assert not out.valid
        np.testing.assert_array_equal(out.accel_sp_ned_mps2, oa.accel_sp_ned_mps2)
    # the state did not see the bad samples: the next finite step equals that of a controller that never
    # saw them (same time, same input)
    na = a.step(0.2, p, v, REF)
    nb = b.step(0.2, p, v, REF)
    assert na.valid
    np.testing.assert_allclose(na.accel_sp_ned_mps2, nb.accel_sp_ned_mps2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(na.delta_hat_mps2, nb.delta_hat_mps2, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("variant", ACCEL_VARIANTS)
def test_non_finite_input_gives_hover_before_any_output_and_after_the_hold(variant: str) -> None:
    ctl = _ctl(variant)
    out = ctl.step(0.02, NAN3, NAN3, REF)
    assert not out.valid
    np.testing.assert_array_equal(out.accel_sp_ned_mps2, np.zeros(3))
    p, v = np.array([0.3, -0.2, -1.8]), np.zeros(3)
    good = ctl.step(0.04, p, v, REF)
    assert good.valid and np.any(good.accel_sp_ned_mps2 != 0)
    held = ctl.step(0.04 + NONFINITE_HOLD_S / 2, p, NAN3, REF)
    np.testing.assert_array_equal(held.accel_sp_ned_mps2, good.accel_sp_ned_mps2)
    late = ctl.step(0.04 + 2 * NONFINITE_HOLD_S, p, NAN3, REF)
    assert not late.valid
    np.testing.assert_array_equal(late.accel_sp_ned_mps2, np.zeros(3))
    nan_t = ctl.step(math.nan, p, v, REF)
    assert not nan_t.valid and np.all(np.isfinite(nan_t.accel_sp_ned_mps2))


@pytest.mark.parametrize("variant", ACCEL_VARIANTS)
def test_reset_forgets_the_held_setpoint(variant: str) -> None:
    # A NaN sample just after reset must give hover, never the previous flight's last command.
    ctl = _ctl(variant)
    p, v = np.array([3.0, -2.0, -0.5]), np.array([1.0, 0.0, 0.0])
    last = ctl.step(0.02, p, v, REF)
    assert np.any(last.accel_sp_ned_mps2 != 0)
    ctl.reset(10.0, REF.p_ned_m, REF.v_ned_mps, REF)
    out = ctl.step(10.02, NAN3, NAN3, REF)
    assert not out.valid
    np.testing.assert_array_equal(out.accel_sp_ned_mps2, np.zeros(3))


def test_px4_variant_holds_its_last_position_setpoint_on_non_finite_input() -> None:
    """px4 sends the reference as PX4's position setpoint: a bad sample holds the last one (PX4 then holds
    that position), before any output it is acceleration-only hover, and a reset forgets it."""
    ctl = _ctl("px4")
    first = ctl.step(0.02, NAN3, NAN3, REF)
    assert not first.valid and first.pos_sp_ned_m is None
    np.testing.assert_array_equal(first.accel_sp_ned_mps2, np.zeros(3))
    p, v = np.array([0.3, -0.2, -1.8]), np.zeros(3)
    good = ctl.step(0.04, p, v, REF)
    assert good.valid and good.pos_sp_ned_m is not None and good.vel_sp_ned_mps is not None
    np.testing.assert_array_equal(good.pos_sp_ned_m, REF.p_ned_m)
    np.testing.assert_array_equal(good.vel_sp_ned_mps, REF.v_ned_mps)
    np.testing.assert_array_equal(good.e_p_m, p - REF.p_ned_m)
    bad_ref = RefSample(np.array([0.0, math.nan, -2.0]), REF.v_ned_mps, REF.a_ned_mps2)
    held = ctl.step(0.06, p, v, bad_ref)
    assert not held.valid
    np.testing.assert_array_equal(held.pos_sp_ned_m, good.pos_sp_ned_m)
    ctl.reset(10.0, REF.p_ned_m, REF.v_ned_mps, REF)
    after = ctl.step(10.02, NAN3, NAN3, REF)
    assert not after.valid and after.pos_sp_ned_m is None


@pytest.mark.parametrize("name", ["virtual_margin", "funnel_inf", "nominal_dt_s", "max_decay_per_sample"])
def test_gains_that_would_divide_by_zero_are_refused(name: str) -> None:
    with pytest.raises(ConfigError, match=name):
        PositionControllerConfig(**{name: 0.0})
