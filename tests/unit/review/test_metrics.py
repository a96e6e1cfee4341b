"""review.metrics against hand-computed answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.review import metrics as M


def test_runs_and_hold_weights() -> None:
    assert M.runs([]) == []
    assert M.runs([False, True, True, False, True]) == [(1, 3), (4, 5)]
    assert M.runs([True, True]) == [(0, 2)]
    np.testing.assert_allclose(M.hold_weights([0.0, 0.1, 0.3, 0.4]), [0.1, 0.2, 0.1, 0.1])
    assert M.hold_weights([5.0]).tolist() == [0.0]
    assert M.hold_weights([1.0, 0.5, 0.7]).tolist() == pytest.approx([0.0, 0.2, 0.1])  # backwards step -> 0


def test_axis_stats_known_values() -> None:
    e = np.zeros((100, 3))
    e[:, 0] = 0.1
    e[20:30, 0] = 0.3
    e[50, 0] = -0.5
    e[:, 1] = -0.2
    s = M.axis_stats(e)
    assert s["rms"][0] == pytest.approx(math.sqrt((10 * 0.09 + 0.25 + 89 * 0.01) / 100), rel=1e-12)
    assert s["rms"][1] == pytest.approx(0.2, rel=1e-12) and s["rms"][2] == 0.0
    assert s["max"] == pytest.approx([0.5, 0.2, 0.0])
    assert s["p95"][0] == pytest.approx(0.3)  # 95th percentile of |e_x| sits inside the 0.3 block
    assert s["max_norm"] == pytest.approx(math.hypot(0.5, 0.2))
    empty = M.axis_stats(np.zeros((0, 3)))
    assert empty["n"] == 0 and all(math.isnan(v) for v in empty["rms"])


def test_envelope_stats_counts_violations_and_the_longest() -> None:
    t = np.arange(100) * 0.1
    inside = np.ones(100, dtype=bool)
    inside[20:30] = False
    inside[50] = False
    s = M.envelope_stats(t, inside, np.linspace(-0.1, 0.5, 100))
    assert s["violations"] == 2
    assert s["longest_violation_samples"] == 10
    assert s["longest_violation_s"] == pytest.approx(1.0)
    assert s["time_inside_fraction"] == pytest.approx(0.89)
    assert s["time_outside_s"] == pytest.approx(1.1)
    assert s["first_violation_t_s"] == pytest.approx(2.0)
    assert s["min_margin"] == pytest.approx(-0.1)
    always = M.envelope_stats(t, np.ones(100, dtype=bool))
    assert always["violations"] == 0 and always["time_inside_fraction"] == 1.0
    assert M.envelope_stats([], [])["samples"] == 0


def test_envelope_time_weighting_uses_sample_durations() -> None:
    # irregular samples: the outside one holds for 0.7 s of 1.0 s total (last sample: median interval 0.1)
    t = np.array([0.0, 0.1, 0.8, 0.9])
    s = M.envelope_stats(t, [True, False, True, True])
    assert s["time_inside_fraction"] == pytest.approx(0.3 / 1.0)
    assert s["longest_violation_s"] == pytest.approx(0.7)


def test_effort_and_loop_stats() -> None:
    t = np.arange(10) * 0.1
    a = np.tile([1.0, 2.0, 2.0], (10, 1))
    sat = np.zeros(10, dtype=bool)
    sat[:3] = True
    e = M.effort_stats(t, a, sat)
    assert e["rms_norm_mps2"] == pytest.approx(3.0) and e["max_norm_mps2"] == pytest.approx(3.0)
    assert e["integral_sq_m2ps3"] == pytest.approx(9.0 * 1.0)
    assert e["saturation_fraction"] == pytest.approx(0.3)
    dt = np.full(100, 0.004)
    dt[7] = 0.020
    loop = M.loop_stats(dt, np.full(100, 0.001), np.r_[np.zeros(99), 2])
    assert loop["dt_ms"]["p50"] == pytest.approx(4.0) and loop["dt_ms"]["max"] == pytest.approx(20.0)
    assert loop["dt_ms"]["p99"] == pytest.approx(4.0 + 0.01 * 16.0)  # linear interpolation at rank 98.01
    assert loop["misses"] == 2 and loop["steps"] == 100


def test_critic_and_vector_stats() -> None:
    c = M.critic_stats(
        [[3.0, 4.0], [6.0, 8.0], [0.0, 1.0]], [np.nan, 0.5, 0.2], [0, 1, 4], [False, True, False]
    )
    assert c["weight_norm_initial"] == 5.0 and c["weight_norm_max"] == 10.0 and c["weight_norm_final"] == 1.0
    assert c["lambda_min_N_min"] == 0.2 and c["lambda_min_N_final"] == 0.2
    assert c["clip_count"] == 4 and c["saturated_fraction"] == pytest.approx(1 / 3) and c["n_weights"] == 2
    v = M.vector_stats([[1.0, -2.0, 0.0], [3.0, -2.0, 0.0]])
    assert (
        v["mean"] == [2.0, -2.0, 0.0] and v["max_abs"] == [3.0, 2.0, 0.0] and v["final"] == [3.0, -2.0, 0.0]
    )
    assert v["rms"][0] == pytest.approx(math.sqrt(5.0))
    assert M.critic_stats([], [], [], [])["n"] == 0


def test_change_timeline() -> None:
    tl = M.change_timeline(
        [0, 1, 2, 3], armed=[False, True, True, True], mode=["POSCTL", "POSCTL", "OFFBOARD", "OFFBOARD"]
    )
    assert tl == [
        {"t_s": 0.0, "armed": False, "mode": "POSCTL"},
        {"t_s": 1.0, "armed": True, "mode": "POSCTL"},
        {"t_s": 2.0, "armed": True, "mode": "OFFBOARD"},
    ]


def test_topic_stats_rate_and_gaps() -> None:
    t = (np.arange(101) * 10_000_000).astype(np.int64)  # 100 Hz for 1 s
    t[60:] += 200_000_000  # one 0.21 s hole
    s = M.topic_stats(t)
    assert s["count"] == 101 and s["gaps"] == 1
    assert s["max_gap_s"] == pytest.approx(0.21)
    assert s["rate_hz"] == pytest.approx(100 / 1.2)
    assert M.topic_stats([5])["count"] == 1


def test_mavlink_loss_from_sequence_gaps_with_wraparound_and_reorder() -> None:
    seq = [(240 + k) % 256 for k in range(100)]
    msgid = [32 if k % 2 == 0 else 31 for k in range(100)]
    drop = {10, 11, 60}  # 60 is after the 255 -> 0 wrap
    keep = [k for k in range(100) if k not in drop]
    s1 = [seq[k] for k in keep]
    m1 = [msgid[k] for k in keep]
    # a second sender, lossless, with one packet arriving late (reordered, not a loss)
    s2 = [0, 1, 3, 2, 4, 5]
    loss = M.mavlink_loss([1] * len(s1) + [1] * 6, [1] * len(s1) + [191] * 6, m1 + [0] * 6, s1 + s2)
    assert loss["senders"]["1/1"] == {"received": 97, "lost": 3, "loss_fraction": 0.03, "reordered": 0}
    # 2 arrives after 3: a reorder that fills the gap 1 -> 3, so nothing is lost
    assert loss["senders"]["1/191"]["reordered"] == 1 and loss["senders"]["1/191"]["lost"] == 0
    assert loss["received"] == 103 and loss["lost"] == 3
    dup = M.mavlink_loss([1] * 4, [1] * 4, [0] * 4, [7, 8, 8, 9])["senders"]["1/1"]
    assert dup["lost"] == 0 and dup["duplicates"] == 1
    by = loss["by_msgid"]
    assert by["31"]["received"] + by["32"]["received"] == 97
    assert by["31"]["lost_estimate"] + by["32"]["lost_estimate"] == pytest.approx(3.0)
    assert M.mavlink_loss([], [], [], [])["received"] == 0


def test_finite_or_none() -> None:
    assert M.finite_or_none({"a": [1.0, float("nan")], "b": np.float64(np.inf), "c": 2}) == {
        "a": [1.0, None],
        "b": None,
        "c": 2,
    }
