"""PURE state of the PX4 stand-in shared by its modules (commander, navigator, position control,
attitude/rate control, setpoint receiver), and the few helpers all of them use."""

from __future__ import annotations

import math
from typing import cast

import numpy as np

from sim_bridge import kernels as K
from sim_bridge.autopilot.defs import AttSp, Estimate, Setpoint
from sim_bridge.autopilot.parameters import ParameterCache
from sim_bridge.frames import Quat, yaw_of
from sim_bridge.params import Airframe, HomeConfig, Px4Params


class AutopilotState(ParameterCache):
    """Every field of the autopilot; the modules are mixins over it."""

    acc_sp: list[float]  # what the velocity loop asked for last (NED, gravity excluded) [m/s^2]
    vel_sp: list[float]  # what the position loop asked for last (NED) [m/s]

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
        self.arming_refusal = ""  # why the last arming was refused (PX4 sends it as an EVENT)
        self.takeoff_time_s = 0.0  # when the land detector last saw the take-off (0 = not since arming)
        self._took_off_since_arm = False
        self._landed_since_s = 0.0
        # land detector
        self.landed = True
        self._landed_cond_since_s: float | None = 0.0
        # offboard
        self._ocm_t_s: float | None = None  # last offboard_control_mode
        self._ocm_kind = ""  # "position" | "velocity" | "acceleration" | "attitude" | "body_rate"
        self._att_sp: AttSp | None = None  # SET_ATTITUDE_TARGET: (q or None, body rates, thrust)
        self.offboard_sp = Setpoint()
        self._offboard_sp_valid = False
        # takeoff handling: "disarmed", "spoolup", "ready", "rampup", "flight"
        self.takeoff_state = "disarmed"
        self._ramp_t_s = 0.0
        # the tilt limit mc_pos_control applies: MPC_TILTMAX_LND until the take-off state is flight, then
        # MPC_TILTMAX_AIR, slewed at TILT_LIMIT_SLEW_RADPS (nan: not set yet, starts at the target)
        self.tilt_limit_rad = math.nan
        # auto-mode targets
        self._hold = [0.0, 0.0, 0.0]
        self._hold_yaw = 0.0
        self._takeoff_z = -2.5
        self._rtl_phase = ""
        self._rtl_climb_z = 0.0
        self._rtl_xy = (0.0, 0.0)
        self._prev_nav = ""
        # low-battery failsafe (docs/faults.md battery=T): when the battery went critical, and the mode
        # the user had chosen then (a mode change after it is a user takeover)
        self._bat_fs_s: float | None = None
        self._bat_fs_mode = ""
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

    @property
    def q(self) -> Quat:
        """The attitude the controller last saw (position or attitude loop)."""
        c = self._cm
        return c[K.C_Q], c[K.C_Q + 1], c[K.C_Q + 2], c[K.C_Q + 3]

    @q.setter
    def q(self, q: Quat) -> None:
        c = self._cm
        c[K.C_Q], c[K.C_Q + 1], c[K.C_Q + 2], c[K.C_Q + 3] = q

    def _yaw_now(self) -> float:
        return yaw_of(self.q)

    def _say(self, severity: int, text: str) -> None:
        self.texts.append((severity, text))

    def drain_texts(self) -> list[tuple[int, str]]:
        out, self.texts = self.texts, []
        return out

    def _reset_integrals(self) -> None:
        self._vel_int = [0.0, 0.0, 0.0]
        c = self._cm
        c[K.C_RATE_INT] = c[K.C_RATE_INT + 1] = c[K.C_RATE_INT + 2] = 0.0
