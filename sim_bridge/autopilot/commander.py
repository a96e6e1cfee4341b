"""PURE commander stand-in (PX4 commander + land detector): modes and the user intention, arming and
disarming, the offboard signal and its loss failsafe, auto-disarm, the land detector, and what the
HEARTBEAT reports (base_mode, custom_mode, system_status, landed state)."""

from __future__ import annotations

import math

from sim_bridge.autopilot.defs import (
    ACCEPTED,
    ARMING_DENIED_TEXT,
    CMD_COMPONENT_ARM_DISARM,
    CMD_DO_FLIGHTTERMINATION,
    CMD_DO_REPOSITION,
    CMD_DO_SET_MODE,
    CMD_NAV_LAND,
    CMD_NAV_RETURN_TO_LAUNCH,
    CMD_NAV_TAKEOFF,
    EVENT,
    FLAG_ARMED,
    FLAG_AUTO,
    FLAG_CUSTOM,
    FLAG_GUIDED,
    FLAG_MANUAL,
    FLAG_STABILIZE,
    FORCE_MAGIC,
    IN_AIR,
    LANDING,
    MODE_BY_MAIN_SUB,
    MODES,
    MODES_NEEDING_MANUAL_CONTROL,
    MODES_PREVENTING_ARMING,
    ON_GROUND,
    OTHER_PX4_MODES,
    SEV_CRITICAL,
    SEV_INFO,
    STATE_ACTIVE,
    STATE_CRITICAL,
    STATE_STANDBY,
    STATE_TERMINATION,
    STATE_UNINIT,
    TAKEOFF,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    custom_mode_of,
    fin,
    lround,
)
from sim_bridge.autopilot.navigator import Navigator

# Low-battery failsafe (docs/faults.md): PX4 SITL sets COM_LOW_BAT_ACT = 3 (Return at the critical level,
# Land at the emergency level); a failsafe action waits COM_FAIL_ACT_T = 5 s in Hold first (docs/px4.md §6).
COM_FAIL_ACT_T_S = 5.0
DESCENT_VZ_MPS = 0.1  # a velocity setpoint down faster than this: descending (land detector)


class Commander(Navigator):
    def battery_critical(self) -> None:
        """The battery reached its critical level (BAT_CRIT_THR): Hold for COM_FAIL_ACT_T, then Return,
        unless the user switches mode (a takeover ends the failsafe)."""
        if self._bat_fs_s is None:
            self._bat_fs_s = self.t_s
            self._bat_fs_mode = self.user_mode
            self._say(SEV_CRITICAL, "Critical battery level!")
        self._update_nav()

    def _battery_nav(self) -> str | None:
        if self._bat_fs_s is None or not self.armed or self.user_mode != self._bat_fs_mode:
            return None
        return "AUTO.LOITER" if self.t_s - self._bat_fs_s < COM_FAIL_ACT_T_S else "AUTO.RTL"

    def offboard_signal(self) -> bool:
        return self._ocm_t_s is not None and self.t_s - self._ocm_t_s <= self.p_of_loss_s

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
            self._say(SEV_INFO, "Landing at current position" + EVENT)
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
        b = int(base) if fin(base) else 0
        if not b & FLAG_CUSTOM:
            self._say(SEV_CRITICAL, "Unsupported base mode")
            return TEMPORARILY_REJECTED
        mi = int(main) if fin(main) else 0
        si = int(sub) if fin(sub) else 0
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
        if mode not in MODES_PREVENTING_ARMING:
            # UserModeIntention: after disarming, the last mode that allows arming comes back
            self._mode_after_disarm = mode
        self._update_nav()

    def _can_arm(self) -> tuple[bool, str]:
        mode = self.user_mode
        if self.terminated:
            return False, "Flight termination active"
        if mode in MODES_PREVENTING_ARMING:
            return False, "Mode not suitable for arming"
        if mode in MODES_NEEDING_MANUAL_CONTROL:
            return False, "No manual control input"  # sim_bridge has none (SITL without a joystick)
        ok, why = self._mode_can_run(mode)
        if not ok:
            return False, why
        return True, ""

    def _cmd_arm(self, p1: float, p2: float) -> int:
        if not fin(p1):
            self._say(SEV_CRITICAL, "Unsupported ARM_DISARM param")
            return UNSUPPORTED
        action = lround(p1)
        forced = fin(p2) and lround(p2) == FORCE_MAGIC
        if action == 1:
            if self.armed:
                return ACCEPTED
            ok, why = self._can_arm()
            if not ok:
                # PX4 1.16 names the failing check only in an EVENT (not emulated; kept here as
                # arming_refusal) and sends this one STATUSTEXT for every refusal (measured on SIH)
                self.arming_refusal = why
                self._say(SEV_CRITICAL, ARMING_DENIED_TEXT)
                return TEMPORARILY_REJECTED
            self._arm()
            return ACCEPTED
        if action == 0:
            if not self.armed:
                return ACCEPTED
            if not self.landed and not forced:
                self._say(SEV_CRITICAL, "Disarming denied: not landed")
                return TEMPORARILY_REJECTED
            self._disarm("external command")
            return ACCEPTED
        self._say(SEV_CRITICAL, "Unsupported ARM_DISARM param")
        return UNSUPPORTED

    def _cmd_takeoff(self, alt_amsl_m: float) -> int:
        if not self.est.valid:
            self._say(SEV_CRITICAL, "Takeoff denied! No valid local position")
            return TEMPORARILY_REJECTED
        if fin(alt_amsl_m):
            z = -(alt_amsl_m - self.home.alt_amsl_m) + self.home.start_ned_m[2]
        else:
            z = self.est.z - self._pv["MIS_TAKEOFF_ALT"]
            self._say(SEV_INFO, f"Using default takeoff altitude: {self._pv['MIS_TAKEOFF_ALT']:.2f} m")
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
        if fin(lat) and fin(lon):
            n, e = self.home_local_from_global(lat, lon)
        z = self._hold[2]
        if fin(alt):
            z = -(alt - self.home.alt_amsl_m) + self.home.start_ned_m[2]
        if self.landed:
            self._say(SEV_CRITICAL, "Reposition denied: vehicle landed")
            return TEMPORARILY_REJECTED
        result = self._request_mode("AUTO.LOITER")
        if result == ACCEPTED:
            self._hold = [n, e, z]
            if fin(p[3]):
                self._hold_yaw = p[3]
        return result

    def home_local_from_global(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        r_earth = 6371000.0
        dlat = math.radians(lat_deg - self.home.lat_deg)
        dlon = math.radians(lon_deg - self.home.lon_deg)
        return (
            dlat * r_earth + self.home.start_ned_m[0],
            dlon * r_earth * math.cos(math.radians(self.home.lat_deg)) + self.home.start_ned_m[1],
        )

    def _arm(self) -> None:
        self.armed = True
        self._arm_time_s = self.t_s
        self.takeoff_time_s = 0.0
        self._took_off_since_arm = False
        self.takeoff_state = "spoolup"
        self._landed_since_s = self.t_s
        self._reset_integrals()
        self._say(SEV_INFO, "Armed by external command" + EVENT)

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
        self._say(SEV_INFO, f"Disarmed by {why}" + EVENT)
        self.user_mode = self._mode_after_disarm  # UserModeIntention::onDisarm
        self._update_nav()

    def _update_nav(self) -> None:
        """Decide the nav_state from the user intention and the failsafe conditions."""
        nav = self.user_mode
        failsafe = False
        if self.armed and self.user_mode == "OFFBOARD" and not self.offboard_signal():
            failsafe = True
            nav = self._offboard_fallback()
        bat = self._battery_nav()
        if bat is not None:  # the more severe action wins (failsafe framework)
            failsafe = True
            nav = bat
        if failsafe and not self.failsafe:
            # failsafe/framework.cpp notifyUser: the STATUSTEXT part (the detail goes out as an EVENT)
            self._say(SEV_CRITICAL, "Failsafe activated" + EVENT)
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
        return {
            0: "POSCTL",
            1: "POSCTL",
            2: "POSCTL",
            3: "AUTO.RTL",
            4: "AUTO.LAND",
            5: "AUTO.LOITER",
            6: "TERMINATE",
            7: "DISARM",
        }.get(act, "POSCTL")

    def _land_detector(self, ground_contact: bool) -> None:
        """MC land detector stand-in: landed once (resting on the ground with low thrust or while descending,
        or low thrust with no vertical/horizontal movement) has held through PX4's three stages -- ground
        contact and maybe-landed (LNDMC_TRIG_TIME / 3 each), then landed (LNDMC_TRIG_TIME); in air as soon
        as it stops holding. Like PX4's, it is not landed on the ground with thrust above the low-thrust
        level and no descent commanded (a vehicle pressed onto the ground during its take-off ramp), and
        it is landed at PX4's maybe-landed thrust without movement (a touchdown in wind, where the ground
        contact comes and goes)."""
        p = self._pv
        e = self.est
        low_thrust = self.thrust_sp <= self.p_thr_min + (self.p_hover - self.p_thr_min) * 0.3
        still = abs(e.vz) < p["LNDMC_Z_VEL_MAX"] and math.hypot(e.vx, e.vy) < p["LNDMC_XY_VEL_MAX"]
        descending = self.sp.vel[2] > DESCENT_VZ_MPS  # False for NaN (no velocity setpoint)
        # PX4's maybe-landed throttle: 10 % of the range between MPC_THR_MIN and hover, in any take-off state
        min_thrust = self.thrust_sp <= self.p_thr_min + (self.p_hover - self.p_thr_min) * 0.1
        cond = (
            (ground_contact and (low_thrust or descending))
            or (low_thrust and still and self.takeoff_state != "flight")
            or (min_thrust and still)
        )
        if cond:
            if self._landed_cond_since_s is None:
                self._landed_cond_since_s = self.t_s
            trigger_s = p["LNDMC_TRIG_TIME"] * (1.0 + 2.0 / 3.0)
            if not self.landed and self.t_s - self._landed_cond_since_s >= trigger_s:
                self.landed = True
                self._landed_since_s = self.t_s
                if self.armed:
                    self._say(SEV_INFO, "Landing detected" + EVENT)
        else:
            self._landed_cond_since_s = None
            if self.landed:
                self.landed = False
                if self.armed:
                    self._took_off_since_arm = True
                    self.takeoff_time_s = self.t_s
                    self._say(SEV_INFO, "Takeoff detected" + EVENT)

    def _auto_disarm(self) -> None:
        if not (self.armed and self.landed):
            return
        p = self._pv
        if self._took_off_since_arm:
            t_land = p["COM_DISARM_LAND"]
            if t_land > 0.0 and self.t_s - self._landed_since_s >= t_land:
                self._disarm("landing")
        else:
            t_pre = p["COM_DISARM_PRFLT"]
            if t_pre > 0.0 and self.t_s - self._arm_time_s >= p["COM_SPOOLUP_TIME"] + t_pre:
                self._disarm("auto preflight disarming")

    def _on_takeoff_done(self) -> None:
        """Takeoff reached its altitude: COM_TAKEOFF_ACT = 0, Hold at the takeoff altitude."""
        self.takeoff_done = False
        self._set_user_mode("AUTO.LOITER")
        self._hold = [self._hold[0], self._hold[1], self._takeoff_z]
