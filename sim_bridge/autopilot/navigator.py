"""PURE navigator stand-in (PX4 navigator): what the auto modes and Position fly -- Hold and Position
hold where they were entered, Takeoff climbs to its target, Land descends as FlightTaskAuto does
(MPC_LAND_ALT1/2/3, MPC_LAND_SPEED, MPC_LAND_CRWL), Return climbs, flies home and lands -- and, in
OFFBOARD, the received setpoint. A P position loop with PX4's auto speed limits stands in for the
jerk-limited trajectory generator."""

from __future__ import annotations

import math

from sim_bridge.autopilot.defs import FAILSAFE_SP, NAN, SEV_INFO, Setpoint
from sim_bridge.autopilot.state import AutopilotState


class Navigator(AutopilotState):
    takeoff_done = False  # set when Takeoff reached its altitude; the commander acts on it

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
            sp = self.offboard_sp if self._offboard_sp_valid else FAILSAFE_SP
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
                self.takeoff_done = True  # the commander switches to COM_TAKEOFF_ACT (0 = Hold)
        elif nav == "AUTO.LAND":
            sp.pos = [self._hold[0], self._hold[1], NAN]
            sp.vel = [NAN, NAN, self._land_speed()]
            sp.yaw = self._hold_yaw
            vlim = auto_lim
        elif nav == "AUTO.RTL":
            sp, vlim = self._rtl_setpoint(auto_lim)
        return sp, want, vlim

    def _rtl_setpoint(
        self, auto_lim: tuple[float, float, float]
    ) -> tuple[Setpoint, tuple[float, float, float]]:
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
            sp.vel = [NAN, NAN, self._land_speed()]
        return sp, auto_lim

    def _land_speed(self) -> float:
        """FlightTaskAuto::_getLandSpeed: MPC_Z_V_AUTO_DN above MPC_LAND_ALT1, down to MPC_LAND_SPEED at
        MPC_LAND_ALT2 (linear in between), at most MPC_LAND_CRWL below MPC_LAND_ALT3 [m/s, down]."""
        p = self._pv
        agl = self._dist_to_ground()
        lo, hi = p["MPC_LAND_ALT2"], p["MPC_LAND_ALT1"]
        v_lo, v_hi = p["MPC_LAND_SPEED"], p["MPC_Z_V_AUTO_DN"]
        if agl <= lo or hi <= lo:
            speed = v_lo if agl <= hi else v_hi
        elif agl >= hi:
            speed = v_hi
        else:
            speed = v_lo + (v_hi - v_lo) * (agl - lo) / (hi - lo)
        if agl < p["MPC_LAND_ALT3"]:
            speed = min(speed, p["MPC_LAND_CRWL"])
        return speed

    def _dist_to_ground(self) -> float:
        """Height above ground [m]: the range finder's (Estimate.dist_bottom_m, as SIH's distance sensor
        gives it), else the estimate's height over the start point."""
        d = self.est.dist_bottom_m
        return d if d == d else self.home.start_ned_m[2] - self.est.z
