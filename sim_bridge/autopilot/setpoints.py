"""PURE offboard setpoint reception (PX4 mavlink_receiver's SET_POSITION_TARGET_LOCAL_NED and
SET_ATTITUDE_TARGET handlers): the proof-of-life offboard_control_mode for every valid message, in any
mode, and the trajectory setpoint only while OFFBOARD runs."""

from __future__ import annotations

import math

from sim_bridge.autopilot.defs import (
    FRAME_BODY_NED,
    FRAME_LOCAL_NED,
    M_AX,
    M_AY,
    M_AZ,
    M_FORCE,
    M_VX,
    M_VY,
    M_VZ,
    M_X,
    M_Y,
    M_YAW,
    M_YAW_RATE,
    M_Z,
    NAN,
    SEV_ERROR,
    Setpoint,
    nan_if_inf,
    setpoint_valid,
)
from sim_bridge.autopilot.state import AutopilotState
from sim_bridge.frames import rotate_frd_to_ned, rotate_yaw


class SetpointReceiver(AutopilotState):
    def set_position_target(
        self,
        frame: int,
        type_mask: int,
        pos: tuple[float, float, float],
        vel: tuple[float, float, float],
        acc: tuple[float, float, float],
        yaw: float,
        yaw_rate: float,
    ) -> None:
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
                sp.vel = list(rotate_yaw(self._yaw_now(), (vel[0], vel[1], vel[2])))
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
        sp.pos = [nan_if_inf(v) for v in sp.pos]
        sp.vel = [nan_if_inf(v) for v in sp.vel]
        sp.acc = [nan_if_inf(v) for v in sp.acc]
        sp.yaw = nan_if_inf(sp.yaw)
        sp.yawspeed = nan_if_inf(sp.yawspeed)
        if self.nav_state == "OFFBOARD" or self.user_mode == "OFFBOARD":
            # trajectory_setpoint is published only while OFFBOARD runs
            self.offboard_sp = sp
            self._offboard_sp_valid = setpoint_valid(sp)
            self._att_sp = None

    def set_attitude_target(
        self,
        type_mask: int,
        q: tuple[float, float, float, float],
        rates: tuple[float, float, float],
        thrust: float,
    ) -> None:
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
