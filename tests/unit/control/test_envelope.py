"""Envelopes (3)-(5), the paper's log term (24)-(25) with its clip, and the two-sided barrier
(envelope.barrier and the flown one, kernel/common.py ``barrier``)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from offboard.control.envelope import (
    CLIP_FRAC,
    Envelope,
    EnvelopeSet,
    barrier,
    barrier_feedback,
    barrier_grad,
    barrier_vec,
    margin,
    paper_log_term,
    paper_r_c,
)
from offboard.control.kernel import common as kernel_common
from offboard.errors import ConfigError


def _flown_barrier(e: float, th_l: float, th_u: float) -> tuple[float, int]:
    """The barrier cost the compiled step adds to psi (kernel/common.py), in envelope.barrier's form."""
    v, c = kernel_common.barrier(float(e), th_l, th_u, CLIP_FRAC)
    return float(v), int(c)


Barrier = Callable[[float, float, float], tuple[float, int]]
BARRIERS = [pytest.param(barrier, id="envelope"), pytest.param(_flown_barrier, id="flown")]


def test_envelope_values_eq_4_5() -> None:
    env = Envelope(2.0, 3.0, 3.0, 0.2, 3.0)  # Example 1, channel 1
    assert env.theta(0.0) == pytest.approx(3.0)
    assert env.theta(1.0) == pytest.approx(2.8 * math.exp(-3.0) + 0.2)
    assert env.theta(100.0) == pytest.approx(0.2)
    lo, up = env.bounds(0.0)
    assert (lo, up) == pytest.approx((-6.0, 9.0))
    s = EnvelopeSet.of([env, Envelope(1.8, 1.5, 3.0, 0.25, 2.0)])
    lo2, up2 = s.bounds(np.array([0.0, 1.0]))
    assert (
        lo2.shape == (2, 2)
        and lo2[0, 0] == pytest.approx(-6.0)
        and up2[1, 1] == pytest.approx(1.5 * (2.75 * math.exp(-2.0) + 0.25))
    )
    with pytest.raises(ConfigError):
        Envelope(1.0, 1.0, 0.1, 0.2, 1.0)  # th0 < thinf
    with pytest.raises(ConfigError):
        Envelope(1.0, -1.0, 1.0, 0.2, 1.0)


def test_margin_sign() -> None:
    lo, up = np.array([-1.0, -2.0]), np.array([1.0, 2.0])
    assert margin(np.array([0.0, 0.0]), lo, up) == pytest.approx(0.5)
    assert margin(np.array([0.9, 0.0]), lo, up) == pytest.approx(0.05)
    assert margin(np.array([0.0, -2.5]), lo, up) < 0


@pytest.mark.parametrize("b", BARRIERS)
@pytest.mark.parametrize(("th_l", "th_u"), [(1.0, 1.0), (0.4, 2.5), (3.0, 0.2)])
def test_barrier_is_nonnegative_zero_at_origin_and_infinite_at_bounds(
    b: Barrier, th_l: float, th_u: float
) -> None:
    assert b(0.0, th_l, th_u) == (0.0, 0)
    assert barrier_grad(0.0, th_l, th_u)[0] == 0.0
    es = np.linspace(-th_l * 0.999, th_u * 0.999, 501)
    vals = np.array([b(float(e), th_l, th_u)[0] for e in es])
    assert np.all(vals >= -1e-15)
    assert b(th_u * 0.99, th_l, th_u)[0] > 2.0 and b(-th_l * 0.99, th_l, th_u)[0] > 2.0
    vv, _ = barrier_vec(es, np.full_like(es, th_l), np.full_like(es, th_u))
    np.testing.assert_allclose(vv, vals, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(("th_l", "th_u"), [(1.0, 1.0), (0.4, 2.5)])
@pytest.mark.parametrize("b", BARRIERS)
def test_barrier_gradient_matches_finite_differences(b: Barrier, th_l: float, th_u: float) -> None:
    h = 1e-6
    for e in np.linspace(-0.95 * th_l, 0.95 * th_u, 41):
        fd = (b(e + h, th_l, th_u)[0] - b(e - h, th_l, th_u)[0]) / (2 * h)
        g, _ = barrier_grad(float(e), th_l, th_u)
        assert g == pytest.approx(fd, rel=1e-5, abs=1e-7)
    # normalised feedback has slope 1 at the origin
    beta, _ = barrier_feedback(1e-6, th_l, th_u)
    assert beta / 1e-6 == pytest.approx(1.0, rel=1e-4)


@pytest.mark.parametrize("b", BARRIERS)
def test_barrier_clips_outside_and_counts(b: Barrier) -> None:
    v, c = b(5.0, 1.0, 1.0)
    assert c == 1 and math.isfinite(v)
    assert v == pytest.approx(b(1.0 - CLIP_FRAC * 2.0, 1.0, 1.0)[0])
    assert b(-5.0, 1.0, 1.0)[1] == 1
    _, c2 = barrier_vec(np.array([-3.0, 0.0, 3.0]), np.ones(3), np.ones(3))
    assert c2 == 2


def test_paper_log_term_values_sign_and_clip() -> None:
    th_l, th_u = np.array([2.0, 2.0]), np.array([3.0, 3.0])
    c, clips = paper_log_term(np.array([0.0, 1.0]), th_l, th_u)
    assert clips == 0
    np.testing.assert_allclose(c, [math.log(3.0 / 2.0), math.log(2.0 / 3.0)])
    # r_c = -e' Qc C e is a reward (negative) near the lower bound: docs/method.md §2.3
    r_low, _, _ = paper_r_c(np.array([-1.9, 0.0]), th_l, th_u, np.ones(2))
    r_up, _, _ = paper_r_c(np.array([2.9, 0.0]), th_l, th_u, np.ones(2))
    assert r_low < -5.0 and r_up > 5.0
    # outside: the argument is clipped (finite) and counted, numerator and denominator separately
    c3, clips3 = paper_log_term(np.array([4.0, -2.5]), th_l, th_u)
    assert clips3 == 2 and np.all(np.isfinite(c3))
    floor = CLIP_FRAC * 5.0
    assert c3[0] == pytest.approx(math.log(floor / 6.0))
