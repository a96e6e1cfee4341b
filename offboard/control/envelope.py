"""Prescribed-performance envelopes, margins, the paper's log term and a two-sided barrier (pure).

Symbol map (paper -> code): theta_i(t) -> ``theta``, theta_i0 -> ``th0``, theta_i_inf -> ``thinf``,
a_i -> ``a_per_s``, l_low (underlined l) -> ``l_low``, l_up (overlined l) -> ``l_up``,
theta_l = l_low * theta -> ``th_l``, theta_u = l_up * theta -> ``th_u``.

Envelope, eq. (3)-(5):  -th_l(t) < e(t) < th_u(t),  theta(t) = (th0 - thinf) exp(-a t) + thinf.

Paper log term, eq. (24)-(25):  r_c = -e' Qc C e,  C = diag(ln((th_u - e) / (th_l + e))).
Outside the envelope the logarithm is undefined; the argument's numerator and denominator are clipped
to ``CLIP_FRAC`` of the width (th_u + th_l) and every clip is counted (docs/method.md §2.4).

Two-sided barrier (docs/method.md §3), used by the corrected controller:
    b(e) = -ln(1 - e/th_u) - ln(1 + e/th_l) - e (1/th_u - 1/th_l)
b(0) = 0, b'(0) = 0, b'' = 1/(th_u - e)^2 + 1/(th_l + e)^2 > 0, so b >= 0 and b -> inf at both bounds.
    b'(e) = e / (th_u (th_u - e)) + e / (th_l (th_l + e))
Its normalised gradient beta(e) = b'(e) / b''(0) has slope 1 at e = 0 (units of e) and is the
envelope-enforcing feedback term of the controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from offboard.errors import ConfigError

CLIP_FRAC = 1e-3  # clip ln()/barrier arguments to this fraction of the envelope width inside the bound


class EnvelopeError(ConfigError):
    """An envelope value out of range; ``key`` names the field (the plan loader adds file and table)."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"envelope {key}: {message}")
        self.key = key
        self.message = message


@dataclass(frozen=True)
class Envelope:
    """One channel's envelope, eq. (3)-(5): -l_low th(t) < e < l_up th(t), th(t) = (th0 - thinf) exp(-a t)
    + thinf; th0, thinf in the channel's unit (m or m/s), a_per_s in 1/s. A plan's [envelope.<ch>] table
    has exactly these keys (offboard/config.py loads it into this class)."""

    l_low: float
    l_up: float
    th0: float
    thinf: float
    a_per_s: float

    def __post_init__(self) -> None:
        for name in ("l_low", "l_up", "th0", "thinf", "a_per_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise EnvelopeError(name, f"must be a finite number > 0, got {v}")
        if self.th0 < self.thinf:
            raise EnvelopeError("th0", f"must be >= thinf ({self.thinf}), got {self.th0}")

    def theta(self, t_s: float) -> float:
        return (self.th0 - self.thinf) * math.exp(-self.a_per_s * max(t_s, 0.0)) + self.thinf  # eq. (4)-(5)

    def bounds(self, t_s: float) -> tuple[float, float]:
        """(lower, upper) = (-th_l, th_u) at t_s."""
        th = self.theta(t_s)
        return -self.l_low * th, self.l_up * th


@dataclass(frozen=True)
class EnvelopeSet:
    """Per-channel envelopes as arrays (for vectorised evaluation)."""

    l_low: np.ndarray
    l_up: np.ndarray
    th0: np.ndarray
    thinf: np.ndarray
    a: np.ndarray

    @staticmethod
    def of(envs: list[Envelope] | tuple[Envelope, ...]) -> EnvelopeSet:
        return EnvelopeSet(
            np.array([e.l_low for e in envs]),
            np.array([e.l_up for e in envs]),
            np.array([e.th0 for e in envs]),
            np.array([e.thinf for e in envs]),
            np.array([e.a_per_s for e in envs]),
        )

    def theta(self, t_s: float | np.ndarray) -> np.ndarray:
        t = np.maximum(np.asarray(t_s, dtype=float), 0.0)
        if t.ndim:
            t = t[:, None]
        return (self.th0 - self.thinf) * np.exp(-self.a * t) + self.thinf  # eq. (4)-(5)

    def bounds(self, t_s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th = self.theta(t_s)
        return -self.l_low * th, self.l_up * th


def margin(e: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """min over channels of (distance to the nearer bound) / width; > 0 inside, < 0 outside."""
    return float(np.min(np.minimum(e - lower, upper - e) / (upper - lower)))


def margins(e: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Per-sample margins for arrays shaped (samples, channels)."""
    return np.min(np.minimum(e - lower, upper - e) / (upper - lower), axis=-1)


# --- the paper's log term -------------------------------------------------------------------------------


def paper_log_term(e: np.ndarray, th_l: np.ndarray, th_u: np.ndarray) -> tuple[np.ndarray, int]:
    """C_ii = ln((th_u - e) / (th_l + e)), eq. (25), with clipped arguments; returns (C diagonal, clips)."""
    floor = CLIP_FRAC * (th_u + th_l)
    num = th_u - e
    den = th_l + e
    clips = int(np.count_nonzero(num < floor) + np.count_nonzero(den < floor))
    return np.log(np.maximum(num, floor) / np.maximum(den, floor)), clips


def paper_r_c(
    e: np.ndarray, th_l: np.ndarray, th_u: np.ndarray, qc: np.ndarray
) -> tuple[float, np.ndarray, int]:
    """r_c = -e' Qc C e, eq. (24), Qc diagonal (given as a vector); returns (r_c, C diagonal, clips)."""
    c, clips = paper_log_term(e, th_l, th_u)
    return float(-np.sum(qc * c * e * e)), c, clips


# --- two-sided barrier ----------------------------------------------------------------------------------


def _clip_inside(e: float, th_l: float, th_u: float) -> tuple[float, int]:
    d = CLIP_FRAC * (th_u + th_l)
    if e > th_u - d:
        return th_u - d, 1
    if e < -th_l + d:
        return -th_l + d, 1
    return e, 0


def barrier(e: float, th_l: float, th_u: float) -> tuple[float, int]:
    """b(e) >= 0 (module docstring), with e clipped inside; returns (value, clips)."""
    e, c = _clip_inside(e, th_l, th_u)
    return -math.log1p(-e / th_u) - math.log1p(e / th_l) - e * (1.0 / th_u - 1.0 / th_l), c


def barrier_grad(e: float, th_l: float, th_u: float) -> tuple[float, int]:
    """b'(e) = e / (th_u (th_u - e)) + e / (th_l (th_l + e)), e clipped inside; returns (value, clips)."""
    e, c = _clip_inside(e, th_l, th_u)
    return e / (th_u * (th_u - e)) + e / (th_l * (th_l + e)), c


def barrier_feedback(e: float, th_l: float, th_u: float) -> tuple[float, int]:
    """beta(e) = b'(e) / b''(0): slope 1 at e = 0, -> +-inf at the bounds (clipped inside)."""
    g, c = barrier_grad(e, th_l, th_u)
    return g / (1.0 / (th_u * th_u) + 1.0 / (th_l * th_l)), c


def barrier_vec(e: np.ndarray, th_l: np.ndarray, th_u: np.ndarray) -> tuple[np.ndarray, int]:
    """Vectorised b(e) for arrays (any shape), e clipped inside; returns (values, clips)."""
    d = CLIP_FRAC * (th_u + th_l)
    ec = np.clip(e, -th_l + d, th_u - d)
    clips = int(np.count_nonzero(ec != e))
    return -np.log1p(-ec / th_u) - np.log1p(ec / th_l) - ec * (1.0 / th_u - 1.0 / th_l), clips
