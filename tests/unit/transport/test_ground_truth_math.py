"""The ground truth's pure parts: PX4's geodetic -> local NED projection and the truth error metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.frames import EARTH_RADIUS_M, geodetic_to_ned
from offboard.review.metrics import truth_errors

LAT0, LON0, ALT0 = 47.3977433, 8.5455924, 489.682  # an EKF2 origin seen on PX4 SIH


def test_the_origin_maps_to_zero_and_altitude_is_down() -> None:
    assert geodetic_to_ned(LAT0, LON0, ALT0, LAT0, LON0, ALT0) == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    assert geodetic_to_ned(LAT0, LON0, ALT0 + 2.5, LAT0, LON0, ALT0)[2] == pytest.approx(-2.5)


def test_north_and_east_distances_on_the_sphere() -> None:
    d_deg = 1e-3
    north = geodetic_to_ned(LAT0 + d_deg, LON0, ALT0, LAT0, LON0, ALT0)
    assert north[0] == pytest.approx(EARTH_RADIUS_M * math.radians(d_deg), rel=1e-9)
    assert north[1] == pytest.approx(0.0, abs=1e-9)
    east = geodetic_to_ned(LAT0, LON0 + d_deg, ALT0, LAT0, LON0, ALT0)
    assert east[1] == pytest.approx(
        EARTH_RADIUS_M * math.cos(math.radians(LAT0)) * math.radians(d_deg), rel=1e-6
    )
    assert 0.0 < east[0] < 1e-3  # a parallel curves towards the pole in the projection (a few mm here)


def test_one_unit_of_the_mavlink_integer_is_resolved_near_the_origin() -> None:
    # HIL_STATE_QUATERNION carries 1e-7 deg: one unit of latitude is 11 mm, and must not vanish to acos's
    # rounding (the haversine form keeps it).
    p = geodetic_to_ned(LAT0 + 1e-7, LON0, ALT0, LAT0, LON0, ALT0)
    assert p[0] == pytest.approx(EARTH_RADIUS_M * math.radians(1e-7), rel=1e-6)


def test_the_projection_is_azimuthal_equidistant() -> None:
    # the distance from the origin is the great-circle distance, in every direction
    for lat, lon in ((LAT0 + 0.01, LON0 + 0.02), (LAT0 - 0.005, LON0 - 0.03)):
        p = geodetic_to_ned(lat, lon, ALT0, LAT0, LON0, ALT0)
        a, b = np.radians([LAT0, LON0]), np.radians([lat, lon])
        c = math.acos(
            math.sin(a[0]) * math.sin(b[0]) + math.cos(a[0]) * math.cos(b[0]) * math.cos(b[1] - a[1])
        )
        assert math.hypot(p[0], p[1]) == pytest.approx(EARTH_RADIUS_M * c, rel=1e-7)  # (acos: ~1e-9)


def _steps(n: int = 200, rate_hz: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) / rate_hz
    ref = np.column_stack([np.sin(t), np.cos(t), -2.0 + 0.1 * t])
    return t, ref


def test_truth_errors_against_a_known_truth() -> None:
    t, ref = _steps()
    tt = np.arange(-0.2, 4.2, 0.04)  # 25 Hz truth, covering the steps
    true = lambda s: np.column_stack([np.sin(s) + 0.1, np.cos(s), -2.0 + 0.1 * s - 0.2])  # noqa: E731
    bias = np.array([0.0, 0.05, 0.3])  # the estimator's error
    e_est = true(t) + bias - ref
    r = truth_errors(t, e_est, ref, tt, true(tt))
    assert r["steps"] == len(t) and r["coverage"] == 1.0
    # linear interpolation of a smooth truth at 25 Hz: within 0.2 mm
    assert r["position_error"]["rms"] == pytest.approx([0.1, 0.0, 0.2], abs=2e-4)
    assert r["estimate_error"]["rms"] == pytest.approx(bias, abs=2e-4)


def test_truth_errors_leave_out_gaps_nulls_and_steps_outside_the_truth() -> None:
    t, ref = _steps()  # 0 .. 3.98 s
    tt = np.arange(1.0, 3.0, 0.04)
    pt = np.column_stack([np.sin(tt), np.cos(tt), -2.0 + 0.1 * tt])
    pt[10] = np.nan  # a sample before the origin was known
    keep = (tt < 2.0) | (tt > 2.5)  # a 0.5 s gap
    r = truth_errors(t, np.zeros((len(t), 3)), ref, tt[keep], pt[keep])
    covered = (t >= 1.0) & (t <= tt[-1]) & ~((t > 1.96) & (t < 2.52))
    assert abs(r["steps"] - int(covered.sum())) <= 2
    assert r["truth_samples"] == int(keep.sum()) - 1
    assert r["position_error"]["max"] == pytest.approx([0, 0, 0], abs=2e-3)  # (across the null: 80 ms)
    empty = truth_errors(t, np.zeros((len(t), 3)), ref, [], np.zeros((0, 3)))
    assert empty["steps"] == 0 and math.isnan(empty["position_error"]["rms"][0])


def test_truth_errors_shift_the_reference_by_the_anchor_offset() -> None:
    """A standing estimator offset where the references were anchored moves the whole reference in the
    true frame: with that offset given, a vehicle tracking its estimate perfectly has no error vs truth."""
    t, ref = _steps()
    tt = np.arange(-0.2, 4.2, 0.04)
    offset = np.array([0.02, -0.03, 0.4])  # estimate - truth, constant
    true = lambda s: np.column_stack([np.sin(s), np.cos(s), -2.0 + 0.1 * s]) - offset  # noqa: E731
    e_est = np.zeros((len(t), 3))  # the estimate follows the reference exactly
    r = truth_errors(t, e_est, ref, tt, true(tt), anchor_offset_m=offset)
    assert r["position_error"]["max"] == pytest.approx([0, 0, 0], abs=2e-4)
    assert r["position_error_absolute"]["rms"] == pytest.approx(np.abs(offset), abs=2e-4)
    assert r["estimate_error_mean_m"] == pytest.approx(offset, abs=2e-4)


def test_the_error_vs_truth_is_the_tracking_error_less_the_estimators_drift() -> None:
    """truth - shifted reference == (estimate - reference) - (estimate - truth - anchor offset), per step:
    a vehicle tracking its estimate exactly is off the truth by what the estimator drifted since the
    anchor (here 0.3 m in z after a ground offset of 0.2 m: 0.1 m, not the estimator's 0.3 m)."""
    t, ref = _steps()
    est_err = np.column_stack([0.05 * np.sin(3 * t), np.zeros_like(t), np.full_like(t, 0.3)])
    e_track = np.column_stack([np.zeros_like(t), 0.02 * np.cos(t), np.zeros_like(t)])
    e_est = e_track  # estimate - reference; the truth is then reference + e_track - est_err
    p_true = ref + e_track - est_err
    offset = np.array([0.0, 0.0, 0.2])
    r = truth_errors(t, e_est, ref, t, p_true, anchor_offset_m=offset)
    assert r["estimate_drift"]["rms"] == pytest.approx(np.sqrt(np.mean((est_err - offset) ** 2, axis=0)))
    assert r["position_error"]["rms"] == pytest.approx(
        np.sqrt(np.mean((e_track - est_err + offset) ** 2, axis=0))
    )
    assert r["position_error"]["rms"][2] == pytest.approx(0.1)
    assert r["estimate_error"]["rms"][2] == pytest.approx(0.3)
