"""The ``px4`` variant: PX4's own position controller flies the reference (pure).

Nothing is computed here but the tracking error and its envelope: the step returns the reference itself
as a position + velocity + acceleration setpoint (``pos_sp_ned_m``, ``vel_sp_ned_mps`` and the reference
acceleration as the feed-forward, gravity excluded), which the runner sends as one
SET_POSITION_TARGET_LOCAL_NED with only yaw and yaw rate ignored (docs/px4.md §5). PX4's mc_pos_control
then closes the loop with its own gains (MPC_XY_P, MPC_XY_VEL_*_ACC, ...) and limits. This is what a user
who does not fly our controller would do, so every comparison we publish includes it.

The error, envelope and margin are computed exactly as for the other variants (eq. (2)-(5)), so the runner,
the log and the review measure PX4's controller the same way.
"""

from __future__ import annotations

import math

import numpy as np

from offboard.control.config import PositionControllerConfig
from offboard.control.envelope import Envelope, EnvelopeSet, margin
from offboard.control.output import NonFiniteHold, StepOutput, finite_inputs
from offboard.trajectory import RefSample


class Px4PositionController:
    """Contract 2 px4: the reference as PX4's position setpoint; PX4 does the control."""

    variant = "px4"

    def __init__(self, cfg: PositionControllerConfig) -> None:
        self.cfg = cfg
        self._env = EnvelopeSet.of(list(cfg.envelopes))
        self._t0 = math.nan
        self._t_prev = math.nan
        self._hold = NonFiniteHold()

    def reset(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> None:
        self._t0 = self._t_prev = float(t_s)
        self._hold = NonFiniteHold()  # never replay a previous flight's setpoint

    def restart_envelope(self, t_s: float) -> None:
        self._t0 = float(t_s)

    def set_usde_k(self, usde_k_s: float) -> None:
        """No take-off USDE constant here (the controller's own, if any, stays)."""

    def set_envelopes(self, envelopes: tuple[Envelope, ...]) -> None:
        self._env = EnvelopeSet.of(list(envelopes))

    def step(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> StepOutput:
        t_s = float(t_s)
        if not finite_inputs(t_s, p_ned_m.tolist(), v_ned_mps.tolist(), ref):
            return self._hold.output(t_s, self._t_prev)
        if self._t0 != self._t0:  # not reset yet
            self.reset(t_s, p_ned_m, v_ned_mps, ref)
        self._t_prev = t_s
        e = np.concatenate([p_ned_m - ref.p_ned_m, v_ned_mps - ref.v_ned_mps])  # eq. (2)
        lower, upper = self._env.bounds(t_s - self._t0)  # eq. (3)-(5)
        m = margin(e, lower, upper)
        a_ff = np.array(ref.a_ned_mps2, dtype=float)
        z3 = np.zeros(3)
        result = StepOutput(
            accel_sp_ned_mps2=a_ff,
            accel_raw_ned_mps2=a_ff.copy(),
            u_d_mps2=z3,
            u_star_mps2=z3.copy(),
            e_p_m=e[:3],
            e_v_mps=e[3:],
            lower=lower,
            upper=upper,
            margin=m,
            inside=m > 0.0,
            saturated=False,  # PX4 limits its own output; we cannot see it here
            delta_hat_mps2=z3.copy(),
            weights=np.zeros(0),
            lambda_min_N=math.nan,
            clip_count=0,
            cost_rate=float(e @ e),  # PX4 minimises nothing we know of: e'Qe with Q = I, as for pid
            pos_sp_ned_m=np.array(ref.p_ned_m, dtype=float),
            vel_sp_ned_mps=np.array(ref.v_ned_mps, dtype=float),
        )
        self._hold.last = result
        return result
