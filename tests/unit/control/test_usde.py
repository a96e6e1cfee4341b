"""USDE, eq. (7)-(9): known disturbance, residual ~ k max|delta'|, exact discretisation at any period."""

from __future__ import annotations

import math

import numpy as np

from offboard.control.usde import usde_init, usde_step, usde_step_scalar

A, W = 2.0, 3.0  # disturbance d(t) = A sin(W t): max|d'| = A W


def _run(h: float, k: float, t_end: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x' = u + d with u = -x + 1 (known input), sampled every h; exact plant integration (fine RK4)."""
    n = round(t_end / h)
    x = 0.5
    st = usde_init(np.array([x]))
    ts, est, true = [], [], []
    u_prev = 0.0
    for i in range(1, n + 1):
        t0 = (i - 1) * h
        # integrate x' = u_prev + d(t) over [t0, t0 + h] (u held: ZOH, as an actuator holds it)
        sub = 20
        dt = h / sub
        for j in range(sub):
            t = t0 + j * dt

            def f(tt: float, xx: float, u0: float = u_prev) -> float:
                return u0 + A * math.sin(W * tt)

            k1 = f(t, x)
            k2 = f(t + dt / 2, x + dt / 2 * k1)
            k3 = f(t + dt / 2, x + dt / 2 * k2)
            k4 = f(t + dt, x + dt * k3)
            x += dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        st, dh = usde_step(st, np.array([x]), np.array([u_prev]), h, k)
        t1 = i * h
        ts.append(t1)
        est.append(dh[0])
        true.append(A * math.sin(W * t1))
        u_prev = -x + 1.0
    return np.array(ts), np.array(est), np.array(true)


def test_estimate_error_after_0p1s_within_k_times_max_ddelta() -> None:
    k = 0.01
    t, est, true = _run(h=0.001, k=k, t_end=5.0)
    late = t >= 0.1
    err = np.max(np.abs(est[late] - true[late]))
    bound = k * A * W  # docs/method.md §2.8: the residual is about k * max|delta'|
    assert err <= 1.2 * bound, (err, bound)
    assert err >= 0.3 * bound  # and it really is a lag of order k, not zero (the test can see the filter)


def test_smaller_k_gives_proportionally_smaller_error() -> None:
    errs = []
    for k in (0.04, 0.01):
        t, est, true = _run(h=0.0005, k=k, t_end=3.0)
        late = t >= 0.5
        errs.append(np.max(np.abs(est[late] - true[late])))
    assert errs[1] < 0.4 * errs[0]


def test_exact_discretisation_stable_with_period_far_above_k() -> None:
    # h = 0.1 s against k = 0.001 s: h/k = 100. A naive explicit Euler filter xf += h/k (x - xf) diverges.
    h, k = 0.1, 0.001
    _, est, true = _run(h=h, k=k, t_end=30.0)
    assert np.all(np.isfinite(est))
    # for h >> k the estimate becomes the finite-difference derivative minus the input: error ~ A W^2 h
    assert np.max(np.abs(est[5:] - true[5:])) < 2.0 * A * W * W * h
    xf, x = 0.0, 0.0
    for i in range(50):
        x = math.sin(0.3 * i)
        xf += h / k * (x - xf)
    assert abs(xf) > 1e10  # the naive discretisation this module avoids


def test_scalar_form_matches_vector_form_and_holds_on_nonpositive_dt() -> None:
    rng = np.random.default_rng(3)
    st = usde_init(np.array([0.2]))
    xp, xf, uf = 0.2, 0.2, 0.0
    for _ in range(50):
        x, gu, h = float(rng.normal()), float(rng.normal()), float(rng.uniform(0.001, 0.05))
        st, dh = usde_step(st, np.array([x]), np.array([gu]), h, 0.02)
        xf, uf, dh_s = usde_step_scalar(xp, xf, uf, x, gu, h, 0.02)
        xp = x
        assert dh_s == np.float64(dh[0]) or abs(dh_s - dh[0]) < 1e-9
    before = (xf, uf)
    xf2, uf2, dh2 = usde_step_scalar(xp, xf, uf, 123.0, 5.0, 0.0, 0.02)
    assert (xf2, uf2) == before and math.isfinite(dh2)
    st2, dh3 = usde_step(st, np.array([123.0]), np.array([5.0]), -0.01, 0.02)
    assert st2 is st and np.isfinite(dh3[0])
