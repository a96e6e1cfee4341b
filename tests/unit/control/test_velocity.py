"""The velocity consistency filter (offboard/control/velocity.py, eq. (V1)-(V2)) against known signals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.control.velocity import B_MAX_MPS, VelocityConsistency

H = 0.02  # 50 Hz


def _run(f: VelocityConsistency, n: int, p_of, v_of, t0: float = 0.0) -> np.ndarray:  # type: ignore[no-untyped-def]
    out = np.zeros(3)
    for k in range(n):
        t = t0 + k * H
        out = f.update(t, np.asarray(p_of(t), float), np.asarray(v_of(t), float))
    return out


def test_a_constant_velocity_bias_is_removed_with_its_time_constant() -> None:
    true_v = np.array([1.0, -0.5, 0.0])
    bias = np.array([0.1, 0.0, -0.2])  # the reported velocity reads this much off
    f = VelocityConsistency(0.5)
    v1 = _run(f, 26, lambda t: true_v * t, lambda t: true_v + bias)  # 0.5 s: one time constant
    assert v1 - true_v == pytest.approx(bias * math.exp(-1.0), abs=0.01)
    v5 = _run(f, 100, lambda t: true_v * t, lambda t: true_v + bias, t0=26 * H)
    np.testing.assert_allclose(v5, true_v, atol=2e-3)  # after 5 time constants: bias x e^-5


def test_a_consistent_estimate_passes_through_and_noise_stays_small() -> None:
    rng = np.random.default_rng(1)
    f = VelocityConsistency(0.5)
    w = np.array([0.4, 0.8, 0.2])

    def p(t: float) -> np.ndarray:
        return np.sin(w * t)

    def v(t: float) -> np.ndarray:
        return w * np.cos(w * t)

    err = []
    for k in range(1500):
        t = k * H
        noisy_p = p(t) + rng.normal(0.0, 0.002, 3)  # PX4 SIH's position noise in hover (profile)
        err.append(f.update(t, noisy_p, v(t)) - v(t))
    rms = np.sqrt(np.mean(np.array(err[250:]) ** 2, axis=0))
    assert np.all(rms < 0.03), rms


def test_bounded_non_finite_passes_and_a_gap_keeps_the_bias() -> None:
    f = VelocityConsistency(0.5)
    _run(f, 50, lambda t: np.zeros(3), lambda t: np.full(3, -5.0))  # a huge inconsistency
    b = f.bias_mps
    assert np.all(np.abs(b) <= B_MAX_MPS + 1e-12) and b[0] == pytest.approx(B_MAX_MPS)
    bad = np.array([math.nan, 0.0, 0.0])
    v_in = np.array([0.3, 0.0, 0.0])
    assert f.update(1.1, bad, v_in) is v_in  # a non-finite sample passes the reported velocity through
    np.testing.assert_array_equal(f.bias_mps, b)  # untouched by the non-finite sample
    f.update(5.0, np.full(3, 100.0), np.zeros(3))  # after a 4 s gap: no jump from the difference
    np.testing.assert_array_equal(f.bias_mps, b)
    with pytest.raises(ValueError, match="time constant"):
        VelocityConsistency(0.0)
