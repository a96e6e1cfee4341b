"""PURE multicopter position control (PX4 mc_pos_control: PositionControl, ControlMath) and its takeoff
handling: setpoints position > velocity > acceleration, the lower levels as feed-forward; acceleration ->
thrust direction and collective thrust as ``_accelerationControl`` (hover thrust, tilt limit,
MPC_ACC_DECOUPLE); thrust vector + yaw -> attitude setpoint (``thrustToAttitude``)."""

from __future__ import annotations

import math

from sim_bridge.autopilot.defs import Setpoint, fin
from sim_bridge.autopilot.state import AutopilotState
from sim_bridge.frames import quat_from_rot
from sim_bridge.params import G_MPS2

TILT_LIMIT_SLEW_RADPS = 0.2  # MulticopterPositionControl: _tilt_limit_slew_rate.setSlewRate(.2f)


class PositionControl(AutopilotState):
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

    def _slew_tilt_limit(self, dt: float) -> None:
        """mc_pos_control's tilt limit: MPC_TILTMAX_LND until the take-off state is flight (the spool-up and
        the whole take-off ramp), then MPC_TILTMAX_AIR, moved at TILT_LIMIT_SLEW_RADPS."""
        target = self.p_tilt_air if self.takeoff_state == "flight" else self.p_tilt_lnd
        now = self.tilt_limit_rad
        if now != now:
            self.tilt_limit_rad = target
            return
        step = TILT_LIMIT_SLEW_RADPS * dt
        self.tilt_limit_rad = min(now + step, target) if target > now else max(now - step, target)

    def _position_control(self, sp: Setpoint, dt: float, vlim: tuple[float, float, float]) -> None:
        """PositionControl::update: position P -> velocity PID -> acceleration -> thrust vector.
        Setpoints hold NaN (unset) or finite values only, so ``x == x`` tests "set". Unrolled per axis."""
        e = self.est
        self._update_vel_dot(dt, e.vx, e.vy, e.vz)
        sv = self._velocity_setpoint(sp, vlim)
        acc_sp, ev = self._velocity_control(sp, sv)
        thr = self._acceleration_control(acc_sp)
        self._integrate(sv, ev, thr, dt)
        self.thrust_ned = thr
        self.acc_sp = acc_sp
        self.vel_sp = list(sv)

    def _update_vel_dot(self, dt: float, vx: float, vy: float, vz: float) -> None:
        """The velocity derivative for the D term: a filtered finite difference of the estimate (5 Hz)."""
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

    def _velocity_setpoint(
        self, sp: Setpoint, vlim: tuple[float, float, float]
    ) -> tuple[float, float, float]:
        """_positionControl: vel_sp = (pos_sp - pos) * P + vel_sp (feed-forward where set), limited."""
        e = self.est
        px_, py_, pz_ = sp.pos
        svx, svy, svz = sp.vel
        kpx, kpy, kpz = self.p_pos_p
        if px_ == px_:
            svx = (px_ - e.x) * kpx + (svx if svx == svx else 0.0)
        if py_ == py_:
            svy = (py_ - e.y) * kpy + (svy if svy == svy else 0.0)
        if pz_ == pz_:
            svz = (pz_ - e.z) * kpz + (svz if svz == svz else 0.0)
        # velocity limits (only where a velocity exists)
        if svx == svx and svy == svy:
            n = math.hypot(svx, svy)
            if n > vlim[0] > 0.0:
                svx *= vlim[0] / n
                svy *= vlim[0] / n
        if svz == svz:
            svz = -vlim[1] if svz < -vlim[1] else vlim[2] if svz > vlim[2] else svz
        return svx, svy, svz

    def _velocity_control(
        self, sp: Setpoint, sv: tuple[float, float, float]
    ) -> tuple[list[float], tuple[float, float, float]]:
        """_velocityControl: acc_sp = P e_v + I - D v_dot + feed-forward acceleration; (acc_sp, e_v)."""
        e = self.est
        svx, svy, svz = sv
        ax, ay, az = sp.acc
        kvx, kvy, kvz = self.p_vel_p
        kdx, kdy, kdz = self.p_vel_d
        vi, vd = self._vel_int, self._vel_dot
        ex = svx - e.vx
        ey = svy - e.vy
        ez = svz - e.vz
        if svx == svx:
            ax = ex * kvx + vi[0] - vd[0] * kdx + (ax if ax == ax else 0.0)
        if svy == svy:
            ay = ey * kvy + vi[1] - vd[1] * kdy + (ay if ay == ay else 0.0)
        if svz == svz:
            az = ez * kvz + vi[2] - vd[2] * kdz + (az if az == az else 0.0)
        return [ax if ax == ax else 0.0, ay if ay == ay else 0.0, az if az == az else 0.0], (ex, ey, ez)

    def _integrate(
        self,
        sv: tuple[float, float, float],
        ev: tuple[float, float, float],
        thr: tuple[float, float, float],
        dt: float,
    ) -> None:
        """The velocity integrators; PX4 anti-windup on z: no integration into a saturated thrust."""
        svx, svy, svz = sv
        ex, ey, ez = ev
        vi = self._vel_int
        kix, kiy, kiz = self.p_vel_i
        if svx == svx:
            v = vi[0] + ex * kix * dt
            vi[0] = -5.0 if v < -5.0 else 5.0 if v > 5.0 else v
        if svy == svy:
            v = vi[1] + ey * kiy * dt
            vi[1] = -5.0 if v < -5.0 else 5.0 if v > 5.0 else v
        if svz == svz:
            if (thr[2] >= -self.p_thr_min * 1.0001 and ez > 0.0) or (
                -thr[2] >= self.p_thr_max * 0.9999 and ez < 0.0
            ):
                ez = 0.0
            v = vi[2] + ez * kiz * dt
            vi[2] = -G_MPS2 if v < -G_MPS2 else G_MPS2 if v > G_MPS2 else v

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
        tilt_max = self.tilt_limit_rad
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
        yaw_sp = sp.yaw if fin(sp.yaw) else yaw_now
        self.yawspeed_sp = sp.yawspeed if fin(sp.yawspeed) else 0.0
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
        self.q_sp = quat_from_rot(xx, yx, zx, xy_, yy, zy, xz, yz, zz)
        self.thrust_sp = mag
