"""PURE attitude and rate control + mixer (PX4 mc_att_control, mc_rate_control, control allocation).
The loops run compiled (``kernels.attitude_update``, ``kernels.rate_update``) on the float64 array
``_c``; :meth:`AttitudeRateControl.sync_inner` copies their inputs into it."""

from __future__ import annotations

from sim_bridge import kernels as K
from sim_bridge.autopilot.state import AutopilotState


class AttitudeRateControl(AutopilotState):
    def sync_inner(self) -> None:
        """Write what the attitude and rate loops read from the commander and the position loop into _c
        (called before every compiled step: commands may have changed it)."""
        c = self._cm
        c[K.C_ARMED] = 1.0 if self.armed else 0.0
        c[K.C_TERMINATED] = 1.0 if self.terminated else 0.0
        att = self._att_sp
        if att is not None and att[0] is None and self.nav_state == "OFFBOARD":
            c[K.C_BODY_RATE] = 1.0
            c[K.C_BR], c[K.C_BR + 1], c[K.C_BR + 2] = att[1]
        else:
            c[K.C_BODY_RATE] = 0.0
        c[K.C_QSP], c[K.C_QSP + 1], c[K.C_QSP + 2], c[K.C_QSP + 3] = self.q_sp
        c[K.C_YAWSPEED] = self.yawspeed_sp
        c[K.C_THRUST] = self.thrust_sp
        st = self.takeoff_state
        c[K.C_INTEG] = 1.0 if st == "flight" or st == "rampup" else 0.0

    @property
    def rates(self) -> tuple[float, float, float]:
        """The body rates the rate loop last saw [rad/s]."""
        c = self._cm
        return c[K.C_RATES], c[K.C_RATES + 1], c[K.C_RATES + 2]

    @property
    def rate_sp(self) -> tuple[float, float, float]:
        c = self._cm
        return c[K.C_RATE_SP], c[K.C_RATE_SP + 1], c[K.C_RATE_SP + 2]

    @property
    def torque_sp(self) -> tuple[float, float, float]:
        c = self._cm
        return c[K.C_TORQUE], c[K.C_TORQUE + 1], c[K.C_TORQUE + 2]

    @property
    def motors(self) -> tuple[float, float, float, float]:
        c = self._cm
        return c[K.C_MOTORS], c[K.C_MOTORS + 1], c[K.C_MOTORS + 2], c[K.C_MOTORS + 3]

    def attitude_step(self, q: tuple[float, float, float, float]) -> None:
        """AttitudeControl::update: reduced attitude first, yaw weighted by MC_YAW_WEIGHT (compiled:
        kernels.attitude_update)."""
        self.q = q
        self.sync_inner()
        K.attitude_update(self._c)

    # ------------------------------------------------------------------ rate loop + mixer
    def rate_step(self, dt: float, rates: tuple[float, float, float]) -> tuple[float, float, float, float]:
        """RateControl (PID, D on the filtered measured angular acceleration, PX4's i-factor and
        integrator limit) and the quad-X allocation (compiled: kernels.rate_update)."""
        c = self._cm
        c[K.C_RATES], c[K.C_RATES + 1], c[K.C_RATES + 2] = rates
        self.sync_inner()
        K.rate_update(self._c, dt)
        return self.motors
