"""The messages sim_bridge streams and sends on request, built from the simulation's state (their
default rates per link are in links.py).

A builder per message id (:attr:`StreamBuilder.BUILDERS`); a builder returns an encoded message, a list
of them, or None when there is nothing to send (LOCAL_POSITION_NED and ODOMETRY go out only when the
estimate updated, unless requested). Adding a stream: one builder method, one table row, and its
rates in links.py.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, ClassVar, Protocol

from sim_bridge import autopilot as ap
from sim_bridge.frames import euler_of, rotate_ned_to_frd
from sim_bridge.simulation import Simulation

# MAV_PROTOCOL_CAPABILITY: PX4's set (0xE8FF) minus MAVLink FTP (32), which is not implemented.
CAPABILITIES = 0xE8FF & ~32
PX4_VERSION = (1 << 24) | (16 << 16) | (0 << 8) | 255  # 1.16.0, FIRMWARE_VERSION_TYPE_OFFICIAL

# sensor bits (MAV_SYS_STATUS_SENSOR)
_SENSORS = 1 | 2 | 4 | 8 | 32 | 1024 | 2048 | 4096 | 8192 | 32768 | 2097152  # gyro..GPS, ctrl loops, AHRS
_PREARM = 268435456

# MAV_STANDARD_MODE of the emulated modes (PX4 standard_modes.hpp)
_STANDARD_MODE = {"POSCTL": 1, "AUTO.RTL": 5, "AUTO.LAND": 7, "AUTO.TAKEOFF": 8}


class LinkState(Protocol):
    """What a builder needs of a link: its encoder and the last estimate times it streamed."""

    tx: Any  # pymavlink MAVLink (sender state: sequence numbers)
    last_lpn_ms: int
    last_odom_ms: int


class StreamBuilder:
    def __init__(self, sim: Simulation, epoch_us: int, flight_uuid: int) -> None:
        self.sim = sim
        self.epoch_us = epoch_us  # UTC at simulated boot [us]
        self.flight_uuid = flight_uuid

    def build(self, link: LinkState, msgid: int, param2: float = 0.0, requested: bool = False) -> Any:
        """The message(s) with this id, or None if it is not available."""
        builder = self.BUILDERS.get(msgid)
        return None if builder is None else builder(self, link, param2, requested)

    def _heartbeat(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        base, custom, status = sim.heartbeat()
        return m.heartbeat_encode(2, 12, base, custom, status, 3)

    def _sys_status(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        health = _SENSORS | (_PREARM if sim.heartbeat()[2] in (3, 4, 5) or sim.armed else 0)
        present = _SENSORS | _PREARM
        return m.sys_status_encode(present, present, health, 100, 16200, -1, 100, 0, 0, 0, 0, 0, 0)

    def _system_time(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        tb = sim.time_boot_ms
        return m.system_time_encode(int(time.time() * 1e6), tb)

    def _gps_raw_int(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        t_us = int(sim.time_s * 1e6)
        lat, lon, alt, _ = sim.global_position()
        lp = sim.local_position()
        vel = int(math.hypot(lp.vx, lp.vy) * 100)
        cog = int((math.degrees(math.atan2(lp.vy, lp.vx)) % 360.0) * 100) if vel > 0 else 65535
        return m.gps_raw_int_encode(
            t_us,
            3,
            int(lat * 1e7),
            int(lon * 1e7),
            int(alt * 1000),
            70,
            100,
            vel,
            cog,
            10,
            int(alt * 1000),
            500,
            800,
            200,
            0,
            0,
        )

    def _attitude(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        tb = sim.time_boot_ms
        _, q, w = sim.attitude()
        r, p, y = euler_of(q)
        return m.attitude_encode(tb, r, p, y, w[0], w[1], w[2])

    def _attitude_quaternion(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        tb = sim.time_boot_ms
        _, q, w = sim.attitude()
        return m.attitude_quaternion_encode(tb, q[0], q[1], q[2], q[3], w[0], w[1], w[2], (0, 0, 0, 0))

    def _local_position_ned(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        lp = sim.local_position()
        if not requested and lp.time_boot_ms == link.last_lpn_ms:
            return None  # streamed only when the estimate updates
        link.last_lpn_ms = lp.time_boot_ms
        return m.local_position_ned_encode(lp.time_boot_ms, lp.x, lp.y, lp.z, lp.vx, lp.vy, lp.vz)

    def _global_position_int(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        tb = sim.time_boot_ms
        lat, lon, alt, rel = sim.global_position()
        lp = sim.local_position()
        _, q, _ = sim.attitude()
        hdg = int((math.degrees(euler_of(q)[2]) % 360.0) * 100) % 36000
        return m.global_position_int_encode(
            tb,
            int(lat * 1e7),
            int(lon * 1e7),
            int(alt * 1000),
            int(rel * 1000),
            _i16(lp.vx * 100),
            _i16(lp.vy * 100),
            _i16(lp.vz * 100),
            hdg,
        )

    def _vfr_hud(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        lp = sim.local_position()
        _, q, _ = sim.attitude()
        _, _, alt, _ = sim.global_position()
        gs = math.hypot(lp.vx, lp.vy)
        wn, we, _ = sim.wind_ned_mps
        air = math.hypot(lp.vx - wn, lp.vy - we)
        heading = int(math.degrees(euler_of(q)[2]) % 360.0)
        thr = round(100 * sim.autopilot.thrust_sp)
        return m.vfr_hud_encode(air, gs, heading, thr, alt, -lp.vz)

    def _attitude_target(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        tb = sim.time_boot_ms
        apl = sim.autopilot
        rs = apl.rate_sp
        return m.attitude_target_encode(tb, 0, list(apl.q_sp), rs[0], rs[1], rs[2], apl.thrust_sp)

    def _position_target_local_ned(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        tb = sim.time_boot_ms
        sp = sim.position_target()
        mask = 0
        bits = ((sp.pos, (1, 2, 4)), (sp.vel, (8, 16, 32)), (sp.acc, (64, 128, 256)))
        for vec, bb in bits:
            for v, b in zip(vec, bb, strict=True):
                if math.isnan(v):
                    mask |= b
        if math.isnan(sp.yaw):
            mask |= 1024
        if math.isnan(sp.yawspeed):
            mask |= 2048
        return m.position_target_local_ned_encode(tb, 1, mask, *sp.pos, *sp.vel, *sp.acc, sp.yaw, sp.yawspeed)

    def _highres_imu(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        t_us = int(sim.time_s * 1e6)
        tr = sim.truth
        q = tr.q_ned_frd
        acc = tr.a_ned_mps2
        fx, fy, fz = rotate_ned_to_frd(q, (acc[0], acc[1], acc[2] - 9.80665))  # specific force
        w = tr.w_frd_radps
        _, _, alt, _ = sim.global_position()
        pressure = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
        return m.highres_imu_encode(
            t_us, fx, fy, fz, w[0], w[1], w[2], 0.21, 0.0, 0.42, pressure, 0.0, alt, 25.0, 0x1FFF, 0
        )

    def _timesync(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        return m.timesync_encode(0, int(sim.time_s * 1e9))

    def _altitude(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        t_us = int(sim.time_s * 1e6)
        _, _, alt, rel = sim.global_position()
        lp = sim.local_position()
        return m.altitude_encode(t_us, alt, alt, -lp.z, rel, math.nan, -lp.z)

    def _battery_status(self, link: LinkState, param2: float, requested: bool) -> Any:
        m = link.tx
        cells = [16200] + [65535] * 9
        return m.battery_status_encode(0, 1, 1, 32767, cells, -1, -1, -1, 100, 0, 1)

    def _estimator_status(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        t_us = int(sim.time_s * 1e6)
        flags = 1 | 2 | 4 | 8 | 16 | 32 | 64 | 256 | 512  # attitude .. predicted absolute position
        return m.estimator_status_encode(t_us, flags, 0.1, 0.1, 0.1, 0.1, 0.0, 0.0, 0.5, 0.8)

    def _gps_global_origin(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        t_us = int(sim.time_s * 1e6)
        h = sim.home
        return m.gps_global_origin_encode(
            int(h.lat_deg * 1e7), int(h.lon_deg * 1e7), int(h.alt_amsl_m * 1000), t_us
        )

    def _vibration(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        t_us = int(sim.time_s * 1e6)
        return m.vibration_encode(t_us, 0.01, 0.01, 0.01, 0, 0, 0)

    def _flight_information(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        tb = sim.time_boot_ms
        apl = sim.autopilot
        arm_us = self.epoch_us + int(apl.arm_time_s * 1e6) if apl.armed else 0
        tko_us = self.epoch_us + int(apl.takeoff_time_s * 1e6) if apl.armed and apl.takeoff_time_s else 0
        return m.flight_information_encode(tb, arm_us, tko_us, self.flight_uuid, 0)

    def _home_position(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        t_us = int(sim.time_s * 1e6)
        h = sim.home
        x, y, z = h.start_ned_m
        return m.home_position_encode(
            int(h.lat_deg * 1e7),
            int(h.lon_deg * 1e7),
            int(h.alt_amsl_m * 1000),
            x,
            y,
            z,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            t_us,
        )

    def _extended_sys_state(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        return m.extended_sys_state_encode(0, sim.landed_state)

    def _odometry(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        lp = sim.local_position()
        if not requested and lp.time_boot_ms == link.last_odom_ms:
            return None
        link.last_odom_ms = lp.time_boot_ms
        _, q, w = sim.attitude()
        bv = rotate_ned_to_frd(q, (lp.vx, lp.vy, lp.vz))
        nan = [math.nan] * 21
        return m.odometry_encode(
            lp.time_boot_ms * 1000,
            1,
            12,
            lp.x,
            lp.y,
            lp.z,
            list(q),
            bv[0],
            bv[1],
            bv[2],
            w[0],
            w[1],
            w[2],
            nan,
            nan,
            0,
            6,
            100,
        )

    def _current_mode(self, link: LinkState, param2: float, requested: bool) -> Any:
        sim = self.sim
        m = link.tx
        custom = sim.autopilot.custom_mode()
        intended = ap.custom_mode_of(sim.autopilot.user_mode)
        return m.current_mode_encode(_STANDARD_MODE.get(sim.mode, 0), custom, intended)

    def _available_modes(self, link: LinkState, param2: float, requested: bool) -> Any:
        m = link.tx
        names = list(ap.MODES)
        want = int(param2) if math.isfinite(param2) else 0
        out = []
        for i, name in enumerate(names, start=1):
            if want and want != i:
                continue
            out.append(
                m.available_modes_encode(
                    len(names),
                    i,
                    _STANDARD_MODE.get(name, 0),
                    ap.custom_mode_of(name),
                    0,
                    ap.MODES[name][2].encode(),
                )
            )
        return out or None

    def _autopilot_version(self, link: LinkState, param2: float, requested: bool) -> Any:
        m = link.tx
        return m.autopilot_version_encode(
            CAPABILITIES,
            PX4_VERSION,
            PX4_VERSION,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            0x26AC,
            0x0011,
            1,
            [0] * 18,
        )

    def _hil_state_quaternion(self, link: LinkState, param2: float, requested: bool) -> Any:
        """The ground truth, as PX4 SIH's display link sends it: attitude NED<-FRD, body rates [rad/s],
        lat/lon [1e-7 deg], alt AMSL [mm], NED velocity [cm/s], airspeeds [cm/s], NED kinematic
        acceleration (gravity excluded) [mG]."""
        sim = self.sim
        tr = sim.truth
        q, w = tr.q_ned_frd, tr.w_frd_radps
        lat, lon, alt, _ = sim.global_of(*tr.p_ned_m)
        vn, ve, vd = tr.v_ned_mps
        wn, we, wd = sim.wind_ned_mps
        air = _u16(math.sqrt((vn - wn) ** 2 + (ve - we) ** 2 + (vd - wd) ** 2) * 100)
        mg = 1000.0 / 9.80665
        an, ae, ad = tr.a_ned_mps2
        return link.tx.hil_state_quaternion_encode(
            int(sim.time_s * 1e6),
            list(q),
            w[0],
            w[1],
            w[2],
            int(lat * 1e7),
            int(lon * 1e7),
            int(alt * 1000),
            _i16(vn * 100),
            _i16(ve * 100),
            _i16(vd * 100),
            air,
            air,
            _i16(an * mg),
            _i16(ae * mg),
            _i16(ad * mg),
        )

    BUILDERS: ClassVar[dict[int, Callable[[StreamBuilder, LinkState, float, bool], Any]]] = {
        0: _heartbeat,
        1: _sys_status,
        2: _system_time,
        24: _gps_raw_int,
        30: _attitude,
        31: _attitude_quaternion,
        32: _local_position_ned,
        33: _global_position_int,
        74: _vfr_hud,
        83: _attitude_target,
        85: _position_target_local_ned,
        105: _highres_imu,
        111: _timesync,
        141: _altitude,
        147: _battery_status,
        230: _estimator_status,
        49: _gps_global_origin,
        241: _vibration,
        264: _flight_information,
        242: _home_position,
        245: _extended_sys_state,
        331: _odometry,
        436: _current_mode,
        435: _available_modes,
        148: _autopilot_version,
        115: _hil_state_quaternion,
    }


def _i16(v: float) -> int:
    if not math.isfinite(v):
        return 0
    return max(-32768, min(32767, int(v)))


def _u16(v: float) -> int:
    return max(0, min(65535, int(v))) if math.isfinite(v) else 0
