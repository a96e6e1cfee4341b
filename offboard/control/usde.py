"""Unknown system dynamics estimator (USDE), eq. (7)-(9), with exactly discretised filters (pure).

Continuous form (paper): filters  k xf' + xf = x  and  k uf' + uf = (g u)  (eq. (7)-(8)), estimate of the
lumped disturbance delta = f + d:   delta_hat = (x - xf)/k - uf   (eq. (9)).
(The paper filters u and multiplies by g(x) afterwards; for a state-dependent g the product (g u) is what
must be filtered, docs/method.md §2.8. ``paper`` keeps the printed order; see literal.py.)

Discretisation (exact, stable at any sample period h > 0, phi = exp(-h/k)):
- (g u) is held constant over the step (zero-order hold: it is what the actuator got), so
      uf+ = uf + (1 - phi) (gu_prev - uf);
- x is a sampled continuous signal, taken linear between samples (first-order hold), slope s = (x+ - x)/h:
      xf+ = x+ - k s (1 - phi) + (xf - x) phi,
  hence (x+ - xf+)/k = s (1 - phi) + phi (x - xf)/k: for h >> k the estimate becomes the finite-difference
  derivative minus the input, never an unstable recursion.
Filter state starts at xf(0) = x(0) and uf(0) = gu(0) (else delta_hat(0) = x(0)/k, docs/method.md §2.8).
Theorem 1's residual is about k * max|delta'| (docs/method.md §2.8: the bound of eq. (19) needs delta',
not delta).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from offboard.control.kernel.common import first_order_hold, zero_order_hold


class UsdeState(NamedTuple):
    x: np.ndarray  # last sample of the state
    xf: np.ndarray  # filtered state, eq. (7)
    uf: np.ndarray  # filtered input (g u), eq. (8)


def usde_init(x: np.ndarray, gu: np.ndarray | None = None) -> UsdeState:
    x = np.array(x, dtype=float)
    return UsdeState(x.copy(), x.copy(), np.zeros_like(x) if gu is None else np.array(gu, dtype=float))


def usde_estimate(state: UsdeState, k: float) -> np.ndarray:
    return (state.x - state.xf) / k - state.uf  # eq. (9)


def usde_step(
    state: UsdeState, x: np.ndarray, gu_prev: np.ndarray, dt_s: float, k: float
) -> tuple[UsdeState, np.ndarray]:
    """Advance by dt_s with the input (g u) that was applied over the step; returns (state, delta_hat).

    dt_s <= 0 (repeated or out-of-order timestamp) leaves the filters unchanged.
    """
    if not dt_s > 0.0:
        return state, usde_estimate(state, k)
    phi = math.exp(-dt_s / k)
    x = np.asarray(x, dtype=float)
    xf = first_order_hold(x, state.x, state.xf, k, phi, dt_s)
    uf = zero_order_hold(state.uf, np.asarray(gu_prev, dtype=float), phi)
    new = UsdeState(x.copy(), xf, uf)
    return new, usde_estimate(new, k)


def usde_step_scalar(
    x_prev: float, xf: float, uf: float, x: float, gu_prev: float, dt_s: float, k: float
) -> tuple[float, float, float]:
    """Scalar form of ``usde_step`` for the fast per-axis path: returns (xf, uf, delta_hat)."""
    if not dt_s > 0.0:  # hold: the filters still describe x_prev
        return xf, uf, (x_prev - xf) / k - uf
    phi = math.exp(-dt_s / k)
    xf = first_order_hold(x, x_prev, xf, k, phi, dt_s)
    uf = zero_order_hold(uf, gu_prev, phi)
    return xf, uf, (x - xf) / k - uf
