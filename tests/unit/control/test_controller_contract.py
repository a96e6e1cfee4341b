"""Contract 2 (docs/architecture.md): every variant flies a point-mass at irregular dt, survives dt <= 0,
and obeys PX4's limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.control import VARIANTS, PositionControllerConfig, make_position_controller
from offboard.control.limits import AccelLimits, limit_accel
from offboard.errors import ConfigError
from offboard.trajectory import Circle, Hover


def _fly(variant: str, steps: int = 1500, seed: int = 1) -> tuple[float, list]:
    """Point mass p'' = a_sp + wind, controller at ~50 Hz with jitter; returns (late max error, outputs).

    The point mass applies the setpoint at once, so the controller is told so (actuator_tau_s = 0); the
    lagged plant has its own tests (test_actuator_model.py)."""
    ctl = make_position_controller(PositionControllerConfig(variant=variant, actuator_tau_s=(0.0, 0.0, 0.0)))
    traj = Circle([0, 0, -2], 2.0, 10.0, laps=3, ramp_s=3.0)
    rng = np.random.default_rng(seed)
    p, v, t = np.array([2.0, 0.0, -2.0]), np.zeros(3), 0.0
    ctl.reset(t, p, v, traj.sample(t))
    outs, errs = [], []
    for i in range(steps):
        dt = 0.02 + rng.uniform(-0.008, 0.008)
        out = ctl.step(t, p, v, traj.sample(t))
        if i % 97 == 5:  # duplicate timestamp: must not blow up
            out = ctl.step(t, p, v, traj.sample(t))
        outs.append(out)
        a = out.accel_sp_ned_mps2 + np.array([0.4, -0.3, 0.6])  # unknown constant disturbance
        for _ in range(4):
            h = dt / 4
            v = v + a * h
            p = p + v * h
        t += dt
        errs.append(float(np.linalg.norm(out.e_p_m)))
    return max(errs[-500:]), outs


@pytest.mark.parametrize("variant", ["ppc", "wppc", "pid"])
def test_variants_track_a_circle_with_disturbance_at_jittery_50hz(variant: str) -> None:
    late, outs = _fly(variant)
    assert late < 0.3, f"{variant} late error {late}"
    assert all(np.all(np.isfinite(o.accel_sp_ned_mps2)) for o in outs)
    if variant != "pid":
        # the USDE finds the constant disturbance (with the sign of the plant: delta = a - u)
        np.testing.assert_allclose(outs[-1].delta_hat_mps2, [0.4, -0.3, 0.6], atol=0.1)
        assert outs[-1].weights.shape == (9,)


def test_ppc_stays_inside_its_default_envelope_in_flight_conditions() -> None:
    _, outs = _fly("ppc")
    assert min(o.margin for o in outs) > 0.0
    assert all(o.inside for o in outs)


def test_paper_variant_is_literal_and_runs() -> None:
    _, outs = _fly("paper", steps=300)
    o = outs[-1]
    assert o.weights.shape == (15,) and math.isfinite(o.lambda_min_N)
    assert all(np.all(np.isfinite(x.accel_sp_ned_mps2)) for x in outs)


@pytest.mark.parametrize("variant", VARIANTS)
def test_output_shapes(variant: str) -> None:
    ctl = make_position_controller(PositionControllerConfig(variant=variant))
    ref = Hover([0, 0, -1]).sample(0.0)
    ctl.reset(0.0, np.zeros(3), np.zeros(3), ref)
    out = ctl.step(0.02, np.zeros(3), np.zeros(3), ref)
    for name in (
        "accel_sp_ned_mps2",
        "accel_raw_ned_mps2",
        "u_d_mps2",
        "u_star_mps2",
        "e_p_m",
        "e_v_mps",
        "delta_hat_mps2",
    ):
        assert getattr(out, name).shape == (3,), name
    assert out.lower.shape == (6,) and out.upper.shape == (6,)
    assert np.all(out.lower < 0) and np.all(out.upper > 0)
    assert out.variant if hasattr(out, "variant") else ctl.variant == variant


def test_limits_tilt_and_thrust_like_px4() -> None:
    lim = AccelLimits()
    ax, ay, az, sat = limit_accel(30.0, 0.0, 0.0, lim)
    assert sat and math.degrees(math.atan2(math.hypot(ax, ay), 9.80665)) == pytest.approx(45.0)
    # climb: thrust 1.0 at hover 0.5 -> at most one g upward (NED: -g)
    _, _, az, sat = limit_accel(0.0, 0.0, -30.0, lim)
    assert sat and az == pytest.approx(-9.80665, rel=1e-6)
    # sink: thrust >= 0.12 -> at most (1 - 0.24) g downward
    _, _, az, sat = limit_accel(0.0, 0.0, 30.0, lim)
    assert sat and az == pytest.approx(9.80665 * (1 - 0.12 / 0.5))
    assert limit_accel(1.0, -0.5, 0.3, lim) == (1.0, -0.5, 0.3, False)


def test_bad_config_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="variant must be one of ppc, paper, wppc, pid"):
        make_position_controller(PositionControllerConfig(variant="lqr"))  # the registry names the variants
    with pytest.raises(ConfigError, match="variant"):
        PositionControllerConfig(variant="")
    with pytest.raises(ConfigError, match="k_p"):
        PositionControllerConfig(k_p=(1.0, -1.0, 1.0))


@pytest.mark.parametrize("variant", ["ppc", "wppc"])
def test_defaults_tolerate_attitude_loop_lag(variant: str) -> None:
    """Acceleration realised through a 0.2 s first-order lag and one sample of delay (a PX4 attitude loop
    stand-in), 50 Hz with jitter and measurement noise: no saturation, inside the default envelope."""
    ctl = make_position_controller(PositionControllerConfig(variant=variant))
    traj = Circle([0, 0, -3], 3.0, 12.0, laps=1.5, ramp_s=3.0)
    rng = np.random.default_rng(4)
    p, v, a = np.array([3.0, 0.0, -3.0]), np.zeros(3), np.zeros(3)
    ctl.reset(0.0, p, v, traj.sample(0.0))
    t, h, tau = 0.0, 0.005, 0.2
    prev_cmd, cmd = np.zeros(3), np.zeros(3)
    next_step, outs = 0.0, []
    while t < traj.duration_s:
        if t >= next_step:
            out = ctl.step(t, p + rng.normal(0, 0.01, 3), v + rng.normal(0, 0.02, 3), traj.sample(t))
            outs.append(out)
            prev_cmd, cmd = cmd, out.accel_sp_ned_mps2
            next_step += 0.02 + rng.uniform(-0.004, 0.004)
        a = a + (1.0 - math.exp(-h / tau)) * (prev_cmd - a)
        v = v + h * (a + np.array([0.5, -0.3, 0.2]) + 0.4 * math.sin(2 * t))
        p = p + h * v
        t += h
    assert not any(o.saturated for o in outs)
    assert min(o.margin for o in outs) > 0.0
    assert max(float(np.linalg.norm(o.e_p_m)) for o in outs[200:]) < 0.3


def test_the_registry_builds_each_variant_it_names() -> None:
    """controller.VARIANTS is the one registry (name -> factory) that plans and the factory read."""
    from offboard import config

    assert list(VARIANTS) == ["ppc", "paper", "wppc", "pid", "px4"]
    assert config.VARIANTS is VARIANTS  # the plan loader validates against the same registry
    for name, factory in VARIANTS.items():
        ctl = make_position_controller(PositionControllerConfig(variant=name))
        assert type(ctl) is factory and ctl.variant == name
    with pytest.raises(TypeError):
        VARIANTS["lqr"] = VARIANTS["ppc"]  # type: ignore[index]  # read-only: register in controller.py
