"""MAVLink endpoint: a :class:`Simulation` behind UDP links that behave like PX4 SITL's.

Links (PX4 ``px4-rc.mavlink``): the API/offboard link binds 14580 and sends to 127.0.0.1:14540 in
"onboard" mode; the GCS link binds 18570 and sends to 127.0.0.1:14550 in "normal" mode with SITL's 50 Hz
overrides. Both start streaming at once (HEARTBEAT included) and latch the first peer that sends to them.
MAVLink 2, sysid 1, compid 1. Encoding, decoding and CRCs are pymavlink's (``development`` dialect, as
PX4 builds).

Threads: one reader thread per link (the only code that reads its socket) and one simulation thread
that advances simulated time at ``speed`` x wall clock and sends the streams. The simulation object is
shared under one lock.

Stream rates are in simulated time, as in PX4 SITL (whose clock is the simulator's): at ``--speed 5``
a 50 Hz stream arrives 250 times per wall-clock second. The HEARTBEAT is additionally sent at least once per
wall-clock second so clients' wall-clock heartbeat timeouts hold at any speed.
"""

from __future__ import annotations

import contextlib
import logging
import math
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import development as mavlink

from sim_bridge import autopilot as ap
from sim_bridge.params import SPEC_BY_NAME, SPEED_SCALED_PARAMS
from sim_bridge.plant import rotate_frd_to_ned
from sim_bridge.simulation import Simulation

log = logging.getLogger("sim_bridge.server")

# MAV_PROTOCOL_CAPABILITY: PX4's set (0xE8FF) minus MAVLink FTP (32), which is not implemented.
CAPABILITIES = 0xE8FF & ~32
PX4_VERSION = (1 << 24) | (16 << 16) | (0 << 8) | 255  # 1.16.0, FIRMWARE_VERSION_TYPE_OFFICIAL

# sensor bits (MAV_SYS_STATUS_SENSOR)
_SENSORS = 1 | 2 | 4 | 8 | 32 | 1024 | 2048 | 4096 | 8192 | 32768 | 2097152  # gyro..GPS, ctrl loops, AHRS
_PREARM = 268435456

# MAV_STANDARD_MODE of the emulated modes (PX4 standard_modes.hpp)
_STANDARD_MODE = {"POSCTL": 1, "AUTO.RTL": 5, "AUTO.LAND": 7, "AUTO.TAKEOFF": 8}

ONBOARD_RATES_HZ: dict[int, float] = {
    0: 1.0,  # HEARTBEAT
    1: 5.0,  # SYS_STATUS
    2: 1.0,  # SYSTEM_TIME
    24: 10.0,  # GPS_RAW_INT (PX4: every GPS update; SITL GPS runs at 10 Hz)
    49: 1.0,  # GPS_GLOBAL_ORIGIN
    30: 100.0,  # ATTITUDE
    31: 50.0,  # ATTITUDE_QUATERNION
    32: 30.0,  # LOCAL_POSITION_NED
    33: 50.0,  # GLOBAL_POSITION_INT
    74: 10.0,  # VFR_HUD
    83: 10.0,  # ATTITUDE_TARGET
    85: 10.0,  # POSITION_TARGET_LOCAL_NED
    105: 50.0,  # HIGHRES_IMU
    111: 10.0,  # TIMESYNC
    141: 10.0,  # ALTITUDE
    147: 0.5,  # BATTERY_STATUS
    230: 1.0,  # ESTIMATOR_STATUS
    241: 0.5,  # VIBRATION
    242: 0.5,  # HOME_POSITION
    245: 5.0,  # EXTENDED_SYS_STATE
    331: 30.0,  # ODOMETRY
    436: 0.5,  # CURRENT_MODE
}
# every message id the streams can carry (SET_MESSAGE_INTERVAL accepts these)
STREAMABLE = frozenset({0, 1, 2, 24, 30, 31, 32, 33, 49, 74, 83, 85, 105, 111, 141, 147, 230, 241, 242, 245,
                        264, 331, 436})
GCS_RATES_HZ: dict[int, float] = {
    0: 1.0, 1: 1.0, 24: 5.0, 30: 50.0, 31: 50.0, 32: 50.0, 33: 50.0, 74: 4.0, 83: 50.0, 85: 50.0,
    141: 1.0, 147: 0.5, 230: 0.5, 242: 0.5, 245: 1.0, 436: 0.5,
}


@dataclass
class LinkConfig:
    name: str
    bind_host: str
    bind_port: int
    remote_host: str
    remote_port: int
    rates_hz: dict[int, float]


@dataclass
class ServerConfig:
    bind_host: str = "0.0.0.0"
    remote_host: str = "127.0.0.1"
    api_port: int = 14580
    api_remote_port: int = 14540
    gcs_port: int | None = 18570  # None: no GCS link
    gcs_remote_port: int = 14550
    speed: float = 1.0
    sysid: int = 1
    compid: int = 1
    tick_s: float = 0.002  # wall-clock period of the simulation thread

    def links(self) -> list[LinkConfig]:
        out = [LinkConfig("api", self.bind_host, self.api_port, self.remote_host, self.api_remote_port,
                          dict(ONBOARD_RATES_HZ))]
        if self.gcs_port is not None:
            out.append(LinkConfig("gcs", self.bind_host, self.gcs_port, self.remote_host,
                                  self.gcs_remote_port, dict(GCS_RATES_HZ)))
        return out


def _f2i_bytewise(value: float) -> float:
    """PX4 sends integer parameters byte-wise in the float field (PARAM_ENCODE_BYTEWISE)."""
    return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])


def _i_from_bytewise(value: float) -> int:
    return int(struct.unpack("<i", struct.pack("<f", value))[0])


@dataclass
class _Link:
    cfg: LinkConfig
    sock: socket.socket
    tx: Any  # pymavlink MAVLink (sender state: sequence numbers)
    remote: tuple[str, int]
    latched: bool = False
    intervals_s: dict[int, float] = field(default_factory=dict)  # msgid -> sim-time interval
    next_due_s: dict[int, float] = field(default_factory=dict)
    last_hb_wall: float = 0.0
    last_lpn_ms: int = -1
    last_odom_ms: int = -1
    tx_lock: threading.Lock = field(default_factory=threading.Lock)
    rx_count: int = 0
    tx_count: int = 0
    bad_count: int = 0

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])


class SimServer:
    """Serve a Simulation over MAVLink/UDP. ``start()`` binds and starts the threads; ``stop()`` ends them."""

    def __init__(self, sim: Simulation, config: ServerConfig | None = None,
                 wall_clock: Callable[[], float] = time.monotonic) -> None:
        self.sim = sim
        self.config = config or ServerConfig()
        if not (math.isfinite(self.config.speed) and self.config.speed > 0.0):
            raise ValueError(f"speed must be a finite number > 0, got {self.config.speed!r}")
        self.lock = threading.RLock()
        self._clock = wall_clock
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.links: dict[str, _Link] = {}
        self._gcs_seen = False
        self._epoch_us = int(time.time() * 1e6) - int(sim.time_s * 1e6)  # UTC at simulated boot
        self._flight_uuid = int(time.time() * 1e6) & 0xFFFFFFFFFFFFFFFF
        self.achieved_speed = 0.0
        # PX4_SIM_SPEED_FACTOR semantics: clients keep wall-clock rates, so the failsafe timeouts scale
        # with the speed (unless the Simulation was configured for this speed already)
        factor = self.config.speed / sim.config.speed_factor
        if factor != 1.0:
            for name in SPEED_SCALED_PARAMS:
                sim.params._values[name] = sim.params[name] * factor
            sim.params.version += 1

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        cfg = self.config
        for lc in cfg.links():
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind((lc.bind_host, lc.bind_port))
            except OSError as exc:
                sock.close()
                self._close_sockets()
                raise OSError(f"sim-bridge: cannot bind {lc.name} link to {lc.bind_host}:{lc.bind_port}: "
                              f"{exc.strerror or exc}") from None
            sock.settimeout(0.1)
            tx = mavlink.MAVLink(None, srcSystem=cfg.sysid, srcComponent=cfg.compid)
            link = _Link(lc, sock, tx, (lc.remote_host, lc.remote_port))
            for msgid, hz in lc.rates_hz.items():
                link.intervals_s[msgid] = 1.0 / hz
                link.next_due_s[msgid] = 0.0
            self.links[lc.name] = link
        for link in self.links.values():
            t = threading.Thread(target=self._reader, args=(link,), name=f"sim-bridge-rx-{link.cfg.name}",
                                 daemon=True)
            self._threads.append(t)
        self._threads.append(threading.Thread(target=self._sim_loop, name="sim-bridge-sim", daemon=True))
        for t in self._threads:
            t.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout_s)
        self._threads.clear()
        self._close_sockets()

    def _close_sockets(self) -> None:
        for link in self.links.values():
            with contextlib.suppress(OSError):
                link.sock.close()

    def __enter__(self) -> SimServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def ports(self) -> dict[str, int]:
        return {name: link.port for name, link in self.links.items()}

    @property
    def api_port(self) -> int:
        return self.links["api"].port

    @property
    def gcs_port(self) -> int | None:
        link = self.links.get("gcs")
        return link.port if link else None

    def describe(self) -> dict[str, Any]:
        out: dict[str, Any] = {"speed": self.config.speed, "sysid": self.config.sysid,
                               "compid": self.config.compid}
        for name, link in self.links.items():
            out[f"{name}_port"] = link.port
            out[f"{name}_listen"] = f"{link.cfg.bind_host}:{link.port}"
            out[f"{name}_remote"] = f"{link.remote[0]}:{link.remote[1]}"
        return out

    # ------------------------------------------------------------------ sending
    def _send(self, link: _Link, msg: Any) -> None:
        with link.tx_lock:
            try:
                buf = msg.pack(link.tx)
                # pack() stamps the link's sequence number; MAVLink.send() would advance it: we do.
                link.tx.seq = (link.tx.seq + 1) % 256
            except Exception as exc:  # a value pymavlink cannot pack: a bug, never a crash
                log.warning("cannot pack %s: %s", msg.get_type(), exc)
                return
            try:
                link.sock.sendto(buf, link.remote)
                link.tx_count += 1
            except OSError as exc:
                log.debug("%s link: send to %s failed: %s", link.cfg.name, link.remote, exc)

    def _sim_loop(self) -> None:
        speed = self.config.speed
        tick = self.config.tick_s
        wall0 = self._clock()
        sim0 = self.sim.time_s
        max_behind_s = 0.2 * speed
        rate_t0, rate_sim0 = wall0, sim0
        last_warn = -1e9
        while not self._stop.is_set():
            now = self._clock()
            try:
                with self.lock:
                    target = sim0 + (now - wall0) * speed
                    behind = target - self.sim.time_s
                    if behind > max_behind_s:  # cannot keep up: let simulated time slip
                        sim0 -= behind - max_behind_s
                        target = self.sim.time_s + max_behind_s
                        if now - last_warn >= 10.0:
                            last_warn = now
                            log.warning("simulation cannot keep up with speed x%g; simulated time slips",
                                        speed)
                    self._advance(target, now)
                    self._flush_statustexts()
            except Exception:  # never let the vehicle die silently
                log.exception("simulation step failed")
            if now - rate_t0 >= 2.0:
                self.achieved_speed = (self.sim.time_s - rate_sim0) / (now - rate_t0)
                rate_t0, rate_sim0 = now, self.sim.time_s
            elapsed = self._clock() - now
            self._stop.wait(max(0.0, tick - elapsed))

    def _advance(self, target_s: float, now_wall: float) -> None:
        """Step the simulation to target_s, stopping at every stream's due time so that each stream
        keeps its simulated-time rate exactly, whatever the wall-clock tick."""
        sim = self.sim
        dt = sim.dt_s
        for _ in range(100000):
            t = sim.time_s
            nxt = target_s
            for link in self.links.values():
                for due in link.next_due_s.values():
                    if due < nxt:
                        nxt = due
            if nxt > t + 0.5 * dt:
                sim.step(max(nxt - t, dt))
            for link in self.links.values():
                self._send_streams(link, now_wall)
            if sim.time_s >= target_s - 0.5 * dt:
                return

    def _send_streams(self, link: _Link, now_wall: float) -> None:
        t = self.sim.time_s
        tol = 0.5 * self.sim.dt_s  # due within half a physics step: now (time moves in whole steps)
        for msgid, interval in link.intervals_s.items():
            due = link.next_due_s.get(msgid, 0.0)
            if msgid == 0 and now_wall - link.last_hb_wall >= 1.0:
                due = -1.0  # wall-clock floor for the heartbeat
            if t + tol < due:
                continue
            link.next_due_s[msgid] = due + interval if due + interval > t else t + interval
            if msgid == 0:
                link.last_hb_wall = now_wall
            self._send_message(link, msgid)

    def _send_message(self, link: _Link, msgid: int, param2: float = 0.0, requested: bool = False) -> bool:
        """Build and send one message by id; False if it is not available."""
        msg = self._build(link, msgid, param2, requested)
        if msg is None:
            return False
        if isinstance(msg, list):
            for m in msg:
                self._send(link, m)
        else:
            self._send(link, msg)
        return True

    def _build(self, link: _Link, msgid: int, param2: float = 0.0, requested: bool = False) -> Any:
        sim = self.sim
        m = link.tx
        tb = sim.time_boot_ms
        t_us = int(sim.time_s * 1e6)
        if msgid == 0:
            base, custom, status = sim.heartbeat()
            return m.heartbeat_encode(2, 12, base, custom, status, 3)
        if msgid == 1:
            health = _SENSORS | (_PREARM if sim.heartbeat()[2] in (3, 4, 5) or sim.armed else 0)
            present = _SENSORS | _PREARM
            return m.sys_status_encode(present, present, health, 100, 16200, -1, 100, 0, 0, 0, 0, 0, 0)
        if msgid == 2:
            return m.system_time_encode(int(time.time() * 1e6), tb)
        if msgid == 24:
            lat, lon, alt, _ = sim.global_position()
            lp = sim.local_position()
            vel = int(math.hypot(lp.vx, lp.vy) * 100)
            cog = int((math.degrees(math.atan2(lp.vy, lp.vx)) % 360.0) * 100) if vel > 0 else 65535
            return m.gps_raw_int_encode(t_us, 3, int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 70, 100,
                                        vel, cog, 10, int(alt * 1000), 500, 800, 200, 0, 0)
        if msgid == 30:
            _, q, w = sim.attitude()
            r, p, y = _euler(q)
            return m.attitude_encode(tb, r, p, y, w[0], w[1], w[2])
        if msgid == 31:
            _, q, w = sim.attitude()
            return m.attitude_quaternion_encode(tb, q[0], q[1], q[2], q[3], w[0], w[1], w[2], (0, 0, 0, 0))
        if msgid == 32:
            lp = sim.local_position()
            if not requested and lp.time_boot_ms == link.last_lpn_ms:
                return None  # streamed only when the estimate updates
            link.last_lpn_ms = lp.time_boot_ms
            return m.local_position_ned_encode(lp.time_boot_ms, lp.x, lp.y, lp.z, lp.vx, lp.vy, lp.vz)
        if msgid == 33:
            lat, lon, alt, rel = sim.global_position()
            lp = sim.local_position()
            _, q, _ = sim.attitude()
            hdg = int((math.degrees(_euler(q)[2]) % 360.0) * 100) % 36000
            return m.global_position_int_encode(tb, int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                                int(rel * 1000), _i16(lp.vx * 100), _i16(lp.vy * 100),
                                                _i16(lp.vz * 100), hdg)
        if msgid == 74:
            lp = sim.local_position()
            _, q, _ = sim.attitude()
            _, _, alt, _ = sim.global_position()
            gs = math.hypot(lp.vx, lp.vy)
            wn, we, _ = sim.wind_ned_mps
            air = math.hypot(lp.vx - wn, lp.vy - we)
            heading = int(math.degrees(_euler(q)[2]) % 360.0)
            thr = round(100 * sim.autopilot.thrust_sp)
            return m.vfr_hud_encode(air, gs, heading, thr, alt, -lp.vz)
        if msgid == 83:
            apl = sim.autopilot
            rs = apl.rate_sp
            return m.attitude_target_encode(tb, 0, list(apl.q_sp), rs[0], rs[1], rs[2], apl.thrust_sp)
        if msgid == 85:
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
            return m.position_target_local_ned_encode(tb, 1, mask, *sp.pos, *sp.vel, *sp.acc, sp.yaw,
                                                      sp.yawspeed)
        if msgid == 105:
            tr = sim.truth
            q = tr.q_ned_frd
            acc = tr.a_ned_mps2
            fx, fy, fz = rotate_frd_to_ned(ap._qconj(q), (acc[0], acc[1], acc[2] - 9.80665))  # specific force
            w = tr.w_frd_radps
            _, _, alt, _ = sim.global_position()
            pressure = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
            return m.highres_imu_encode(t_us, fx, fy, fz, w[0], w[1], w[2], 0.21, 0.0, 0.42, pressure,
                                        0.0, alt, 25.0, 0x1FFF, 0)
        if msgid == 111:
            return m.timesync_encode(0, int(sim.time_s * 1e9))
        if msgid == 141:
            lat, lon, alt, rel = sim.global_position()
            lp = sim.local_position()
            return m.altitude_encode(t_us, alt, alt, -lp.z, rel, math.nan, -lp.z)
        if msgid == 147:
            cells = [16200] + [65535] * 9
            return m.battery_status_encode(0, 1, 1, 32767, cells, -1, -1, -1, 100, 0, 1)
        if msgid == 230:
            flags = 1 | 2 | 4 | 8 | 16 | 32 | 64 | 256 | 512  # attitude .. predicted absolute position
            return m.estimator_status_encode(t_us, flags, 0.1, 0.1, 0.1, 0.1, 0.0, 0.0, 0.5, 0.8)
        if msgid == 49:
            h = sim.home
            return m.gps_global_origin_encode(int(h.lat_deg * 1e7), int(h.lon_deg * 1e7),
                                              int(h.alt_amsl_m * 1000), t_us)
        if msgid == 241:
            return m.vibration_encode(t_us, 0.01, 0.01, 0.01, 0, 0, 0)
        if msgid == 264:
            apl = sim.autopilot
            arm_us = self._epoch_us + int(apl.arm_time_s * 1e6) if apl.armed else 0
            tko_us = self._epoch_us + int(apl.takeoff_time_s * 1e6) if apl.armed and apl.takeoff_time_s else 0
            return m.flight_information_encode(tb, arm_us, tko_us, self._flight_uuid, 0)
        if msgid == 242:
            h = sim.home
            x, y, z = h.start_ned_m
            return m.home_position_encode(int(h.lat_deg * 1e7), int(h.lon_deg * 1e7),
                                          int(h.alt_amsl_m * 1000), x, y, z, [1.0, 0.0, 0.0, 0.0],
                                          0.0, 0.0, 0.0, t_us)
        if msgid == 245:
            return m.extended_sys_state_encode(0, sim.landed_state)
        if msgid == 331:
            lp = sim.local_position()
            if not requested and lp.time_boot_ms == link.last_odom_ms:
                return None
            link.last_odom_ms = lp.time_boot_ms
            _, q, w = sim.attitude()
            bv = rotate_frd_to_ned(ap._qconj(q), (lp.vx, lp.vy, lp.vz))
            nan = [math.nan] * 21
            return m.odometry_encode(lp.time_boot_ms * 1000, 1, 12, lp.x, lp.y, lp.z, list(q), bv[0], bv[1],
                                     bv[2], w[0], w[1], w[2], nan, nan, 0, 6, 100)
        if msgid == 436:
            custom = sim.autopilot.custom_mode()
            intended = ap.custom_mode_of(sim.autopilot.user_mode)
            return m.current_mode_encode(_STANDARD_MODE.get(sim.mode, 0), custom, intended)
        if msgid == 435:
            names = list(ap.MODES)
            want = int(param2) if math.isfinite(param2) else 0
            out = []
            for i, name in enumerate(names, start=1):
                if want and want != i:
                    continue
                out.append(m.available_modes_encode(len(names), i, _STANDARD_MODE.get(name, 0),
                                                    ap.custom_mode_of(name), 0, ap.MODES[name][2].encode()))
            return out or None
        if msgid == 148:
            return m.autopilot_version_encode(CAPABILITIES, PX4_VERSION, PX4_VERSION, 0, 0,
                                              [0] * 8, [0] * 8, [0] * 8, 0x26AC, 0x0011, 1,
                                              [0] * 18)
        return None

    def _flush_statustexts(self) -> None:
        texts = self.sim.drain_statustexts()
        if not texts:
            return
        for severity, text in texts:
            data = text.encode("utf-8", "replace")
            chunks = [data[i:i + 50] for i in range(0, len(data), 50)] or [b""]
            self._text_id = (getattr(self, "_text_id", 0) % 65535) + 1
            text_id = self._text_id if len(chunks) > 1 else 0
            for link in self.links.values():
                for k, chunk in enumerate(chunks):
                    self._send(link, link.tx.statustext_encode(severity, chunk, text_id, k))

    # ------------------------------------------------------------------ receiving
    def _reader(self, link: _Link) -> None:
        while not self._stop.is_set():
            try:
                data, addr = link.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            if not link.latched:
                link.remote = (addr[0], addr[1])
                link.latched = True
                log.info("%s link: partner IP: %s:%d", link.cfg.name, addr[0], addr[1])
            # a UDP datagram carries whole frames: parse each on its own, so a truncated or garbage
            # datagram can never swallow the start of the next one
            parser = mavlink.MAVLink(None)
            parser.robust_parsing = True
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception as exc:  # pymavlink raises on some malformed frames
                link.bad_count += 1
                log.debug("%s link: undecodable datagram: %s", link.cfg.name, exc)
                continue
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    link.bad_count += 1
                    continue
                link.rx_count += 1
                try:
                    self._handle(link, msg)
                except Exception:
                    log.exception("%s link: handling %s failed", link.cfg.name, msg.get_type())

    def _handle(self, link: _Link, msg: Any) -> None:
        mtype = msg.get_type()
        sysid = msg.get_srcSystem()
        compid = msg.get_srcComponent()
        me = self.config.sysid
        if mtype == "HEARTBEAT":
            if msg.type == 6:
                self._gcs_seen = True
            return
        if mtype in ("COMMAND_LONG", "COMMAND_INT"):
            self._handle_command(link, msg, sysid, compid)
            return
        if mtype == "SET_MODE":
            if msg.target_system != me:
                return
            with self.lock:
                res = self.sim.set_mode(msg.base_mode, msg.custom_mode)
                self._ack(link, 176, res.result, sysid, compid)
                self._flush_statustexts()
            return
        if mtype == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.target_system not in (0, me) or msg.target_component not in (0, self.config.compid):
                return
            with self.lock:
                self.sim.set_position_target_local_ned(
                    msg.coordinate_frame, msg.type_mask, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz),
                    (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate)
            return
        if mtype == "SET_ATTITUDE_TARGET":
            if msg.target_system not in (0, me) or msg.target_component not in (0, self.config.compid):
                return
            with self.lock:
                self.sim.set_attitude_target(msg.type_mask, tuple(msg.q), (
                    msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate), msg.thrust)
            return
        if mtype == "SET_POSITION_TARGET_GLOBAL_INT":
            if msg.target_system not in (0, me) or msg.target_component not in (0, self.config.compid):
                return
            self._global_target(msg)
            return
        if mtype == "TIMESYNC":
            if msg.tc1 == 0:
                with self.lock:
                    now_ns = max(1, int(self.sim.time_s * 1e9))  # tc1 = 0 would read as a request
                # tc1 = our time, ts1 echoed (target fields exist only in newer dialects)
                self._send(link, link.tx.timesync_encode(now_ns, msg.ts1))
            return
        if mtype == "PING":
            if msg.target_system == 0 and msg.target_component == 0:
                self._send(link, link.tx.ping_encode(msg.time_usec, msg.seq, sysid, compid))
            return
        if mtype in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            if msg.target_system != me or msg.target_component not in (0, self.config.compid):
                return
            self._handle_param(link, msg)
            return
        if mtype == "MISSION_REQUEST_LIST":
            if msg.target_system != me:
                return
            mission_type = getattr(msg, "mission_type", 0)
            self._send(link, link.tx.mission_count_encode(sysid, compid, 0, mission_type))
            return
        # everything else: ignored, as PX4 ignores messages it has no handler for

    def _global_target(self, msg: Any) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT: lat/lon/alt converted to the local frame around home."""
        frame = int(msg.coordinate_frame)
        with self.lock:
            sim = self.sim
            if frame not in (5, 6, 11):  # GLOBAL_INT, GLOBAL_RELATIVE_ALT_INT, GLOBAL_TERRAIN_ALT_INT
                sim.autopilot.texts.append(
                    (ap.SEV_ERROR, f"SET_POSITION_TARGET_GLOBAL_INT invalid coordinate frame {frame}"))
                return
            h = sim.home
            n, e = sim.autopilot.home_local_from_global(msg.lat_int / 1e7, msg.lon_int / 1e7)
            z = -(msg.alt - h.alt_amsl_m) + h.start_ned_m[2] if frame == 5 else -msg.alt + h.start_ned_m[2]
            sim.set_position_target_local_ned(1, msg.type_mask, (n, e, z), (msg.vx, msg.vy, msg.vz),
                                              (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate)

    def _ack(self, link: _Link, command: int, result: int, sysid: int, compid: int) -> None:
        self._send(link, link.tx.command_ack_encode(command, result, 0, 0, sysid, compid))

    def _handle_command(self, link: _Link, msg: Any, sysid: int, compid: int) -> None:
        me = self.config.sysid
        cmd = int(msg.command)
        always_ok = cmd in (519, 520)  # REQUEST_PROTOCOL_VERSION / AUTOPILOT_CAPABILITIES accept sysid 0
        target_ok = (msg.target_system == me or (always_ok and msg.target_system == 0)) and \
            msg.target_component in (0, self.config.compid)
        if not target_ok:
            return  # PX4 <= 1.16: silently dropped, no ACK
        if msg.get_type() == "COMMAND_INT":
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z)
            is_int = True
        else:
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            is_int = False
        if cmd == 511:  # SET_MESSAGE_INTERVAL
            result = self._set_interval(link, params[0], params[1])
            self._ack(link, cmd, result, sysid, compid)
            return
        if cmd == 510:  # GET_MESSAGE_INTERVAL
            mid = int(params[0]) if math.isfinite(params[0]) else -1
            iv = link.intervals_s.get(mid)
            self._send(link, link.tx.message_interval_encode(mid, int(iv * 1e6) if iv else -1))
            self._ack(link, cmd, ap.ACCEPTED, sysid, compid)
            return
        if cmd in (512, 520):  # REQUEST_MESSAGE / REQUEST_AUTOPILOT_CAPABILITIES
            mid = 148 if cmd == 520 else (int(params[0]) if math.isfinite(params[0]) else -1)
            with self.lock:
                ok = mid >= 0 and self._send_message(link, mid, params[1] if cmd == 512 else 0.0, True)
            self._ack(link, cmd, ap.ACCEPTED if ok else ap.DENIED, sysid, compid)
            return
        if cmd == 519:
            self._ack(link, cmd, ap.UNSUPPORTED, sysid, compid)  # PROTOCOL_VERSION not in pymavlink's dialect
            return
        with self.lock:
            res = self.sim.command_long(cmd, params, sysid, compid, is_command_int=is_int)
            self._ack(link, cmd, res.result, sysid, compid)
            self._flush_statustexts()

    def _set_interval(self, link: _Link, msgid_f: float, interval_us: float) -> int:
        if not (math.isfinite(msgid_f) and math.isfinite(interval_us)):
            return ap.FAILED
        mid = int(msgid_f)
        if mid not in STREAMABLE:
            return ap.FAILED
        if interval_us < -0.5:
            link.intervals_s.pop(mid, None)
            link.next_due_s.pop(mid, None)
            return ap.ACCEPTED
        if interval_us < 0.5:  # 0: back to the default rate of this link
            hz = link.cfg.rates_hz.get(mid)
            if hz is None:
                link.intervals_s.pop(mid, None)
            else:
                link.intervals_s[mid] = 1.0 / hz
            return ap.ACCEPTED
        link.intervals_s[mid] = max(interval_us * 1e-6, 1e-4)
        link.next_due_s[mid] = self.sim.time_s
        return ap.ACCEPTED

    def _param_value(self, link: _Link, name: str) -> Any:
        spec = SPEC_BY_NAME[name]
        names = self.sim.params.names()
        value = self.sim.params[name]
        if spec.is_int:
            return link.tx.param_value_encode(name.encode(), _f2i_bytewise(value), 6, len(names),
                                              names.index(name))
        return link.tx.param_value_encode(name.encode(), value, 9, len(names), names.index(name))

    def _handle_param(self, link: _Link, msg: Any) -> None:
        mtype = msg.get_type()
        params = self.sim.params
        if mtype == "PARAM_REQUEST_LIST":
            with self.lock:
                out = [self._param_value(link, n) for n in params.names()]
            for pv in out:
                self._send(link, pv)
            return
        name = _param_name(msg.param_id)
        if mtype == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                names = params.names()
                if msg.param_index >= len(names):
                    return
                name = names[msg.param_index]
            if name not in params:
                return  # PX4 answers nothing for an unknown parameter
            with self.lock:
                pv = self._param_value(link, name)
            self._send(link, pv)
            return
        # PARAM_SET
        if name not in params:
            return
        spec = SPEC_BY_NAME[name]
        value = float(_i_from_bytewise(msg.param_value)) if spec.is_int and msg.param_type in (
            1, 2, 3, 4, 5, 6) else float(msg.param_value)
        with self.lock:
            err = params.set(name, value)
            if err:
                log.warning("PARAM_SET refused: %s", err)
                self.sim.autopilot.texts.append((ap.SEV_WARNING, err))
            pv = self._param_value(link, name)
        self._send(link, pv)


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", "replace")
    return str(raw).split("\x00", 1)[0]


def _i16(v: float) -> int:
    if not math.isfinite(v):
        return 0
    return max(-32768, min(32767, int(v)))


def _euler(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw
