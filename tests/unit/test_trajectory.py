"""Trajectories: analytic derivatives against central finite differences, clamping, composition."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.errors import ConfigError
from offboard.trajectory import (
    Circle,
    Figure8,
    Hover,
    MinJerkWaypoints,
    Offset,
    PaperExample2,
    Sequence,
    Trajectory,
    min_jerk,
)

H = 1e-5


def _check_derivatives(traj: Trajectory, t_end: float, n: int = 97) -> None:
    for t in np.linspace(1e-3, t_end - 1e-3, n):
        s = traj.sample(float(t))
        sp, sm = traj.sample(float(t) + H), traj.sample(float(t) - H)
        v_fd = (sp.p_ned_m - sm.p_ned_m) / (2 * H)
        a_fd = (sp.v_ned_mps - sm.v_ned_mps) / (2 * H)
        scale_v = 1.0 + float(np.max(np.abs(s.v_ned_mps)))
        scale_a = 1.0 + float(np.max(np.abs(s.a_ned_mps2)))
        np.testing.assert_allclose(s.v_ned_mps, v_fd, atol=1e-5 * scale_v, err_msg=f"v at t={t}")
        np.testing.assert_allclose(s.a_ned_mps2, a_fd, atol=1e-5 * scale_a, err_msg=f"a at t={t}")


CASES = {
    "min_jerk": min_jerk([0, 0, 0], [1, -2, -3], 4.0),
    "waypoints": MinJerkWaypoints([[0, 0, 0], [2, 0, -1], [2, 3, -1]], speed_mps=1.5),
    "circle_ramp": Circle([0, 0, -2], 2.0, 8.0, laps=1.5, start_angle_rad=0.3, ramp_s=3.0),
    "circle_ccw": Circle([1, 1, -2], 1.0, 5.0, clockwise=False),
    "figure8": Figure8([0, 0, -2], 4.0, 2.0, 10.0, laps=2, ramp_s=4.0),
    "paper2": PaperExample2(),
    "sequence": Sequence(
        [
            min_jerk([0, 0, 0], [0, 0, -2], 3.0),
            Hover([0, 0, -2], 2.0),
            Offset(Circle([-2, 0, 0], 2.0, 6.0, ramp_s=2.0), [0, 0, -2]),
        ]
    ),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_derivatives_match_finite_differences(name: str) -> None:
    traj = CASES[name]
    _check_derivatives(traj, float(traj.duration_s))


def test_min_jerk_is_rest_to_rest_and_peaks_at_1_875_mean_speed() -> None:
    tr = min_jerk([0, 0, 0], [3, 0, 0], 2.0)
    for t in (0.0, 2.0, -1.0, 5.0):
        s = tr.sample(t)
        assert np.allclose(s.v_ned_mps, 0) and np.allclose(s.a_ned_mps2, 0)
    assert np.allclose(tr.sample(5.0).p_ned_m, [3, 0, 0])
    assert tr.sample(1.0).v_ned_mps[0] == pytest.approx(1.875 * 3 / 2)


def test_waypoints_speed_sets_peak_speed_and_visits_points() -> None:
    pts = [[0, 0, 0], [4, 0, 0], [4, 0, 0], [4, 2, 0]]
    tr = MinJerkWaypoints(pts, speed_mps=2.0)
    assert tr.duration_s == pytest.approx(1.875 * 4 / 2 + 1.875 * 2 / 2)
    peak = max(float(np.linalg.norm(tr.sample(t).v_ned_mps)) for t in np.linspace(0, tr.duration_s, 2001))
    assert peak == pytest.approx(2.0, rel=1e-3)
    assert np.allclose(tr.sample(1.875 * 2).p_ned_m, [4, 0, 0])
    tr2 = MinJerkWaypoints(pts[:2], segment_s=3.0)
    assert tr2.duration_s == 3.0
    with pytest.raises(ConfigError):
        MinJerkWaypoints(pts, speed_mps=1.0, segment_s=2.0)
    with pytest.raises(ConfigError):
        MinJerkWaypoints(pts, segment_s=[1.0])


def test_circle_laps_radius_and_rest_ends() -> None:
    tr = Circle([1, 2, -3], 2.0, 6.0, laps=2, ramp_s=2.0)
    assert tr.duration_s == pytest.approx(14.0)
    for t in np.linspace(0, 14, 50):
        p = tr.sample(float(t)).p_ned_m
        assert math.hypot(p[0] - 1, p[1] - 2) == pytest.approx(2.0)
        assert p[2] == -3
    start, end = tr.sample(0.0), tr.sample(14.0)
    assert np.allclose(start.p_ned_m, end.p_ned_m)  # whole laps
    assert np.allclose(start.v_ned_mps, 0) and np.allclose(end.v_ned_mps, 0)
    # cruise speed is omega r
    assert float(np.linalg.norm(tr.sample(7.0).v_ned_mps)) == pytest.approx(2 * math.pi / 6 * 2)


def test_the_angle_never_runs_backwards_and_overlapping_ramps_are_refused() -> None:
    tr = Circle([0, 0, 0], 1.0, 2.0, laps=1, ramp_s=2.0)  # ramps just fit
    angles = np.unwrap(
        [
            math.atan2(tr.sample(float(t)).p_ned_m[1], tr.sample(float(t)).p_ned_m[0])
            for t in np.linspace(0, tr.duration_s, 400)
        ]
    )
    assert np.all(np.diff(angles) >= -1e-12)
    with pytest.raises(ConfigError, match="ramp_s"):
        Circle([0, 0, 0], 1.0, 2.0, laps=1, ramp_s=3.0)
    with pytest.raises(ConfigError, match="ramp_s"):
        Figure8([0, 0, 0], 4.0, 2.0, 2.0, laps=1, ramp_s=3.0)


def test_figure8_extents_and_centre_start() -> None:
    tr = Figure8([0, 0, -1], 6.0, 2.0, 8.0)
    ps = np.array([tr.sample(float(t)).p_ned_m for t in np.linspace(0, 8, 4001)])
    assert ps[:, 0].max() == pytest.approx(3.0, abs=1e-4) and ps[:, 0].min() == pytest.approx(-3.0, abs=1e-4)
    assert ps[:, 1].max() == pytest.approx(1.0, abs=1e-4)
    assert np.allclose(ps[0], [0, 0, -1]) and np.allclose(ps[-1], [0, 0, -1])


def test_paper_example2_reference_values() -> None:
    tr = PaperExample2()
    s0 = tr.sample(0.0)
    assert np.allclose(s0.p_ned_m, 0) and np.allclose(s0.v_ned_mps, [0, math.pi, 2.7])
    s = tr.sample(5.0)
    assert np.allclose(
        s.p_ned_m, [10 * (1 - math.cos(0.5 * math.pi)), 5 * math.sin(math.pi), 9 * (1 - math.exp(-1.5))]
    )
    late = tr.sample(25.0)
    assert np.allclose(late.p_ned_m, tr.sample(20.0).p_ned_m) and np.allclose(late.v_ned_mps, 0)


def test_offset_and_sequence_compose() -> None:
    seq = Sequence([min_jerk([0, 0, 0], [0, 0, -2], 3.0), Hover([0, 0, -2])])
    assert math.isinf(seq.duration_s)
    off = Offset(seq, [10, 20, 30])
    assert np.allclose(off.sample(1e6).p_ned_m, [10, 20, 28])
    assert np.allclose(off.sample(0.0).p_ned_m, [10, 20, 30])
    with pytest.raises(ConfigError):
        Sequence([Hover([0, 0, 0]), Hover([0, 0, 0])])
    with pytest.raises(ConfigError):
        Hover([0, 0])
