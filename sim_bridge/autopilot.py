"""PURE PX4 stand-in: commander (modes, arming, offboard signal, failsafes, auto-disarm, land detector),
offboard setpoint handling, and the multicopter control cascade down to motor commands.

What it follows (PX4 1.16, see px4-offboard.md):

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

Simplified: the land detector takes the plant's ground contact as its "hit ground" cue (plus PX4's
low-thrust/no-motion rule); the offboard-loss fallbacks Altitude and Stabilized run as Position; auto modes
use a P position loop with PX4's speed limits instead of the jerk-limited trajectory generator; loop rates
are position 100 Hz, attitude 250 Hz, rate 500 Hz (PX4 runs the rate loop at the gyro rate, 400 Hz by
default).

Not emulated: manual control (POSCTL holds position as with centred sticks), missions, ALTCTL/STABILIZED/
MANUAL/ACRO (mode requests for them are refused), the hover-thrust estimator (MPC_THR_HOVER starts at the
airframe's true hover thrust instead), geofence, battery failsafes, GCS-loss actions, thrust-and-torque or
actuator offboard setpoints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import cast

import numpy as np

from sim_bridge import kernels as K
from sim_bridge.params import G_MPS2, Airframe, HomeConfig, Px4Params
from sim_bridge.plant import rotate_frd_to_ned

NAN = math.nan

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_SEVERITY
SEV_EMERGENCY, SEV_ALERT, SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 0, 1, 2, 3, 4, 5, 6
# MAV_LANDED_STATE
LANDED_UNDEFINED, ON_GROUND, IN_AIR, TAKEOFF, LANDING = 0, 1, 2, 3, 4
# MAV_STATE
STATE_UNINIT, STATE_STANDBY, STATE_ACTIVE, STATE_CRITICAL, STATE_TERMINATION = 0, 3, 4, 5, 8
# MAV_MODE_FLAG
FLAG_CUSTOM, FLAG_AUTO, FLAG_GUIDED, FLAG_STABILIZE, FLAG_MANUAL, FLAG_ARMED = 1, 4, 8, 16, 64, 128
# MAV_CMD
CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_LAND, CMD_NAV_TAKEOFF = 20, 21, 22
CMD_DO_SET_MODE, CMD_DO_FLIGHTTERMINATION, CMD_DO_REPOSITION = 176, 185, 192
CMD_COMPONENT_ARM_DISARM = 400
FORCE_MAGIC = 21196

# POSITION_TARGET_TYPEMASK
M_X, M_Y, M_Z, M_VX, M_VY, M_VZ, M_AX, M_AY, M_AZ = 1, 2, 4, 8, 16, 32, 64, 128, 256
M_FORCE, M_YAW, M_YAW_RATE = 512, 1024, 2048
FRAME_LOCAL_NED, FRAME_BODY_NED = 1, 8

# PX4 modes: name -> (main, sub, user-facing name)
MODES: dict[str, tuple[int, int, str]] = {
    "POSCTL": (3, 0, "Position"),
    "AUTO.TAKEOFF": (4, 2, "Takeoff"),
    "AUTO.LOITER": (4, 3, "Hold"),
    "AUTO.RTL": (4, 5, "Return"),
    "AUTO.LAND": (4, 6, "Land"),
    "OFFBOARD": (6, 0, "Offboard"),
}
# Modes PX4 has but this stand-in does not fly (requests are refused as "not available").
OTHER_PX4_MODES: dict[tuple[int, int], str] = {
    (1, 0): "Manual", (2, 0): "Altitude", (3, 1): "Orbit", (3, 2): "Position Slow", (4, 1): "Ready",
    (4, 4): "Mission", (4, 7): "Auto", (4, 8): "Follow Target", (4, 9): "Precision Land",
    (4, 10): "Vtol Takeoff", (5, 0): "Acro", (7, 0): "Stabilized", (8, 0): "Rattitude",
}
MODE_BY_MAIN_SUB: dict[tuple[int, int], str] = {(m, s): name for name, (m, s, _) in MODES.items()}


def custom_mode_of(mode: str) -> int:
    main, sub, _ = MODES[mode]
    return (sub << 24) | (main << 16)


def mode_of_custom(custom_mode: int) -> tuple[int, int]:
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


_AttSp = tuple[tuple[float, float, float, float] | None, tuple[float, float, float], float]


@dataclass(slots=True)
class Estimate:
    """The estimator output (vehicle_local_position + vehicle_attitude stand-in)."""

    t_s: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    valid: bool = True


@dataclass(slots=True)
class Setpoint:
    """trajectory_setpoint: NaN = unset."""

    pos: list[float] = field(default_factory=lambda: [NAN, NAN, NAN])
    vel: list[float] = field(default_factory=lambda: [NAN, NAN, NAN])
    acc: list[float] = field(default_factory=lambda: [NAN, NAN, NAN])
    yaw: float = NAN
    yawspeed: float = NAN


def _fin(v: float) -> bool:
    return math.isfinite(v)


def _lround(v: float) -> int:
    """C lroundf: halves away from zero (Python's round() goes to even)."""
    return int(math.copysign(math.floor(abs(v) + 0.5), v))


def _nan_if_inf(v: float) -> float:
    return v if math.isfinite(v) else NAN


def _quat_from_rot(r00: float, r01: float, r02: float, r10: float, r11: float, r12: float,
                   r20: float, r21: float, r22: float) -> tuple[float, float, float, float]:
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 0.5 / math.sqrt(tr + 1.0)
        return 0.25 / s, (r21 - r12) * s, (r02 - r20) * s, (r10 - r01) * s
    if r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        return (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    if r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        return (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
    return (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s


def _qmul(a: tuple[float, float, float, float], b: tuple[float, float, float, float]
          ) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def _qconj(q: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    return q[0], -q[1], -q[2], -q[3]


def _yaw(q: tuple[float, float, float, float]) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _body_z_ned(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    w, x, y, z = q
    return 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)


class Autopilot:
    """The PX4 stand-in. Driven by the simulation: :meth:`position_step` at the estimator rate,
    :meth:`attitude_step` and :meth:`rate_step` at their loop rates; commands and setpoints any time."""

    def __init__(self, params: Px4Params, airframe: Airframe, home: HomeConfig | None = None) -> None:
        self.params = params
        self.airframe = airframe
        self.home = home or HomeConfig()
        self.texts: list[tuple[int, str]] = []
        self.t_s = 0.0
        # commander
        self.armed = False
        self.user_mode = "AUTO.LOITER"  # boot mode (UserModeIntention)
        self._mode_after_disarm = "AUTO.LOITER"
        self.nav_state = "AUTO.LOITER"
        self.failsafe = False
        self.terminated = False
        self._arm_time_s = 0.0
        self.takeoff_time_s = 0.0  # when the land detector last saw the take-off (0 = not since arming)
        self._took_off_since_arm = False
        self._landed_since_s = 0.0
        # land detector
        self.landed = True
        self._landed_cond_since_s: float | None = 0.0
        # offboard
        self._ocm_t_s: float | None = None  # last offboard_control_mode
        self._ocm_kind = ""  # "position" | "velocity" | "acceleration" | "attitude" | "body_rate"
        self._att_sp: _AttSp | None = None  # SET_ATTITUDE_TARGET: (q or None, body rates, thrust)
        self.offboard_sp = Setpoint()
        self._offboard_sp_valid = False
        # takeoff handling: "disarmed", "spoolup", "ready", "rampup", "flight"
        self.takeoff_state = "disarmed"
        self._ramp_t_s = 0.0
        # auto-mode targets
        self._hold = [0.0, 0.0, 0.0]
        self._hold_yaw = 0.0
        self._takeoff_z = -2.5
        self._rtl_phase = ""
        self._rtl_climb_z = 0.0
        self._rtl_xy = (0.0, 0.0)
        self._prev_nav = ""
        # controller state; the attitude and rate loops' inputs, gains and state live in the float64 array
        # _c (layout kernels.C_*) that the compiled kernels run on (sync_inner() writes the inputs)
        self._c = np.zeros(K.C_SIZE)
        self._c[K.C_Q] = 1.0
        self._cm = cast("memoryview[float]", self._c.data)  # element access at half numpy's cost
        self.est = Estimate()
        self.sp = Setpoint()  # what the position controller ran last
        self.thrust_ned = (0.0, 0.0, 0.0)  # normalised thrust vector (z up is negative)
        self.q_sp = (1.0, 0.0, 0.0, 0.0)
        self.thrust_sp = 0.0  # collective 0..1
        self.yawspeed_sp = 0.0
        self._vel_int = [0.0, 0.0, 0.0]
        self._prev_vel: tuple[float, float, float] | None = None
        self._vel_dot = [0.0, 0.0, 0.0]
        self._pos_dt = -1.0
        self._vel_dot_k = 0.0
        self._cache_version = -1
        self._pv: dict[str, float] = {}
        self._read_params()
        self._enter_nav("AUTO.LOITER")

    # ------------------------------------------------------------------ params
    def _read_params(self) -> None:
        if self.params.version == self._cache_version:
            return
        self._cache_version = self.params.version
        self._pv = self.params.as_dict()
        p = self._pv
        d2r = math.pi / 180.0
        self.p_of_loss_s = p["COM_OF_LOSS_T"]
        self.p_obl_act = int(p["COM_OBL_RC_ACT"])
        self.p_hover = p["MPC_THR_HOVER"]
        self.p_thr_min = p["MPC_THR_MIN"]
        self.p_thr_max = p["MPC_THR_MAX"]
        self.p_thr_xy_marg = p["MPC_THR_XY_MARG"]
        self.p_tilt_air = p["MPC_TILTMAX_AIR"] * d2r
        self.p_tilt_lnd = p["MPC_TILTMAX_LND"] * d2r
        self.p_decouple = p["MPC_ACC_DECOUPLE"] >= 0.5
        self.p_pos_p = (p["MPC_XY_P"], p["MPC_XY_P"], p["MPC_Z_P"])
        self.p_vel_p = (p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_P_ACC"], p["MPC_Z_VEL_P_ACC"])
        self.p_vel_i = (p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_Z_VEL_I_ACC"])
        self.p_vel_d = (p["MPC_XY_VEL_D_ACC"], p["MPC_XY_VEL_D_ACC"], p["MPC_Z_VEL_D_ACC"])
        self.p_att_p = (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"])
        self.p_yaw_w = min(max(p["MC_YAW_WEIGHT"], 0.0), 1.0)
        self.p_rate_max = (p["MC_ROLLRATE_MAX"] * d2r, p["MC_PITCHRATE_MAX"] * d2r, p["MC_YAWRATE_MAX"] * d2r)
        self.p_rate_p = (p["MC_ROLLRATE_P"], p["MC_PITCHRATE_P"], p["MC_YAWRATE_P"])
        self.p_rate_i = (p["MC_ROLLRATE_I"], p["MC_PITCHRATE_I"], p["MC_YAWRATE_I"])
        self.p_rate_d = (p["MC_ROLLRATE_D"], p["MC_PITCHRATE_D"], 0.0)
        self.p_rate_ilim = (p["MC_RR_INT_LIM"], p["MC_PR_INT_LIM"], p["MC_YR_INT_LIM"])
        self.p_vlim = (p["MPC_XY_VEL_MAX"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"])
        self.p_auto_lim = (p["MPC_XY_CRUISE"], p["MPC_Z_V_AUTO_UP"], p["MPC_Z_V_AUTO_DN"])
        c = self._c
        c[K.C_ATT_P:K.C_ATT_P + 3] = self.p_att_p
        c[K.C_YAW_W] = self.p_yaw_w
        c[K.C_RATE_MAX:K.C_RATE_MAX + 3] = self.p_rate_max
        c[K.C_RATE_P:K.C_RATE_P + 3] = self.p_rate_p
        c[K.C_RATE_I:K.C_RATE_I + 3] = self.p_rate_i
        c[K.C_RATE_D:K.C_RATE_D + 2] = self.p_rate_d[:2]
        c[K.C_RATE_ILIM:K.C_RATE_ILIM + 3] = self.p_rate_ilim

    # ------------------------------------------------------------------ inner loops (compiled)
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
    def q(self) -> tuple[float, float, float, float]:
        """The attitude the controller last saw (position or attitude loop)."""
        c = self._cm
        return c[K.C_Q], c[K.C_Q + 1], c[K.C_Q + 2], c[K.C_Q + 3]

    @q.setter
    def q(self, q: tuple[float, float, float, float]) -> None:
        c = self._cm
        c[K.C_Q], c[K.C_Q + 1], c[K.C_Q + 2], c[K.C_Q + 3] = q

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

    # ------------------------------------------------------------------ helpers
    def _say(self, severity: int, text: str) -> None:
        self.texts.append((severity, text))

    def drain_texts(self) -> list[tuple[int, str]]:
        out, self.texts = self.texts, []
        return out

    def offboard_signal(self) -> bool:
        return self._ocm_t_s is not None and self.t_s - self._ocm_t_s <= self.p_of_loss_s

    def _yaw_now(self) -> float:
        return _yaw(self.q)

    def _mode_can_run(self, mode: str) -> tuple[bool, str]:
        if mode == "OFFBOARD":
            if not self.offboard_signal():
                return False, "No offboard signal"
            if self._ocm_kind in ("position", "velocity") and not self.est.valid:
                return False, "Navigation error: No valid position estimate"
            return True, ""
        if not self.est.valid:
            return False, "Navigation error: No valid position estimate"
        return True, ""

    def base_mode(self) -> int:
        base = FLAG_CUSTOM
        if self.armed:
            base |= FLAG_ARMED
        nav = self.nav_state
        if nav.startswith("AUTO."):
            base |= FLAG_AUTO | FLAG_GUIDED | FLAG_STABILIZE
        elif nav == "POSCTL":
            base |= FLAG_MANUAL | FLAG_STABILIZE
        elif nav == "OFFBOARD" and self._ocm_kind and self._ocm_kind != "body_rate":
            base |= FLAG_STABILIZE
        return base

    def custom_mode(self) -> int:
        return custom_mode_of(self.nav_state)

    def system_status(self) -> int:
        if self.terminated:
            return STATE_TERMINATION
        if self.armed:
            return STATE_CRITICAL if self.failsafe else STATE_ACTIVE
        ok, _ = self._can_arm()
        return STATE_STANDBY if ok else STATE_UNINIT

    def landed_state(self) -> int:
        if self.landed:
            return ON_GROUND
        if self.nav_state == "AUTO.TAKEOFF":
            return TAKEOFF
        if self.nav_state == "AUTO.LAND" or (self.nav_state == "AUTO.RTL" and self._rtl_phase == "land"):
            return LANDING
        return IN_AIR

    # ------------------------------------------------------------------ commands
    def command(self, command: int, p: tuple[float, ...]) -> int:
        """Run a vehicle command (COMMAND_LONG/INT after routing). Returns MAV_RESULT; texts queued."""
        self._read_params()
        if command == CMD_DO_SET_MODE:
            return self._cmd_set_mode(p[0], p[1], p[2])
        if command == CMD_COMPONENT_ARM_DISARM:
            return self._cmd_arm(p[0], p[1])
        if command == CMD_NAV_TAKEOFF:
            return self._cmd_takeoff(p[6])
        if command == CMD_NAV_LAND:
            self._set_user_mode("AUTO.LAND")
            self._say(SEV_INFO, "Landing at current position")
            return ACCEPTED
        if command == CMD_NAV_RETURN_TO_LAUNCH:
            return self._request_mode("AUTO.RTL")
        if command == CMD_DO_REPOSITION:
            return self._cmd_reposition(p)
        if command == CMD_DO_FLIGHTTERMINATION:
            if p[0] > 0.5:
                self.terminated = True
                self._disarm("flight termination")
                self._say(SEV_CRITICAL, "Flight termination active")
            return ACCEPTED
        return UNSUPPORTED

    def _cmd_set_mode(self, base: float, main: float, sub: float) -> int:
        b = int(base) if _fin(base) else 0
        if not b & FLAG_CUSTOM:
            self._say(SEV_CRITICAL, "Unsupported base mode")
            return TEMPORARILY_REJECTED
        mi = int(main) if _fin(main) else 0
        si = int(sub) if _fin(sub) else 0
        if mi != 4:
            si = 0 if (mi, si) not in OTHER_PX4_MODES else si
        mode = MODE_BY_MAIN_SUB.get((mi, si))
        if mode is None:
            other = OTHER_PX4_MODES.get((mi, si))
            if other is None:
                self._say(SEV_CRITICAL, "Unsupported main mode" if mi != 4 else "Unsupported auto mode")
            else:
                self._say(SEV_CRITICAL, f"Switching to {other} is currently not available")
            return TEMPORARILY_REJECTED
        return self._request_mode(mode)

    def _request_mode(self, mode: str) -> int:
        if self.armed and mode != "AUTO.LAND":
            ok, _why = self._mode_can_run(mode)
            if not ok:
                self._say(SEV_CRITICAL, f"Switching to {MODES[mode][2]} is currently not available")
                return TEMPORARILY_REJECTED
        self._set_user_mode(mode)
        return ACCEPTED

    def _set_user_mode(self, mode: str) -> None:
        self.user_mode = mode
        if mode not in _MODES_PREVENTING_ARMING:
            # UserModeIntention: after disarming, the last mode that allows arming comes back
            self._mode_after_disarm = mode
        self._update_nav()

    def _can_arm(self) -> tuple[bool, str]:
        mode = self.user_mode
        if self.terminated:
            return False, "Flight termination active"
        if mode in _MODES_PREVENTING_ARMING:
            return False, "Mode not suitable for arming"
        ok, why = self._mode_can_run(mode)
        if not ok:
            return False, why
        return True, ""

    def _cmd_arm(self, p1: float, p2: float) -> int:
        if not _fin(p1):
            self._say(SEV_CRITICAL, "Unsupported ARM_DISARM param")
            return UNSUPPORTED
        action = _lround(p1)
        forced = _fin(p2) and _lround(p2) == FORCE_MAGIC
        if action == 1:
            if self.armed:
                return ACCEPTED
            ok, why = self._can_arm()
            if not ok:
                # One line naming the failing check. (PX4 1.14+ sends it as a health report plus
                # "Arming denied: Resolve system health failures first"; the one-line form is kept because
                # the flight side quotes it.)
                self._say(SEV_CRITICAL, f"Arming denied: {why}")
                return TEMPORARILY_REJECTED
            self._arm()
            return ACCEPTED
        if action == 0:
            if not self.armed:
                return ACCEPTED
            if not self.landed and not forced:
                self._say(SEV_CRITICAL, "Disarming denied: not landed")
                return TEMPORARILY_REJECTED
            self._disarm("command")
            return ACCEPTED
        self._say(SEV_CRITICAL, "Unsupported ARM_DISARM param")
        return UNSUPPORTED

    def _cmd_takeoff(self, alt_amsl_m: float) -> int:
        if not self.est.valid:
            self._say(SEV_CRITICAL, "Takeoff denied! No valid local position")
            return TEMPORARILY_REJECTED
        if _fin(alt_amsl_m):
            z = -(alt_amsl_m - self.home.alt_amsl_m) + self.home.start_ned_m[2]
        else:
            z = self.est.z - self._pv["MIS_TAKEOFF_ALT"]
            self._say(SEV_INFO, "Using default takeoff altitude: "
                      f"{self._pv['MIS_TAKEOFF_ALT']:.2f} m")
        if self.armed:
            ok, _ = self._mode_can_run("AUTO.TAKEOFF")
            if not ok:
                self._say(SEV_CRITICAL, "Switching to Takeoff is currently not available")
                return TEMPORARILY_REJECTED
        self._takeoff_z = min(z, self.est.z)
        self._prev_nav = ""  # re-enter: take the new target
        self._set_user_mode("AUTO.TAKEOFF")
        return ACCEPTED

    def _cmd_reposition(self, p: tuple[float, ...]) -> int:
        lat, lon, alt = p[4], p[5], p[6]
        n, e = self._hold[0], self._hold[1]
        if _fin(lat) and _fin(lon):
            n, e = self.home_local_from_global(lat, lon)
        z = self._hold[2]
        if _fin(alt):
            z = -(alt - self.home.alt_amsl_m) + self.home.start_ned_m[2]
        if self.landed:
            self._say(SEV_CRITICAL, "Reposition denied: vehicle landed")
            return TEMPORARILY_REJECTED
        result = self._request_mode("AUTO.LOITER")
        if result == ACCEPTED:
            self._hold = [n, e, z]
            if _fin(p[3]):
                self._hold_yaw = p[3]
        return result

    def home_local_from_global(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        r_earth = 6371000.0
        dlat = math.radians(lat_deg - self.home.lat_deg)
        dlon = math.radians(lon_deg - self.home.lon_deg)
        return (dlat * r_earth + self.home.start_ned_m[0],
                dlon * r_earth * math.cos(math.radians(self.home.lat_deg)) + self.home.start_ned_m[1])

    def _arm(self) -> None:
        self.armed = True
        self._arm_time_s = self.t_s
        self.takeoff_time_s = 0.0
        self._took_off_since_arm = False
        self.takeoff_state = "spoolup"
        self._landed_since_s = self.t_s
        self._reset_integrals()
        self._say(SEV_INFO, "Armed by external command")

    @property
    def arm_time_s(self) -> float:
        return self._arm_time_s

    def _disarm(self, why: str) -> None:
        if not self.armed:
            return
        self.armed = False
        self.takeoff_state = "disarmed"
        self.failsafe = False
        self._reset_integrals()
        self._say(SEV_INFO, f"Disarmed by {why}")
        self.user_mode = self._mode_after_disarm  # UserModeIntention::onDisarm
        self._update_nav()

    def _reset_integrals(self) -> None:
        self._vel_int = [0.0, 0.0, 0.0]
        c = self._cm
        c[K.C_RATE_INT] = c[K.C_RATE_INT + 1] = c[K.C_RATE_INT + 2] = 0.0

    # ------------------------------------------------------------------ setpoints
    def set_position_target(self, frame: int, type_mask: int, pos: tuple[float, float, float],
                            vel: tuple[float, float, float], acc: tuple[float, float, float],
                            yaw: float, yaw_rate: float) -> None:
        """SET_POSITION_TARGET_LOCAL_NED as mavlink_receiver handles it (target checks done by caller)."""
        if frame not in (FRAME_LOCAL_NED, FRAME_BODY_NED):
            self._say(SEV_ERROR, f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {frame} unsupported")
            return
        m = int(type_mask)
        sp = Setpoint()
        if frame == FRAME_LOCAL_NED:
            sp.pos = [NAN if m & M_X else pos[0], NAN if m & M_Y else pos[1], NAN if m & M_Z else pos[2]]
            sp.vel = [NAN if m & M_VX else vel[0], NAN if m & M_VY else vel[1], NAN if m & M_VZ else vel[2]]
            sp.acc = [NAN if m & M_AX else acc[0], NAN if m & M_AY else acc[1], NAN if m & M_AZ else acc[2]]
        else:
            if not m & (M_VX | M_VY | M_VZ):
                psi = self._yaw_now()
                c, s = math.cos(psi), math.sin(psi)
                sp.vel = [c * vel[0] - s * vel[1], s * vel[0] + c * vel[1], vel[2]]
            if not m & (M_AX | M_AY | M_AZ):
                sp.acc = list(rotate_frd_to_ned(self.q, (acc[0], acc[1], acc[2])))
        if m & M_FORCE and any(not math.isnan(a) for a in sp.acc):
            self._say(SEV_ERROR, "SET_POSITION_TARGET_LOCAL_NED force not supported")
            return
        sp.yaw = NAN if m & M_YAW else yaw
        sp.yawspeed = NAN if m & M_YAW_RATE else yaw_rate
        has_pos = any(not math.isnan(v) for v in sp.pos)
        has_vel = any(not math.isnan(v) for v in sp.vel)
        has_acc = any(not math.isnan(v) for v in sp.acc)
        if not (has_pos or has_vel or has_acc):
            self._say(SEV_ERROR, "SET_POSITION_TARGET_LOCAL_NED invalid")
            return
        # offboard_control_mode: published for every valid message, in any mode (the proof of life)
        self._ocm_t_s = self.t_s
        self._ocm_kind = "position" if has_pos else "velocity" if has_vel else "acceleration"
        # infinities are kept out of the controller; an axis with nothing finite makes it invalid
        sp.pos = [_nan_if_inf(v) for v in sp.pos]
        sp.vel = [_nan_if_inf(v) for v in sp.vel]
        sp.acc = [_nan_if_inf(v) for v in sp.acc]
        sp.yaw = _nan_if_inf(sp.yaw)
        sp.yawspeed = _nan_if_inf(sp.yawspeed)
        if self.nav_state == "OFFBOARD" or self.user_mode == "OFFBOARD":
            # trajectory_setpoint is published only while OFFBOARD runs
            self.offboard_sp = sp
            self._offboard_sp_valid = _setpoint_valid(sp)
            self._att_sp = None

    def set_attitude_target(self, type_mask: int, q: tuple[float, float, float, float],
                            rates: tuple[float, float, float], thrust: float) -> None:
        """SET_ATTITUDE_TARGET (handle_message_set_attitude_target): attitude (bit 128 clear) as a
        quaternion LOCAL_NED -> BODY_FRD, or body rates when roll and pitch rates are not ignored;
        thrust 0..1 is the collective."""
        m = int(type_mask)
        use_att = not m & 128
        use_rates = not (m & 1 or m & 2)
        if not (use_att or use_rates):
            return
        if not math.isfinite(thrust):
            return
        qq: tuple[float, float, float, float] | None = None
        if use_att:
            n = math.sqrt(sum(c * c for c in q)) if all(math.isfinite(c) for c in q) else 0.0
            if n < 0.5:
                return
            qq = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
        r = tuple(c if math.isfinite(c) else 0.0 for c in rates)
        if m & 4:
            r = (r[0], r[1], 0.0)
        self._ocm_t_s = self.t_s
        self._ocm_kind = "attitude" if use_att else "body_rate"
        if self.nav_state == "OFFBOARD" or self.user_mode == "OFFBOARD":
            self._att_sp = (qq, (r[0], r[1], r[2]), min(max(thrust, 0.0), 1.0))

    # ------------------------------------------------------------------ commander
    def _update_nav(self) -> None:
        """Decide the nav_state from the user intention and the failsafe conditions."""
        nav = self.user_mode
        failsafe = False
        if self.armed and self.user_mode == "OFFBOARD" and not self.offboard_signal():
            failsafe = True
            nav = self._offboard_fallback()
        if failsafe and not self.failsafe:
            # failsafe/framework.cpp notifyUser: the STATUSTEXT part (the detail goes out as an EVENT)
            self._say(SEV_CRITICAL, "Failsafe activated")
        self.failsafe = failsafe
        if nav == "DISARM":
            self._disarm("failsafe")
            nav = self.user_mode
        elif nav == "TERMINATE":
            self.terminated = True
            self._disarm("flight termination")
            nav = self.user_mode
        if nav != self.nav_state or self._prev_nav == "":
            self._enter_nav(nav)

    def _offboard_fallback(self) -> str:
        act = self.p_obl_act
        # 1 Altitude and 2 Stabilized are not emulated; PX4's chain walks down from them to ... they are
        # shown as Position here (documented limitation).
        return {0: "POSCTL", 1: "POSCTL", 2: "POSCTL", 3: "AUTO.RTL", 4: "AUTO.LAND", 5: "AUTO.LOITER",
                6: "TERMINATE", 7: "DISARM"}.get(act, "POSCTL")

    def _enter_nav(self, nav: str) -> None:
        self.nav_state = nav
        self._prev_nav = nav
        e = self.est
        if nav in ("AUTO.LOITER", "POSCTL") or nav == "AUTO.LAND":
            self._hold = [e.x, e.y, e.z]
            self._hold_yaw = self._yaw_now()
        elif nav == "AUTO.TAKEOFF":
            self._hold = [e.x, e.y, self._takeoff_z]
            self._hold_yaw = self._yaw_now()
        elif nav == "AUTO.RTL":
            self._rtl_phase = "climb"
            self._hold_yaw = self._yaw_now()
        elif nav == "OFFBOARD":
            pass

    def _land_detector(self, ground_contact: bool) -> None:
        """MC land detector stand-in: landed after LNDMC_TRIG_TIME of (resting on the ground, or low
        thrust with no vertical/horizontal movement); in air as soon as that stops holding."""
        p = self._pv
        e = self.est
        low_thrust = self.thrust_sp <= self.p_thr_min + (self.p_hover - self.p_thr_min) * 0.3
        still = abs(e.vz) < p["LNDMC_Z_VEL_MAX"] and math.hypot(e.vx, e.vy) < p["LNDMC_XY_VEL_MAX"]
        cond = ground_contact or (low_thrust and still and self.takeoff_state != "flight")
        if cond:
            if self._landed_cond_since_s is None:
                self._landed_cond_since_s = self.t_s
            if not self.landed and self.t_s - self._landed_cond_since_s >= p["LNDMC_TRIG_TIME"]:
                self.landed = True
                self._landed_since_s = self.t_s
        else:
            self._landed_cond_since_s = None
            if self.landed:
                self.landed = False
                if self.armed:
                    self._took_off_since_arm = True
                    self.takeoff_time_s = self.t_s

    def _auto_disarm(self) -> None:
        if not (self.armed and self.landed):
            return
        p = self._pv
        if self._took_off_since_arm:
            t_land = p["COM_DISARM_LAND"]
            if t_land > 0.0 and self.t_s - self._landed_since_s >= t_land:
                self._disarm("auto disarm on land")
        else:
            t_pre = p["COM_DISARM_PRFLT"]
            if t_pre > 0.0 and self.t_s - self._arm_time_s >= p["COM_SPOOLUP_TIME"] + t_pre:
                self._disarm("auto preflight disarming")

    # ------------------------------------------------------------------ position loop
    def position_step(self, t_s: float, dt: float, est: Estimate, q: tuple[float, float, float, float],
                      ground_contact: bool) -> None:
        """Commander + position control at the estimator rate."""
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
        self._takeoff_handling(dt, want_takeoff)
        if self.takeoff_state in ("spoolup", "ready") or (self.takeoff_state == "flight" and self.landed
                                                          and not want_takeoff):
            # not flying yet: idle, no corrections, no integrator windup
            self._reset_integrals()
            self.sp = sp
            self.thrust_ned = (0.0, 0.0, 0.0)
            self.thrust_sp = 0.0
            psi = self._yaw_now()
            self.q_sp = (math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2))
            self.yawspeed_sp = 0.0
            return
        if self.takeoff_state == "rampup":
            # the climb-rate limit ramps up over MPC_TKO_RAMP_T (it only acts on velocity setpoints)
            ramp = min(1.0, self._ramp_t_s / max(self._pv["MPC_TKO_RAMP_T"], 1e-3))
            vlim = (vlim[0], max(ramp * vlim[1], 0.1), vlim[2])
        self.sp = sp
        self._position_control(sp, dt, vlim)
        self._thrust_to_attitude(sp)

    def _mode_setpoint(self, dt: float) -> tuple[Setpoint, bool, tuple[float, float, float]]:
        """The setpoint of the running mode, whether it asks to take off, and (xy, up, down) limits."""
        p = self._pv
        e = self.est
        nav = self.nav_state
        vlim = self.p_vlim
        auto_lim = self.p_auto_lim
        want = False
        if nav == "OFFBOARD":
            # the setpoint as received (never modified downstream); PX4's failsafe setpoint for invalid
            # input: stop (zero velocity), keep heading
            sp = self.offboard_sp if self._offboard_sp_valid else _FAILSAFE_SP
            z, vz, az = sp.pos[2], sp.vel[2], sp.acc[2]
            # NaN compares False: an unset field never asks for takeoff
            want = z < e.z or vz < 0.0 or az < 0.0
            return sp, want, vlim
        sp = Setpoint()
        if nav in ("AUTO.LOITER", "POSCTL"):
            sp.pos = list(self._hold)
            sp.yaw = self._hold_yaw
            vlim = auto_lim
        elif nav == "AUTO.TAKEOFF":
            sp.pos = list(self._hold)
            sp.yaw = self._hold_yaw
            vlim = (auto_lim[0], p["MPC_TKO_SPEED"], auto_lim[2])
            want = True
            if not self.landed and abs(e.z - self._hold[2]) <= p["NAV_MC_ALT_RAD"]:
                self._say(SEV_INFO, "Takeoff complete, holding")
                self._set_user_mode("AUTO.LOITER")  # COM_TAKEOFF_ACT = 0: Hold
                self._hold = [self._hold[0], self._hold[1], self._takeoff_z]
        elif nav == "AUTO.LAND":
            sp.pos = [self._hold[0], self._hold[1], NAN]
            agl = self.home.start_ned_m[2] - e.z
            vz = p["MPC_LAND_SPEED"] if agl < p["MPC_LAND_ALT1"] else p["MPC_Z_V_AUTO_DN"]
            sp.vel = [NAN, NAN, vz]
            sp.yaw = self._hold_yaw
            vlim = auto_lim
        elif nav == "AUTO.RTL":
            sp, vlim = self._rtl_setpoint(auto_lim)
        return sp, want, vlim

    def _rtl_setpoint(self, auto_lim: tuple[float, float, float]) -> tuple[Setpoint, tuple[float, float,
                                                                                           float]]:
        p = self._pv
        e = self.est
        hx, hy, hz = self.home.start_ned_m
        rtl_z = hz - p["RTL_RETURN_ALT"]
        sp = Setpoint()
        sp.yaw = self._hold_yaw
        if self._rtl_phase == "climb":
            self._rtl_climb_z = min(rtl_z, e.z)
            self._rtl_xy = (e.x, e.y)
            self._rtl_phase = "climbing"
        if self._rtl_phase == "climbing":
            sp.pos = [self._rtl_xy[0], self._rtl_xy[1], self._rtl_climb_z]
            if abs(e.z - self._rtl_climb_z) <= p["NAV_MC_ALT_RAD"]:
                self._rtl_phase = "return"
        if self._rtl_phase == "return":
            sp.pos = [hx, hy, self._rtl_climb_z]
            if math.hypot(e.x - hx, e.y - hy) <= p["NAV_ACC_RAD"] * 0.5:
                self._rtl_phase = "land"
                self._say(SEV_INFO, "RTL: land at home")
        if self._rtl_phase == "land":
            sp.pos = [hx, hy, NAN]
            agl = hz - e.z
            sp.vel = [NAN, NAN, p["MPC_LAND_SPEED"] if agl < p["MPC_LAND_ALT1"] else p["MPC_Z_V_AUTO_DN"]]
        return sp, auto_lim

    def _takeoff_handling(self, dt: float, want_takeoff: bool) -> None:
        st = self.takeoff_state
        if st == "spoolup" and self.t_s - self._arm_time_s >= self._pv["COM_SPOOLUP_TIME"]:
            st = "ready"
        if st == "ready" and want_takeoff:
            st = "rampup"
            self._ramp_t_s = 0.0
        if st == "rampup":
            self._ramp_t_s += dt
            if self._ramp_t_s >= self._pv["MPC_TKO_RAMP_T"]:
                st = "flight"
        if st == "flight" and self.landed and not want_takeoff:
            st = "ready"
        if st == "ready" and not self.landed:
            st = "flight"  # airborne (e.g. armed in the air)
        self.takeoff_state = st

    def _position_control(self, sp: Setpoint, dt: float, vlim: tuple[float, float, float]) -> None:
        """PositionControl::update: position P -> velocity PID -> acceleration -> thrust vector.
        Setpoints hold NaN (unset) or finite values only, so ``x == x`` tests "set". Unrolled per axis."""
        e = self.est
        x, y, z, vx, vy, vz = e.x, e.y, e.z, e.vx, e.vy, e.vz
        # velocity derivative for the D term (filtered finite difference of the estimate)
        vd = self._vel_dot
        pv = self._prev_vel
        if pv is not None and dt > 0.0:
            if dt != self._pos_dt:
                self._pos_dt = dt
                self._vel_dot_k = 1.0 - math.exp(-dt * 2.0 * math.pi * 5.0)
            k = self._vel_dot_k
            inv = 1.0 / dt
            vd[0] += k * ((vx - pv[0]) * inv - vd[0])
            vd[1] += k * ((vy - pv[1]) * inv - vd[1])
            vd[2] += k * ((vz - pv[2]) * inv - vd[2])
        self._prev_vel = (vx, vy, vz)
        # _positionControl: vel_sp = (pos_sp - pos) * P + vel_sp (feed-forward where set)
        px_, py_, pz_ = sp.pos
        svx, svy, svz = sp.vel
        kpx, kpy, kpz = self.p_pos_p
        if px_ == px_:
            svx = (px_ - x) * kpx + (svx if svx == svx else 0.0)
        if py_ == py_:
            svy = (py_ - y) * kpy + (svy if svy == svy else 0.0)
        if pz_ == pz_:
            svz = (pz_ - z) * kpz + (svz if svz == svz else 0.0)
        # velocity limits (only where a velocity exists)
        if svx == svx and svy == svy:
            n = math.hypot(svx, svy)
            if n > vlim[0] > 0.0:
                svx *= vlim[0] / n
                svy *= vlim[0] / n
        if svz == svz:
            svz = -vlim[1] if svz < -vlim[1] else vlim[2] if svz > vlim[2] else svz
        # _velocityControl: acc_sp = P e_v + I - D v_dot + feed-forward acceleration
        ax, ay, az = sp.acc
        kvx, kvy, kvz = self.p_vel_p
        kdx, kdy, kdz = self.p_vel_d
        vi = self._vel_int
        ex = svx - vx
        ey = svy - vy
        ez = svz - vz
        if svx == svx:
            ax = ex * kvx + vi[0] - vd[0] * kdx + (ax if ax == ax else 0.0)
        if svy == svy:
            ay = ey * kvy + vi[1] - vd[1] * kdy + (ay if ay == ay else 0.0)
        if svz == svz:
            az = ez * kvz + vi[2] - vd[2] * kdz + (az if az == az else 0.0)
        acc_sp = [ax if ax == ax else 0.0, ay if ay == ay else 0.0, az if az == az else 0.0]
        thr = self._acceleration_control(acc_sp)
        # integrators (PX4: anti-windup on z when the thrust saturates in the error direction)
        kix, kiy, kiz = self.p_vel_i
        if svx == svx:
            v = vi[0] + ex * kix * dt
            vi[0] = -5.0 if v < -5.0 else 5.0 if v > 5.0 else v
        if svy == svy:
            v = vi[1] + ey * kiy * dt
            vi[1] = -5.0 if v < -5.0 else 5.0 if v > 5.0 else v
        if svz == svz:
            if (thr[2] >= -self.p_thr_min * 1.0001 and ez > 0.0) or (
                    -thr[2] >= self.p_thr_max * 0.9999 and ez < 0.0):
                ez = 0.0
            v = vi[2] + ez * kiz * dt
            vi[2] = -G_MPS2 if v < -G_MPS2 else G_MPS2 if v > G_MPS2 else v
        self.thrust_ned = thr
        self.acc_sp = acc_sp
        self.vel_sp = [svx, svy, svz]

    def _acceleration_control(self, acc: list[float]) -> tuple[float, float, float]:
        """PositionControl::_accelerationControl + thrust limiting. acc: NED, gravity excluded."""
        hover = self.p_hover
        z_specific = -G_MPS2
        if not self.p_decouple:
            z_specific += acc[2]
        bx, by, bz = -acc[0], -acc[1], -z_specific
        n = math.sqrt(bx * bx + by * by + bz * bz)
        bx, by, bz = bx / n, by / n, bz / n
        # limitTilt(body_z, world_z, tilt_max)
        tilt_max = self.p_tilt_air if not self.landed else self.p_tilt_lnd
        cos_t = bz
        if cos_t < math.cos(tilt_max):
            h = math.hypot(bx, by)
            if h < 1e-9:
                bx, by = 0.0, 0.0
            else:
                s = math.sin(tilt_max) / h
                bx, by = bx * s, by * s
            bz = math.cos(tilt_max)
        collective = acc[2] * (hover / G_MPS2) - hover
        collective /= bz  # dot(body_z, world_z)
        collective = min(collective, -self.p_thr_min)
        tx, ty, tz = bx * collective, by * collective, bz * collective
        # PositionControl::_velocityControl's saturation (it runs for acceleration-only setpoints too):
        # vertical first while keeping a horizontal margin (MPC_THR_XY_MARG), then what is left horizontally
        thr_max = self.p_thr_max
        xy = math.hypot(tx, ty)
        allocated_xy = min(xy, self.p_thr_xy_marg)
        tz = max(tz, -math.sqrt(max(thr_max * thr_max - allocated_xy * allocated_xy, 0.0)))
        xy_max_sq = thr_max * thr_max - tz * tz
        if xy * xy > xy_max_sq:
            s = math.sqrt(max(xy_max_sq, 0.0)) / xy
            tx, ty = tx * s, ty * s
        return tx, ty, tz

    def _thrust_to_attitude(self, sp: Setpoint) -> None:
        """ControlMath::thrustToAttitude: body z along -thrust, heading from the yaw setpoint."""
        tx, ty, tz = self.thrust_ned
        mag = math.sqrt(tx * tx + ty * ty + tz * tz)
        yaw_now = self._yaw_now()
        yaw_sp = sp.yaw if _fin(sp.yaw) else yaw_now
        self.yawspeed_sp = sp.yawspeed if _fin(sp.yawspeed) else 0.0
        if mag > 1e-6:
            zx, zy, zz = -tx / mag, -ty / mag, -tz / mag
        else:
            zx, zy, zz = 0.0, 0.0, 1.0
        # y_C = (-sin yaw, cos yaw, 0); body_x = y_C x body_z
        yc = (-math.sin(yaw_sp), math.cos(yaw_sp), 0.0)
        xx = yc[1] * zz - yc[2] * zy
        xy_ = yc[2] * zx - yc[0] * zz
        xz = yc[0] * zy - yc[1] * zx
        if zz < 0.0:
            xx, xy_, xz = -xx, -xy_, -xz
        n = math.sqrt(xx * xx + xy_ * xy_ + xz * xz)
        if n < 1e-9:
            xx, xy_, xz = 0.0, 0.0, 1.0
            n = 1.0
        xx, xy_, xz = xx / n, xy_ / n, xz / n
        yx = zy * xz - zz * xy_
        yy = zz * xx - zx * xz
        yz = zx * xy_ - zy * xx
        self.q_sp = _quat_from_rot(xx, yx, zx, xy_, yy, zy, xz, yz, zz)
        self.thrust_sp = mag

    # ------------------------------------------------------------------ attitude loop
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


_FAILSAFE_SP = Setpoint(vel=[0.0, 0.0, 0.0])
_MODES_PREVENTING_ARMING = ("AUTO.LAND", "AUTO.RTL")


def _setpoint_valid(sp: Setpoint) -> bool:
    """PositionControl::_inputValid: every axis needs a finite setpoint; x/y come in pairs."""
    for i in range(3):
        if not (_fin(sp.pos[i]) or _fin(sp.vel[i]) or _fin(sp.acc[i])):
            return False
    return all(_fin(v[0]) == _fin(v[1]) for v in (sp.pos, sp.vel, sp.acc))
