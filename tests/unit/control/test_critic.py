"""Critic: basis gradients, lambda_min, the weight law recovering the scalar Riccati solution (critic.py and
the flown law, kernel/axis.py ``weight_step``)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from offboard.control.critic import (
    ZERO_SYM3,
    axis_phi,
    axis_policy,
    axis_weight_step,
    example2_basis,
    lambda_min,
    literal_weight_step,
    policy,
    sym3_lambda_min,
)
from offboard.control.kernel import axis as kernel_axis
from offboard.control.kernel import layout as L


def _flown_weight_step(
    n: Any, s: Any, w: Any, phi: Any, psi: float, dt: float, ell: float, ups: float, lo: Any, hi: Any
) -> Any:
    """The weight law of the compiled step (kernel/axis.py), in critic.axis_weight_step's form."""
    st, par = np.zeros(L.NST), np.zeros(L.NPA)
    st[L.X_N : L.X_N + 6], st[L.X_S : L.X_S + 3], st[L.X_W : L.X_W + 3] = n, s, w
    par[L.P_W_LO : L.P_W_LO + 3], par[L.P_W_HI : L.P_W_HI + 3] = lo, hi
    kernel_axis.weight_step(st, 0, phi[0], phi[1], phi[2], psi, dt, ell, ups, par, 0)
    return tuple(st[L.X_N : L.X_N + 6]), tuple(st[L.X_S : L.X_S + 3]), tuple(st[L.X_W : L.X_W + 3])


WeightLaw = Callable[..., Any]
WEIGHT_LAWS = [pytest.param(axis_weight_step, id="critic"), pytest.param(_flown_weight_step, id="flown")]


def _learn_scalar(law: WeightLaw, k_gain: float, w0: float, t_end: float = 80.0, dt: float = 0.01) -> float:
    """x' = -K x + u* + n(t), cost x^2 + u*^2; only the e_s row of the per-axis basis is used
    (e_a = 0): sigma = [0, 0, x^2], u* = -W2 x. The regressor uses the policy's model -K x + u*
    (n(t) is the probing excitation, outside the model)."""
    n, s, w = ZERO_SYM3, (0.0, 0.0, 0.0), (0.0, 0.0, w0)
    x = 1.0
    t = 0.0
    lo, hi = (0.0, -50.0, 0.0), (50.0, 50.0, 50.0)
    while t < t_end:
        u = axis_policy(0.0, x, w, 1.0, 1.0)
        assert u == pytest.approx(-w[2] * x)
        model = -k_gain * x + u
        phi = axis_phi(0.0, x, 0.0, model)
        psi = x * x + u * u
        n, s, w = law(n, s, w, phi, psi, dt, 1.0, 20.0, lo, hi)
        excitation = 2.0 * math.sin(1.3 * t) + 1.5 * math.sin(3.7 * t) + math.cos(0.7 * t)
        x += dt * (model + excitation)
        t += dt
    return w[2]


@pytest.mark.parametrize("law", WEIGHT_LAWS)
def test_weight_law_recovers_scalar_riccati_of_x_dot_u(law: WeightLaw) -> None:
    # x' = u, cost x^2 + u^2: Riccati 2 p a - p^2 + 1 = 0 with a = 0 -> p = 1 (from an admissible W0 > 0;
    # W0 = 0 gives Phi = 0 when K = 0, so nothing could be learnt)
    assert _learn_scalar(law, 0.0, 0.3) == pytest.approx(1.0, abs=0.02)


@pytest.mark.parametrize("law", WEIGHT_LAWS)
def test_weight_law_recovers_riccati_with_feedback_gain(law: WeightLaw) -> None:
    # x' = -K x + u*: p^2 + 2 K p - 1 = 0 -> p = sqrt(K^2 + 1) - K, learnt from W0 = 0 as in the paper
    k = 1.0
    assert _learn_scalar(law, k, 0.0) == pytest.approx(math.sqrt(k * k + 1) - k, abs=0.02)


@pytest.mark.parametrize("law", WEIGHT_LAWS)
def test_without_excitation_lambda_min_collapses(law: WeightLaw) -> None:
    # docs/method.md §2.6: a regulated state gives no excitation, N loses rank
    n, s, w = ZERO_SYM3, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    for i in range(500):
        e_a = math.exp(-0.05 * i)
        phi = axis_phi(e_a, -0.5 * e_a, -0.5 * e_a, 0.25 * e_a)
        n, s, w = law(n, s, w, phi, e_a * e_a, 0.02, 5.0, 2.0, (0, -9, 0), (9, 9, 9))
    assert sym3_lambda_min(n) < 1e-8


def test_sym3_lambda_min_matches_numpy() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        a = rng.normal(size=(3, 3))
        m = a @ a.T if rng.uniform() < 0.5 else a + a.T
        packed = (m[0, 0], m[0, 1], m[0, 2], m[1, 1], m[1, 2], m[2, 2])
        assert sym3_lambda_min(packed) == pytest.approx(np.linalg.eigvalsh(m)[0], abs=1e-9)
    assert sym3_lambda_min((1.0, 0.0, 0.0, 2.0, 0.0, 3.0)) == 1.0


def test_example2_basis_gradient_matches_finite_differences() -> None:
    b = example2_basis()
    assert b.size == 15
    rng = np.random.default_rng(1)
    e = rng.normal(size=6)
    d = b.dsigma(e)
    h = 1e-6
    for j in range(6):
        ep, em = e.copy(), e.copy()
        ep[j] += h
        em[j] -= h
        np.testing.assert_allclose(d[:, j], (b.sigma(ep) - b.sigma(em)) / (2 * h), atol=1e-6)
    g = np.vstack([np.zeros((3, 3)), np.eye(3)])
    w = rng.normal(size=15)
    u = policy(d, g, w, np.eye(3))  # eq. (35)
    np.testing.assert_allclose(u, -0.5 * (d.T @ w)[3:])


def test_literal_law_backward_euler_stays_bounded_where_explicit_diverges() -> None:
    # Ups lambda_max(N) ~ 2 * 1e4 / 5 ... a 5 ms explicit step multiplies the error by |1 - h Ups lam| >> 1
    phi = np.array([100.0, 50.0, 80.0])
    n, s, w = np.zeros((3, 3)), np.zeros(3), np.zeros(3)
    w_exp = np.zeros(3)
    n_e, s_e = np.zeros((3, 3)), np.zeros(3)
    for _ in range(200):
        n, s, w = literal_weight_step(n, s, w, phi, 10.0, 0.005, 5.0, 2.0)
        n_e = math.exp(-0.025) * n_e + (1 - math.exp(-0.025)) / 5.0 * np.outer(phi, phi)
        s_e = math.exp(-0.025) * s_e + (1 - math.exp(-0.025)) / 5.0 * phi * 10.0
        w_exp = w_exp - 0.005 * 2.0 * (n_e @ w_exp + s_e)
    assert np.all(np.isfinite(w)) and np.linalg.norm(w) < 1.0
    assert np.abs(phi @ w + 10.0) < 1e-3  # the fixed point Phi' W + psi = 0 along the excited direction
    assert not np.all(np.abs(w_exp) < 1e6)
    assert lambda_min(n) >= -1e-9
