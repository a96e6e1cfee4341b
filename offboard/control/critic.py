"""Critic-only ADP: quadratic basis, policy (35) and the filtered-regressor weight law (36)-(42) (pure).

Symbol map: sigma(e) -> basis, nabla sigma -> ``dsigma`` (n_basis x n_state), W_hat -> ``w``,
Upsilon -> ``ups``, ell -> ``ell``, Phi = dsigma e' -> ``phi_vec``, psi = r -> ``psi``.

Policy, eq. (35):  u* = -1/2 R^-1 g' dsigma' W.
Weight law, eq. (36)-(42):  N' = -ell N + Phi Phi',  S' = -ell S + Phi psi,  P = N W + S,  W' = -Ups P.
The least-squares fixed point is the W that best satisfies the Bellman/HJB residual  Phi' W + psi = 0 (36).

Two forms:
- ``normalised`` (default controller, docs/method.md §2.5): Phi and psi are divided by m = sqrt(1 + Phi'Phi)
  (same fixed point, since the residual is scaled by 1/m), so lambda_max(N) < 1/ell and the explicit step
  W+ = W - h Ups P is stable while h Ups / ell < 2; h is capped at ell / Ups to keep it so. W is kept in a
  box (projection), by default W_i >= 0 on the square terms so the learnt value stays a valid cost.
- ``literal`` (paper variant): un-normalised Phi, psi; N, S as printed. With the paper's Ups = 2, ell = 5
  Ups lambda_max(N) reaches ~1e4 1/s and any explicit 5 ms step diverges, so the minimum interpretation that
  runs is a backward-Euler step  (I + h Ups N) W+ = W - h Ups S  (unconditionally stable for N >= 0).
N and S are integrated exactly over a step with Phi, psi held: decay = exp(-ell h), gain = (1 - decay)/ell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# --- per-axis basis sigma = [e_a^2, e_a e_s, e_s^2] (scalar fast path) ---------------------------------

Sym3 = tuple[float, float, float, float, float, float]  # (n00, n01, n02, n11, n12, n22)
Vec3 = tuple[float, float, float]
ZERO_SYM3: Sym3 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
ZERO_VEC3: Vec3 = (0.0, 0.0, 0.0)


def axis_basis(e_a: float, e_s: float) -> Vec3:
    return e_a * e_a, e_a * e_s, e_s * e_s


def axis_phi(e_a: float, e_s: float, de_a: float, de_s: float) -> Vec3:
    """Phi = dsigma(e) e' for sigma = [e_a^2, e_a e_s, e_s^2]  (eq. (36))."""
    return 2.0 * e_a * de_a, de_a * e_s + e_a * de_s, 2.0 * e_s * de_s


def axis_policy(e_a: float, e_s: float, w: Vec3, g_b: float, r: float) -> float:
    """u* = -1/2 R^-1 g' dsigma' W (35) with g = [0, g_b]: only d sigma / d e_s = [0, e_a, 2 e_s] enters."""
    return -0.5 * g_b / r * (w[1] * e_a + 2.0 * w[2] * e_s)


def axis_policy_capped(
    e_a: float, e_s: float, w: Vec3, g_b: float, r: float, room_a: float, room_b: float
) -> float:
    """(35) under a gain ceiling (G7) of docs/controller.md: g_b u* = -(c1 e_a + c2 e_s) with the policy's
    feedback gains c1 = g_b^2 W2 / (2R) limited to [-room_a, room_a] and c2 = g_b^2 W3 / R to
    [-room_b, room_b]; unchanged (axis_policy) where neither limit bites."""
    u = axis_policy(e_a, e_s, w, g_b, r)
    gg = g_b * g_b / r
    c1, c2 = 0.5 * gg * w[1], gg * w[2]
    c1c, c2c = min(max(c1, -room_a), room_a), min(max(c2, -room_b), room_b)
    if c1c != c1 or c2c != c2:
        return -(c1c * e_a + c2c * e_s) / g_b
    return u


def axis_weight_step(
    n: Sym3,
    s: Vec3,
    w: Vec3,
    phi: Vec3,
    psi: float,
    dt_s: float,
    ell: float,
    ups: float,
    w_lo: Vec3,
    w_hi: Vec3,
) -> tuple[Sym3, Vec3, Vec3]:
    """Normalised, bounded weight law (36)-(42) for one axis; returns (N, S, W) after dt_s."""
    if not dt_s > 0.0:
        return n, s, w
    p0, p1, p2 = phi
    inv_m2 = 1.0 / (1.0 + p0 * p0 + p1 * p1 + p2 * p2)  # normalisation 1/m^2 on Phi Phi' and Phi psi
    decay = math.exp(-ell * dt_s)
    gain = (1.0 - decay) / ell * inv_m2
    q0, q1, q2 = gain * p0, gain * p1, gain * p2
    n00, n01, n02, n11, n12, n22 = n
    n00 = decay * n00 + q0 * p0  # eq. (37), exact over the step
    n01 = decay * n01 + q0 * p1
    n02 = decay * n02 + q0 * p2
    n11 = decay * n11 + q1 * p1
    n12 = decay * n12 + q1 * p2
    n22 = decay * n22 + q2 * p2
    s0 = decay * s[0] + q0 * psi
    s1 = decay * s[1] + q1 * psi
    s2 = decay * s[2] + q2 * psi
    w0, w1, w2 = w
    h = ups * min(dt_s, ell / ups)  # keep h Ups lambda_max(N) < 1
    P0 = n00 * w0 + n01 * w1 + n02 * w2 + s0  # eq. (38)
    P1 = n01 * w0 + n11 * w1 + n12 * w2 + s1
    P2 = n02 * w0 + n12 * w1 + n22 * w2 + s2
    w0 = min(max(w0 - h * P0, w_lo[0]), w_hi[0])  # eq. (42) + projection onto the box
    w1 = min(max(w1 - h * P1, w_lo[1]), w_hi[1])
    w2 = min(max(w2 - h * P2, w_lo[2]), w_hi[2])
    return (n00, n01, n02, n11, n12, n22), (s0, s1, s2), (w0, w1, w2)


_TWO_PI_3 = 2.0 * math.pi / 3.0


def sym3_lambda_min(n: Sym3) -> float:
    """Smallest eigenvalue of a symmetric 3x3 matrix (closed form, trigonometric method), on N scaled by
    its largest entry (tiny errors made N ~1e-120 and p**3 underflow to 0; issue 12 defect 8)."""
    a, b, c, d, e, f = n  # [[a b c] [b d e] [c e f]]
    s = max(max(max(abs(a), abs(b)), max(abs(c), abs(d))), max(abs(e), abs(f)))
    if not s > 0.0:
        return 0.0 if s == 0.0 else math.nan
    if s == math.inf:
        return math.nan
    a, b, c, d, e, f = a / s, b / s, c / s, d / s, e / s, f / s
    p1 = b * b + c * c + e * e
    q = (a + d + f) / 3.0
    if p1 <= 1e-24:  # off-diagonals below 1e-12 of the largest entry
        return min(a, d, f) * s
    aq, dq, fq = a - q, d - q, f - q
    p2 = aq * aq + dq * dq + fq * fq + 2.0 * p1
    p = math.sqrt(p2 / 6.0)  # p2 >= 2 p1 > 2e-24: p**3 cannot underflow
    # r = det((A - q I) / p) / 2
    det = aq * (dq * fq - e * e) - b * (b * fq - e * c) + c * (b * e - dq * c)
    r = det / (2.0 * p * p * p)
    r = -1.0 if r < -1.0 else (1.0 if r > 1.0 else r)
    return (q + 2.0 * p * math.cos(math.acos(r) / 3.0 + _TWO_PI_3)) * s


# --- general quadratic basis (numpy; the paper variant) ------------------------------------------------


@dataclass(frozen=True)
class QuadraticBasis:
    """sigma_k(e) = e_i e_j for the listed index pairs (i, j)."""

    pairs: tuple[tuple[int, int], ...]
    n_state: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "_rows", np.arange(len(self.pairs)))
        object.__setattr__(self, "_i", np.array([p[0] for p in self.pairs]))
        object.__setattr__(self, "_j", np.array([p[1] for p in self.pairs]))

    @property
    def size(self) -> int:
        return len(self.pairs)

    def sigma(self, e: np.ndarray) -> np.ndarray:
        return e[self._i] * e[self._j]  # type: ignore[attr-defined]

    def dsigma(self, e: np.ndarray) -> np.ndarray:
        """nabla sigma (n_basis x n_state)."""
        d = np.zeros((self.size, self.n_state))
        rows, i, j = self._rows, self._i, self._j  # type: ignore[attr-defined]
        d[rows, i] = e[j]
        d[rows, j] += e[i]
        return d


def example1_basis() -> QuadraticBasis:
    """sigma = [e1^2, e1 e2, e2^2] (Example 1, text after eq. (55))."""
    return QuadraticBasis(((0, 0), (0, 1), (1, 1)), 2)


def example2_basis() -> QuadraticBasis:
    """The paper's "15 neurons" for e = [e_p, e_v] (6 states) are not defined (docs/method.md §2.8). Chosen:
    the 6 squares, the 3 per-axis products e_pi e_vi, and the 3 + 3 cross-axis products within e_p and e_v."""
    pairs = [(i, i) for i in range(6)] + [(i, i + 3) for i in range(3)]
    pairs += [(0, 1), (0, 2), (1, 2), (3, 4), (3, 5), (4, 5)]
    return QuadraticBasis(tuple(pairs), 6)


def policy(dsigma: np.ndarray, g: np.ndarray, w: np.ndarray, r_inv: np.ndarray) -> np.ndarray:
    """u* = -1/2 R^-1 g' dsigma' W, eq. (35)."""
    return -0.5 * (r_inv @ (g.T @ (dsigma.T @ w)))


def literal_weight_step(
    n: np.ndarray,
    s: np.ndarray,
    w: np.ndarray,
    phi: np.ndarray,
    psi: float,
    dt_s: float,
    ell: float,
    ups: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The printed law (37), (38), (42), un-normalised; W by backward Euler (module docstring)."""
    if not dt_s > 0.0:
        return n, s, w
    decay = math.exp(-ell * dt_s)
    gain = (1.0 - decay) / ell
    n = decay * n + gain * np.outer(phi, phi)  # eq. (37)
    s = decay * s + gain * phi * psi
    a = np.eye(len(w)) + (dt_s * ups) * n
    w = np.linalg.solve(a, w - (dt_s * ups) * s)  # W' = -Ups (N W + S), eq. (38), (42)
    return n, s, w


def lambda_min(n: np.ndarray) -> float:
    """lambda_min(N), the excitation measure of eq. (44) (docs/method.md §2.6)."""
    return float(np.linalg.eigvalsh(n)[0])
