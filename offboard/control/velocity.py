"""Velocity made consistent with position: a complementary filter on the vehicle's estimate (pure).

Why: the controller trusts the reported velocity for its inner loop, and an estimator whose velocity is
biased against its own position (PX4 v1.16 SIH's EKF2 reads vz near -0.2 m/s in a steady hover, see
docs/px4.md) makes a velocity loop hold that bias, so the position settles where K_p e_p cancels it:
0.2 m off in z at K_p = 1 1/s. The position is the better-anchored signal (GPS, baro), so per axis the
filter estimates the velocity's slowly varying bias b from the drift between the dead-reckoned velocity and
the reported position, and the controller gets v + b:

    (V1)  x_hat+ = x_hat + (v + b) h + k1 (p - x_hat - (v + b) h)
    (V2)  b+     = b + k2 (p - x_hat - (v + b) h)
    (V3)  k1 = 1 - exp(-2 zeta omega h),   k2 = omega^2 h        (omega = 1 / tau_s, zeta = 1)

a second-order observer of the position with the bias as its integral state: a constant bias is removed
with time constant about tau_s, position noise reaches b through a second-order low-pass (for 1 cm of
white noise at 50 Hz and tau_s = 0.5 s, about 2-3 mm/s). With a consistent estimate b stays near zero and
v + b is v. b is bounded to +-B_MAX_MPS (an EKF position reset is not a velocity), and a gap in the
samples longer than GAP_S re-anchors x_hat on p and keeps b.
"""

from __future__ import annotations

import math

import numpy as np

B_MAX_MPS = 1.0  # the bias the filter may correct, per axis
GAP_S = 0.2  # longer without a sample: re-anchor the position on the next one


class VelocityConsistency:
    """Per NED axis: v_c = v + b, b the estimated bias of the reported velocity against the position."""

    def __init__(self, tau_s: float) -> None:
        if not (math.isfinite(tau_s) and tau_s > 0.0):
            raise ValueError(f"velocity consistency time constant must be a finite number > 0 s, got {tau_s}")
        self.tau_s = float(tau_s)
        self._omega = 1.0 / self.tau_s
        self._t_prev = math.nan
        self._x = [0.0, 0.0, 0.0]
        self._b = [0.0, 0.0, 0.0]

    @property
    def bias_mps(self) -> np.ndarray:
        return np.array(self._b)

    def update(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray) -> np.ndarray:
        """The corrected velocity for this sample; a non-finite input passes through unchanged (the
        controller's own guard handles it) and leaves the filter as it was."""
        p = p_ned_m.tolist()
        v = v_ned_mps.tolist()
        if not math.isfinite(t_s + sum(p) + sum(v)):
            return v_ned_mps
        h = t_s - self._t_prev  # NaN before the first sample
        x, b = self._x, self._b
        if not 0.0 < h <= GAP_S:  # first sample, a gap, or time not advancing: anchor on p
            if h != h or h > GAP_S:
                self._x = [float(c) for c in p]
            self._t_prev = t_s if h != h or h > 0.0 else self._t_prev
            return np.array([v[i] + b[i] for i in range(3)])
        om = self._omega
        k1 = 1.0 - math.exp(-2.0 * om * h)  # (V3), zeta = 1
        k2 = om * om * h
        for i in range(3):
            pred = x[i] + (v[i] + b[i]) * h  # (V1) dead reckoning
            innov = p[i] - pred
            x[i] = pred + k1 * innov  # (V1)
            b[i] = min(B_MAX_MPS, max(-B_MAX_MPS, b[i] + k2 * innov))  # (V2), bounded
        self._t_prev = t_s
        return np.array([v[i] + b[i] for i in range(3)])
