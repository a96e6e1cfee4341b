"""The sihsim_quadx airframe's estimate error (sim_bridge/estimator.py SIH_EKF2_ESTIMATE_ERROR): EKF2 on
PX4 SIH in every axis, as measured against SIH's ground truth (docs/benchmarks.md "Real PX4")."""

from __future__ import annotations

import dataclasses
import statistics

import pytest

from sim_bridge.estimator import (
    PX4_SIH_ESTIMATE_ERROR,
    SIH_EKF2_ESTIMATE_ERROR,
    EstimateError,
    EstimateErrorConfig,
    estimate_error_for,
)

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
