"""The sihsim_quadx airframe's estimate error (sim_bridge/estimator.py SIH_EKF2_ESTIMATE_ERROR): EKF2 on
PX4 SIH in every axis, as measured against SIH's ground truth (docs/benchmarks.md "Real PX4")."""

from __future__ import annotations

import dataclasses
import math
import statistics

import pytest

from sim_bridge.estimator import (
    PX4_SIH_ESTIMATE_ERROR,
    SIH_EKF2_ESTIMATE_ERROR,
    EstimateError,
    EstimateErrorConfig,
    estimate_error_for,
    white_noise_for,
)
from sim_bridge.simulation import SimConfig, Simulation

DT_S = 0.004  # sim_bridge's estimator rate, 250 Hz


def _series(cfg: EstimateErrorConfig, seed: int, seconds: float, dt_s: float = DT_S) -> list[tuple]:
    err = EstimateError(cfg, seed)
    out = []
    for k in range(round(seconds / dt_s)):
        err.step(k * dt_s, True)
        out.append((*err.position_m, *err.velocity_mps))
    return out


def test_only_the_sih_airframe_gets_the_horizontal_errors() -> None:
    assert estimate_error_for("sihsim_quadx") is SIH_EKF2_ESTIMATE_ERROR
    assert estimate_error_for("quad_x_2kg") is PX4_SIH_ESTIMATE_ERROR
    assert PX4_SIH_ESTIMATE_ERROR.position_sigma_m[:2] == (0.0, 0.0)
    assert PX4_SIH_ESTIMATE_ERROR.air_velocity_sigma_mps[:2] == (0.0, 0.0)


def test_the_horizontal_errors_have_their_stationary_sigma_smoothed_or_not() -> None:
    """The low-pass keeps each position wander's stationary sigma (the driving process is scaled up);
    long series of 3 seeds (stepped at 50 Hz: the statistics do not depend on the step): the sample std
    within 25 %."""
    cfg = SIH_EKF2_ESTIMATE_ERROR
    rough = dataclasses.replace(cfg, position_smooth_s=(0.0, 0.0, 0.0))
    for c in (cfg, rough):
        for axis in (0, 1):
            stds = [statistics.pstdev(r[axis] for r in _series(c, seed, 250.0, 0.02)) for seed in range(3)]
            assert statistics.mean(stds) == pytest.approx(c.position_sigma_m[axis], rel=0.25)
        vy = [statistics.pstdev(r[4] for r in _series(c, seed, 250.0, 0.02)) for seed in range(3)]
        assert statistics.mean(vy) == pytest.approx(c.air_velocity_sigma_mps[1], rel=0.25)


def test_smoothing_takes_the_roughness_out_of_the_position_error() -> None:
    """PX4 SIH's position error changes at 0.08-0.12 m/s rms over 0.2 s; a raw Gauss-Markov path of the
    same sigma sampled at 250 Hz jumps about sigma sqrt(2 dt / tau) per sample (over 0.6 m/s in y)."""
    cfg = SIH_EKF2_ESTIMATE_ERROR
    rough = dataclasses.replace(cfg, position_smooth_s=(0.0, 0.0, 0.0))
    n = round(0.2 / DT_S)

    def rate_rms(c: EstimateErrorConfig) -> float:
        y = [r[1] for r in _series(c, 4, 60.0)]
        d = [(y[i + n] - y[i]) / 0.2 for i in range(0, len(y) - n, n)]
        return statistics.fmean(v * v for v in d) ** 0.5

    smooth_rate, rough_rate = rate_rms(cfg), rate_rms(rough)
    assert smooth_rate < 0.15 < rough_rate


def test_the_height_shifts_in_the_air_and_back_on_the_ground() -> None:
    """air_z_shift_m fades in after take-off and out after touchdown (air_tau_s); no velocity error on
    the ground (zero-velocity fusion)."""
    cfg = dataclasses.replace(SIH_EKF2_ESTIMATE_ERROR, position_sigma_m=(0.0, 0.0, 0.0))
    err = EstimateError(cfg, 1)
    t = 0.0
    for _ in range(500):
        err.step(t, in_air=False)
        t += DT_S
    assert err.position_m[2] == pytest.approx(err.z_offset_m)
    assert err.velocity_mps == (0.0, 0.0, 0.0)
    for _ in range(round(10 * cfg.air_tau_s / DT_S)):
        err.step(t, in_air=True)
        t += DT_S
    assert err.position_m[2] - err.z_offset_m == pytest.approx(cfg.air_z_shift_m, abs=0.01)
    for _ in range(round(10 * cfg.air_tau_s / DT_S)):
        err.step(t, in_air=False)
        t += DT_S
    assert err.position_m[2] - err.z_offset_m == pytest.approx(0.0, abs=0.01)
    assert max(abs(v) for v in err.velocity_mps) < 0.01


def test_bad_settings_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match="position_smooth_s"):
        EstimateErrorConfig(position_smooth_s=(1.0, -1.0, 0.0))
    with pytest.raises(ValueError, match="position_tau_s"):
        EstimateErrorConfig(position_tau_s=(1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="air_z_shift_m"):
        EstimateErrorConfig(air_z_shift_m=float("nan"))


def _angles_deg(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """The rotation vector of a small rotation, in degrees (NED axes)."""
    w, x, y, z = q
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return 0.0, 0.0, 0.0
    k = math.degrees(2.0 * math.atan2(s, w)) / s
    return x * k, y * k, z * k


def test_the_attitude_error_has_its_sigma_and_its_own_random_stream() -> None:
    """EKF2 on SIH: tilt 1.5 deg and yaw 5 deg rms, decorrelating in about 2 s (stationary std within
    25 % over 3 seeds); the position and velocity errors draw the same numbers with it or without it."""
    cfg = SIH_EKF2_ESTIMATE_ERROR
    for axis in range(3):
        stds = []
        for seed in range(3):
            err = EstimateError(cfg, seed)
            a = []
            for k in range(round(250.0 / 0.02)):
                err.step(k * 0.02, True)
                a.append(_angles_deg(err.attitude_q)[axis])
            stds.append(statistics.pstdev(a))
        sigma_deg = math.degrees(cfg.air_attitude_sigma_rad[axis])
        assert statistics.mean(stds) == pytest.approx(sigma_deg, rel=0.25)
    without = dataclasses.replace(cfg, air_attitude_sigma_rad=(0.0, 0.0, 0.0))
    assert _series(cfg, 5, 20.0) == _series(without, 5, 20.0)
    err = EstimateError(without, 5)
    err.step(0.0, True)
    err.step(1.0, True)
    assert err.attitude_q == (1.0, 0.0, 0.0, 0.0)


def test_the_autopilot_flies_its_attitude_estimate_and_streams_it() -> None:
    """A constant tilt error of the estimate (3 deg about north, -2 about east, held by a long tau): PX4
    levels its estimate, so the true thrust is tilted and the vehicle would drift; holding a position, the
    velocity integrator takes the error out: in the end the true attitude is level, the streamed one
    (ATTITUDE, the estimate) shows the error, and the position holds."""
    att = EstimateErrorConfig(air_attitude_sigma_rad=(1.0, 1.0, 0.0), air_attitude_tau_s=1e9, air_tau_s=0.3)
    sim = Simulation(dataclasses.replace(SimConfig.ideal(), estimate_error=att))
    err = sim._err
    assert err is not None
    err._b[6], err._b[7] = math.radians(3.0), math.radians(-2.0)  # the drawn error, replaced by a known one
    hold = (0.0, 0.0, -3.0)

    def pos(s: Simulation) -> None:
        s.set_position_target_local_ned(1, 3576, hold, (math.nan,) * 3, (math.nan,) * 3, math.nan, math.nan)

    pos(sim)
    assert sim.command_long(176, [1, 6, 0, math.nan, math.nan, math.nan, math.nan], 245, 190).result == 0
    assert sim.command_long(400, [1] + [math.nan] * 6, 245, 190).result == 0
    worst_m = 0.0
    for k in range(round(40.0 / 0.02)):
        pos(sim)
        sim.step(0.02)
        if k * 0.02 > 8.0:
            worst_m = max(worst_m, math.dist(sim.truth.p_ned_m, hold))
    true_tilt = _angles_deg(sim.truth.q_ned_frd)
    est_tilt = _angles_deg(sim.attitude()[1])
    assert abs(true_tilt[0]) < 0.3 and abs(true_tilt[1]) < 0.3
    assert est_tilt[0] == pytest.approx(3.0, abs=0.3) and est_tilt[1] == pytest.approx(-2.0, abs=0.3)
    assert 0.05 < worst_m < 1.0  # it drifted while the integrator caught up, and came back
    assert math.dist(sim.truth.p_ned_m, hold) < 0.05


def test_the_velocity_error_is_smooth_like_ekf2s() -> None:
    """EKF2's velocity error on SIH changes by 0.058 m/s rms over 0.2 s in y; a raw Gauss-Markov path
    of the same sigma and tau about 0.14 m/s (what sim_bridge had before air_velocity_smooth_s)."""
    cfg = SIH_EKF2_ESTIMATE_ERROR
    rough = dataclasses.replace(cfg, air_velocity_smooth_s=(0.0, 0.0, 0.0))
    n = round(0.2 / DT_S)

    def change_rms(c: EstimateErrorConfig) -> float:
        vy = [r[4] for r in _series(c, 2, 120.0)]
        d = [vy[i + n] - vy[i] for i in range(0, len(vy) - n, n)]
        return statistics.fmean(v * v for v in d) ** 0.5

    assert change_rms(cfg) < 0.08 < 0.11 < change_rms(rough)


def test_only_the_sih_airframe_gets_ekf2s_smooth_white_noise() -> None:
    assert white_noise_for("sihsim_quadx") == (0.0015, 0.006)
    assert white_noise_for("quad_x_2kg") == (SimConfig.position_noise_m, SimConfig.velocity_noise_mps)
