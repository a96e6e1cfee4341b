"""Velocity made consistent with position: a complementary filter on the vehicle's estimate (pure).

Why: the controller trusts the reported velocity for its inner loop, and an estimator whose velocity is
biased against its own position (PX4 v1.16 SIH's EKF2 reads vz near -0.2 m/s in a steady hover, see
docs/px4.md) makes a velocity loop hold that bias, so the position settles where K_p e_p cancels it:
0.2 m off in z at K_p = 1 1/s. The position is the better-anchored signal (GPS, baro), so per axis the
filter estimates the velocity's slowly varying bias b from the drift between the dead-reckoned velocity and
the reported position, and the controller gets v + b:

    (V1)  b+ = b + a ((p - p_prev) / h - v - b),     a = 1 - exp(-h / tau_s)
    (V2)  v_c = v + b

a first-order low-pass (time constant tau_s) of the difference between the position's rate of change and
the reported velocity, so a constant bias is removed with time constant tau_s and a consistent estimate
leaves b near zero (its noise: the position noise differenced, then low-passed). On PX4 SIH this form
with tau_s = 0.5 s halved the tracking error against the estimate (figure-8 rms 0.07/0.16/0.09 m ->
0.03/0.05/0.02 m, docs/benchmarks.md "Real PX4"); a second-order observer of the position with the bias
as its integral state, tried too, left about twice that. b is bounded to +-B_MAX_MPS (an EKF position
reset is not a velocity), and a gap in the samples longer than GAP_S keeps b and restarts the difference.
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
        b = self._b
        if 0.0 < h <= GAP_S:
            a = 1.0 - math.exp(-h / self.tau_s)  # (V1)
            x = self._x
            for i in range(3):
                b[i] = min(B_MAX_MPS, max(-B_MAX_MPS, b[i] + a * ((p[i] - x[i]) / h - v[i] - b[i])))
        if not h <= 0.0:  # (time not advancing: keep the previous sample as the difference's base)
            self._x = [float(c) for c in p]
            self._t_prev = t_s
        return np.array([v[i] + b[i] for i in range(3)])  # (V2)
