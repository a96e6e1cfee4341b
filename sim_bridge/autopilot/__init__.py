"""PURE PX4 stand-in, split like PX4's modules: commander (modes, arming, offboard signal, failsafes,
auto-disarm, land detector), offboard setpoint handling, and the multicopter control cascade down to motor
commands.

What it follows (PX4 1.16, see docs/px4.md):

* modes OFFBOARD, POSCTL, AUTO.LOITER (boot mode), AUTO.TAKEOFF, AUTO.LAND, AUTO.RTL; a user-intended mode
  and the nav_state that runs (they differ during a failsafe); every mode change accepted while disarmed;
  while armed only modes that can run;
* arming refused in modes that cannot arm (Land, Return), in OFFBOARD without a signal; disarm refused in
  the air unless forced (21196); auto-disarm COM_DISARM_LAND after landing, COM_SPOOLUP_TIME +
  COM_DISARM_PRFLT when it never took off;
* offboard signal = a valid SET_POSITION_TARGET_LOCAL_NED newer than COM_OF_LOSS_T (received in any mode);
  on loss while armed in OFFBOARD the COM_OBL_RC_ACT fallback runs, and OFFBOARD resumes when the signal
  comes back (ClearCondition::WhenConditionClears);
* setpoints position > velocity > acceleration, the lower levels as feed-forward (PositionControl);
  acceleration -> thrust direction and collective thrust as ``_accelerationControl`` (hover thrust, tilt
  limit, MPC_ACC_DECOUPLE); takeoff from the ground only when the setpoint asks to go up;
* thrust vector + yaw -> attitude setpoint (``thrustToAttitude``), attitude P with yaw weighting
  (``AttitudeControl``), rate PID (``RateControl``), quad-X allocation with desaturation, motor commands.
  The attitude P, rate PID and mixer run compiled (``kernels.attitude_update``, ``kernels.rate_update``)
  on the float64 array ``Autopilot._c``; :meth:`Autopilot.sync_inner` copies their inputs into it.

Modules: ``defs`` (enums, modes, records), ``parameters``, ``state`` (the shared fields), ``commander``
(modes, arming, offboard signal, failsafes, land detector, auto-disarm), ``navigator`` (takeoff, land, hold,
return), ``position_control``, ``attitude_rate`` (attitude and rate control + mixer), ``setpoints`` (offboard
setpoint reception); :class:`Autopilot` composes them and runs the position tick.

Simplified: the land detector takes the plant's ground contact as its "hit ground" cue (plus PX4's
low-thrust/no-motion rule); the offboard-loss fallbacks Altitude and Stabilized run as Position; auto modes
use a P position loop with PX4's speed limits instead of the jerk-limited trajectory generator; loop rates
are position 125 Hz, attitude 250 Hz, rate 250 Hz (what PX4 1.16 SIH runs, ``uorb top``).

Not emulated: manual control (POSCTL holds position as with centred sticks), missions, ALTCTL/STABILIZED/
MANUAL/ACRO (mode requests for them are refused), the hover-thrust estimator (MPC_THR_HOVER starts at the
airframe's true hover thrust instead), geofence, battery failsafes, GCS-loss actions, thrust-and-torque or
actuator offboard setpoints.
"""

from __future__ import annotations

from sim_bridge.autopilot.attitude_rate import AttitudeRateControl
from sim_bridge.autopilot.commander import Commander
from sim_bridge.autopilot.defs import (
    ACCEPTED,
    CMD_DO_SET_MODE,
    DENIED,
    FAILED,
    MODES,
    SEV_CRITICAL,
    SEV_ERROR,
    SEV_INFO,
    SEV_WARNING,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    Estimate,
    Setpoint,
    custom_mode_of,
    mode_of_custom,
)
from sim_bridge.autopilot.position_control import PositionControl
from sim_bridge.autopilot.setpoints import SetpointReceiver
from sim_bridge.frames import Quat, qconj, qmul, quat_of_yaw
from sim_bridge.params import Airframe, HomeConfig, Px4Params

__all__ = [
    "ACCEPTED",
    "CMD_DO_SET_MODE",
    "DENIED",
    "FAILED",
    "MODES",
    "SEV_CRITICAL",
    "SEV_ERROR",
    "SEV_INFO",
    "SEV_WARNING",
    "TEMPORARILY_REJECTED",
    "UNSUPPORTED",
    "Autopilot",
    "Estimate",
    "Setpoint",
    "custom_mode_of",
    "mode_of_custom",
]


class Autopilot(Commander, PositionControl, AttitudeRateControl, SetpointReceiver):
    """The PX4 stand-in. Driven by the simulation: :meth:`position_step` at the estimator rate,
    :meth:`attitude_step` and :meth:`rate_step` at their loop rates; commands and setpoints any time."""

    def __init__(self, params: Px4Params, airframe: Airframe, home: HomeConfig | None = None) -> None:
        super().__init__(params, airframe, home)
        self._read_params()
        self._enter_nav("AUTO.LOITER")

    def position_step(
        self, t_s: float, dt: float, est: Estimate, q: Quat, ground_contact: bool, q_err: Quat | None = None
    ) -> None:
        """Commander + position control at the estimator rate. ``q`` is the true attitude; ``q_err`` the
        attitude estimate's error (estimate = q_err * q), if any: PX4 controls its estimated attitude, so
        the attitude setpoint it reaches in truth is q_err^-1 * q_sp (sim_bridge/estimator.py)."""
        if q_err is None:
            self._position_tick(t_s, dt, est, q, ground_contact)
            return
        self._position_tick(t_s, dt, est, qmul(q_err, q), ground_contact)
        self.q_sp = qmul(qconj(q_err), self.q_sp)
        self.q = q  # the compiled attitude loop compares the true attitude with that setpoint

    def _position_tick(self, t_s: float, dt: float, est: Estimate, q: Quat, ground_contact: bool) -> None:
        self.t_s = t_s
        self.est = est
        self.q = q
        self._read_params()
        self._update_nav()
        self._land_detector(ground_contact)
        self._auto_disarm()
        if not self.armed:
            self.thrust_sp = 0.0
            self.thrust_ned = (0.0, 0.0, 0.0)
            self.q_sp = q
            self._reset_integrals()
            return
        if self.nav_state == "OFFBOARD" and self._att_sp is not None:
            # attitude / body-rate offboard: mc_pos_control is off, the thrust goes straight through
            q_d, _, thrust = self._att_sp
            if self.takeoff_state in ("spoolup",):
                self._takeoff_handling(dt, False)
                thrust = 0.0
            else:
                self.takeoff_state = "flight"
            self.q_sp = q_d if q_d is not None else q
            self.thrust_sp = thrust
            self.thrust_ned = (0.0, 0.0, -thrust)
            self.yawspeed_sp = 0.0
            return
        sp, want_takeoff, vlim = self._mode_setpoint(dt)
        if self.takeoff_done:
            self._on_takeoff_done()
        self._takeoff_handling(dt, want_takeoff)
        self._slew_tilt_limit(dt)
        if self.takeoff_state in ("spoolup", "ready") or (
            self.takeoff_state == "flight" and self.landed and not want_takeoff
        ):
            # not flying yet: idle, no corrections, no integrator windup
            self._reset_integrals()
            self.sp = sp
            self.thrust_ned = (0.0, 0.0, 0.0)
            self.thrust_sp = 0.0
            psi = self._yaw_now()
            self.q_sp = quat_of_yaw(psi)
            self.yawspeed_sp = 0.0
            return
        if self.takeoff_state == "rampup":
            # the climb-rate limit ramps up over MPC_TKO_RAMP_T (it only acts on velocity setpoints)
            ramp = min(1.0, self._ramp_t_s / max(self._pv["MPC_TKO_RAMP_T"], 1e-3))
            vlim = (vlim[0], max(ramp * vlim[1], 0.1), vlim[2])
        self.sp = sp
        self._position_control(sp, dt, vlim)
        self._thrust_to_attitude(sp)
