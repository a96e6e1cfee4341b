"""The pure identification (offboard/identify.py) on synthetic flights with a known response.

The synthetic vehicle is simulated independently of the fit's exact discretisation: a 0.1 ms Euler integration
of a' = (K w(t - d) - a)/tau, v' = a + bias, p' = v, sampled at 50 Hz, with the manoeuvre's steps added to a
PD feedback on the measured (noisy) position and velocity, as in flight."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.identify import (
    AxisFit,
    IdentifyData,
    IdentifyError,
    Manoeuvre,
    estimate_noise,
    fit_axis,
    hover_thrust,
    identify,
    lagged_integral,
)


def synthetic_axis(
    tau_s: float,
    dead_s: float,
    *,
    gain: float = 1.0,
    noise_mps: float = 0.0,
    pos_noise_m: float = 0.0,
    bias_mps2: float = 0.0,
    drag_per_s: float = 0.0,
    amplitude_mps2: float = 1.0,
    axis: int = 0,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, u, p_measured, v_measured) of one axis flying the default manoeuvre from t = 0."""
    man = Manoeuvre(amplitude_mps2=(amplitude_mps2,) * 3)
    rng = np.random.default_rng(seed)
    rate_hz, dt_f = 50.0, 1e-4
    n = int(man.duration_s * rate_hz)
    t = np.arange(n) / rate_hz
    sub = round(1.0 / rate_hz / dt_f)
    delay_n = round(dead_s / dt_f)
    w_hist = np.zeros(n * sub + delay_n + 1)
    p = v = a = 0.0
    us, ps, vs = [], [], []
    for i in range(n):
        pm = p + pos_noise_m * rng.standard_normal()
        vm = v + noise_mps * rng.standard_normal()
        u = float(man.nominal_ned_mps2(t[i])[axis]) - 1.0 * pm - 1.8 * vm
        us.append(u)
        ps.append(pm)
        vs.append(vm)
        w_hist[i * sub + delay_n : (i + 1) * sub + delay_n] = u
        for j in range(i * sub, (i + 1) * sub):
            a += (gain * w_hist[j] - a) * (dt_f / tau_s)
            v += (a + bias_mps2 - drag_per_s * v) * dt_f
            p += v * dt_f
    return t, np.array(us), np.array(ps), np.array(vs)


@pytest.mark.parametrize(("tau_s", "dead_s"), [(0.10, 0.04), (0.15, 0.0), (0.03, 0.02), (0.25, 0.06)])
def test_fit_recovers_known_lag_and_dead_time(tau_s: float, dead_s: float) -> None:
    t, u, _, v = synthetic_axis(tau_s, dead_s)
    lo, hi = Manoeuvre().axis_window_s(0)
    m = (t >= lo) & (t < hi)
    fit = fit_axis(t[m], u[m], v[m])
    assert fit.tau_s == pytest.approx(tau_s, abs=0.006)
    assert fit.dead_time_s == pytest.approx(dead_s, abs=0.006)
    assert fit.gain == pytest.approx(1.0, abs=0.02)
    assert fit.residual_mps < 1e-3
    assert fit.problem() is None
    if dead_s > 0:  # a single lag cannot stand for lag + dead time exactly: it comes out longer than tau
        assert fit.first_order_tau_s > tau_s + 0.5 * dead_s


def test_fit_with_noise_bias_and_gain() -> None:
    t, u, _, v = synthetic_axis(0.1, 0.04, gain=0.8, noise_mps=0.02, bias_mps2=0.3, seed=3)
    lo, hi = Manoeuvre().axis_window_s(0)
    m = (t >= lo) & (t < hi)
    fit = fit_axis(t[m], u[m], v[m])
    assert fit.tau_s + fit.dead_time_s == pytest.approx(0.14, abs=0.02)
    assert fit.gain == pytest.approx(0.8, abs=0.05)
    assert fit.residual_mps == pytest.approx(0.02, rel=0.2)  # the noise, nothing more
    assert fit.problem() is None


def test_fit_with_drag_needs_the_positions() -> None:
    t, u, p, v = synthetic_axis(0.1, 0.04, drag_per_s=0.5)
    lo, hi = Manoeuvre().axis_window_s(0)
    m = (t >= lo) & (t < hi)
    fit = fit_axis(t[m], u[m], v[m], p_m=p[m])
    assert fit.tau_s == pytest.approx(0.1, abs=0.006)
    assert fit.dead_time_s == pytest.approx(0.04, abs=0.006)
    assert fit.drag_per_s == pytest.approx(0.5, abs=0.02)
    assert fit.residual_mps < 1e-3
    without = fit_axis(t[m], u[m], v[m])  # the drag then shows as a model error
    assert without.drag_per_s == 0.0 and without.residual_mps > 3 * fit.residual_mps


def test_lagged_integral_matches_the_closed_form_of_a_step() -> None:
    # u = 0, then 1 from t = 0.2 (applied from 0.2 + d): integral = s - tau (1 - exp(-s/tau)), s = t - 0.2 - d
    t = np.arange(0.0, 1.0, 0.02)
    u = (t >= 0.2).astype(float)
    tau, d = 0.1, 0.03
    x = lagged_integral(t, u, np.array([tau]), d)[:, 0]
    s = np.clip(t - 0.2 - d, 0.0, None)
    np.testing.assert_allclose(x, s - tau * (1.0 - np.exp(-s / tau)), atol=1e-12)


def test_too_small_an_excitation_is_refused() -> None:
    t, u, _, v = synthetic_axis(0.1, 0.04, amplitude_mps2=0.05, noise_mps=0.02)
    lo, hi = Manoeuvre().axis_window_s(0)
    m = (t >= lo) & (t < hi)
    why = fit_axis(t[m], u[m], v[m]).problem()
    assert why is not None and "excitation too small" in why


def test_a_response_that_is_no_lag_is_refused() -> None:
    t, u, _, v = synthetic_axis(0.1, 0.04)
    rng = np.random.default_rng(1)
    v = v + 0.3 * rng.standard_normal(len(v))  # the velocity hardly follows the model
    lo, hi = Manoeuvre().axis_window_s(0)
    m = (t >= lo) & (t < hi)
    why = fit_axis(t[m], u[m], v[m]).problem()
    assert why is not None and "residual too large" in why


@pytest.mark.parametrize(
    ("t", "u", "v", "expect"),
    [
        (np.arange(10.0), np.zeros(10), np.zeros(10), "only 10 samples"),
        (np.zeros(60), np.zeros(60), np.zeros(60), "not increasing"),
        (np.arange(60.0), np.full(60, math.nan), np.zeros(60), "non-finite"),
    ],
)
def test_unfittable_data_is_one_line_error(t: np.ndarray, u: np.ndarray, v: np.ndarray, expect: str) -> None:
    with pytest.raises(IdentifyError, match=expect):
        fit_axis(t, u, v)


def test_identify_all_axes_noise_and_hover_thrust() -> None:
    cols = [synthetic_axis(0.1, 0.04, noise_mps=0.02, pos_noise_m=0.01, axis=i, seed=i) for i in range(3)]
    t = cols[0][0]
    data = IdentifyData(
        t_s=t + 100.0,  # flight time need not start at 0
        setpoint_ned_mps2=np.column_stack([c[1] for c in cols]),
        position_ned_m=np.column_stack([c[2] for c in cols]),
        velocity_ned_mps=np.column_stack([c[3] for c in cols]),
        thrust_t_s=t[::5] + 100.0,
        thrust=np.full(len(t[::5]), 0.55),
        thrust_cos_tilt=np.ones(len(t[::5])),
    )
    ident = identify(data)
    ident.check()
    for fit in ident.axes:
        assert fit.tau_s + fit.dead_time_s == pytest.approx(0.14, abs=0.02)
    # the quiet window's noise, as drawn (white); the velocity's sits on a PD-driven smooth signal
    assert ident.position_noise_m == pytest.approx((0.01, 0.01, 0.01), rel=0.25)
    assert ident.velocity_noise_mps == pytest.approx((0.02, 0.02, 0.02), rel=0.25)
    assert ident.hover_thrust == pytest.approx(0.55, abs=0.01)
    assert ident.rate_hz == pytest.approx(50.0)


def test_check_names_the_axis_that_failed() -> None:
    good = AxisFit("x", 0.1, 0.04, 1.0, 0.0, 0.01, 1.0, 0.2, 0.15, 200)
    bad = AxisFit("z", 0.1, 0.04, 1.0, 0.0, 0.01, 0.01, 0.2, 0.15, 200)
    from offboard.identify import Identification

    ident = Identification((good, good, bad), 0.5, (0.0,) * 3, (0.0,) * 3, 50.0, 14.0)
    with pytest.raises(IdentifyError, match="refusing the identification: axis z: excitation too small"):
        ident.check()


def test_hover_thrust_corrects_for_a_vertical_acceleration() -> None:
    # T cos = 0.5 held, but the vehicle sinks with a_z = +0.5 m/s^2: the true hover thrust is higher
    t = np.linspace(0.0, 4.0, 41)
    th = hover_thrust(np.full(41, 0.5), np.ones(41), t, t, 0.5 * t)
    assert th == pytest.approx(0.5 * 9.80665 / (9.80665 - 0.5), rel=1e-9)


def test_estimate_noise_ignores_a_smooth_signal() -> None:
    t = np.arange(0.0, 2.0, 0.02)
    rng = np.random.default_rng(0)
    x = 0.3 * np.sin(2.0 * t) + 0.005 * rng.standard_normal(len(t))
    assert estimate_noise(t, x) == pytest.approx(0.005, rel=0.25)


def test_manoeuvre_timeline_and_box() -> None:
    man = Manoeuvre(amplitude_mps2=(1.0, 1.0, 1.0))
    assert man.duration_s == pytest.approx(2.0 + 3 * 5.0 + 1.0)
    assert not man.nominal_ned_mps2(1.9).any()
    np.testing.assert_allclose(man.nominal_ned_mps2(2.1), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(man.nominal_ned_mps2(2.0 + 0.9), [-1.0, 0.0, 0.0])
    np.testing.assert_allclose(man.nominal_ned_mps2(2.0 + 5.0 + 0.1), [0.0, 1.0, 0.0])
    np.testing.assert_allclose(man.nominal_ned_mps2(2.0 + 10.0 + 0.1), [0.0, 0.0, 1.0])
    assert not man.nominal_ned_mps2(man.duration_s - 0.5).any()
    assert not man.excitation_ned_mps2(2.1, np.array([0.0, 1.2, 0.0])).any()  # outside the box: none
    assert man.excitation_ned_mps2(2.1, np.zeros(3), np.array([0.9, 0.0, 0.0])).any()
    assert not man.excitation_ned_mps2(2.1, np.zeros(3), np.array([0.0, 0.0, -1.1])).any()  # too fast
    with pytest.raises(IdentifyError, match="box_m"):
        Manoeuvre(box_m=0.0)
