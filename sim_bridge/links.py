"""A MAVLink/UDP link's configuration, default stream rates and state (PX4 ``px4-rc.mavlink``): ports,
stream schedule, the latched partner, the sender's sequence numbers; the server's configuration; and
:class:`FaultySocket`, the link-fault hook on a link's socket (docs/faults.md)."""

from __future__ import annotations

import heapq
import itertools
import logging
import math
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from sim_bridge import autopilot as ap
from sim_bridge.faults import FaultSpec, LinkFaults

log = logging.getLogger("sim_bridge.server")

# default stream rates of PX4 1.16's links (mavlink_main.cpp configure_streams_to_default, docs/px4.md)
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
# the shortest stream interval, in simulated time: 250 Hz is the top rate (docs/px4.md §3). PX4 accepts a
# shorter one and its MAVLink loop caps what it sends; sim_bridge clamps it to this, and GET_MESSAGE_INTERVAL
# says so
MIN_INTERVAL_S = 0.004
# every message id the streams can carry (SET_MESSAGE_INTERVAL accepts these, HEARTBEAT excepted)
STREAMABLE = frozenset(
    {0, 1, 2, 24, 30, 31, 32, 33, 49, 74, 83, 85, 105, 111, 141, 147, 230, 241, 242, 245, 264, 331, 436}
)
GCS_RATES_HZ: dict[int, float] = {
    0: 1.0,
    1: 1.0,
    24: 5.0,
    30: 50.0,
    31: 50.0,
    32: 50.0,
    33: 50.0,
    74: 4.0,
    83: 50.0,
    85: 50.0,
    141: 1.0,
    147: 0.5,
    230: 0.5,
    242: 0.5,
    245: 1.0,
    436: 0.5,
}


@dataclass
class LinkConfig:
    name: str
    bind_host: str
    bind_port: int
    remote_host: str
    remote_port: int
    rates_hz: dict[int, float]
    statustexts: bool = True  # STATUSTEXTs go out on this link


# PX4 SIH's display link ("custom" mode, only with PX4_SIMULATOR=sihsim): binds 19450+i, sends to
# 127.0.0.1:19410+i; HIL_STATE_QUATERNION (115) is the ground truth at 25 Hz, plus the 1 Hz HEARTBEAT
TRUTH_RATES_HZ: dict[int, float] = {0: 1.0, 115: 25.0}


@dataclass
class ServerConfig:
    bind_host: str = "127.0.0.1"  # loopback unless asked (docs/signing.md: other interfaces want signing)
    remote_host: str = "127.0.0.1"
    api_port: int = 14580
    api_remote_port: int = 14540
    gcs_port: int | None = 18570  # None: no GCS link
    gcs_remote_port: int = 14550
    truth_port: int | None = None  # ground-truth (display) link destination port; None: no such link
    truth_bind_port: int = 0  # its local port (PX4 SIH: 19450+i; 0 = any free one)
    speed: float = 1.0
    sysid: int = 1
    compid: int = 1
    tick_s: float = 0.002  # wall-clock period of the simulation thread
    signing_key: bytes | None = None  # MAVLink 2 signing key (docs/signing.md); SETUP_SIGNING can set one
    faults: FaultSpec = field(default_factory=FaultSpec)  # link faults on every link (docs/faults.md)
    fault_seed: int = 0

    def links(self) -> list[LinkConfig]:
        out = [
            LinkConfig(
                "api",
                self.bind_host,
                self.api_port,
                self.remote_host,
                self.api_remote_port,
                dict(ONBOARD_RATES_HZ),
            )
        ]
        if self.gcs_port is not None:
            out.append(
                LinkConfig(
                    "gcs",
                    self.bind_host,
                    self.gcs_port,
                    self.remote_host,
                    self.gcs_remote_port,
                    dict(GCS_RATES_HZ),
                )
            )
        if self.truth_port is not None:
            out.append(
                LinkConfig(
                    "truth",
                    self.bind_host,
                    self.truth_bind_port,
                    self.remote_host,
                    self.truth_port,
                    dict(TRUTH_RATES_HZ),
                    statustexts=False,
                )
            )
        return out


@dataclass
class Link:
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

    def send(self, msg: Any) -> None:
        """Pack with this link's sequence number and send to the partner (never raises)."""
        with self.tx_lock:
            try:
                buf = msg.pack(self.tx)
                # pack() stamps the link's sequence number; MAVLink.send() would advance it: we do.
                self.tx.seq = (self.tx.seq + 1) % 256
            except Exception as exc:  # a value pymavlink cannot pack: a bug, never a crash
                log.warning("cannot pack %s: %s", msg.get_type(), exc)
                return
            try:
                self.sock.sendto(buf, self.remote)
                self.tx_count += 1
            except OSError as exc:
                log.debug("%s link: send to %s failed: %s", self.cfg.name, self.remote, exc)

    def set_interval(self, msgid_f: float, interval_us: float, now_s: float) -> int:
        """SET_MESSAGE_INTERVAL on this link: -1 off, 0 this link's default, else the interval in us
        (clamped to MIN_INTERVAL_S). The caller holds the server's lock: the simulation thread iterates
        these tables. HEARTBEAT's rate is the link's own: refused, as PX4's set_message_interval does."""
        if not (math.isfinite(msgid_f) and math.isfinite(interval_us)):
            return ap.FAILED
        mid = int(msgid_f)
        if mid not in STREAMABLE or mid == 0:
            return ap.FAILED
        if interval_us < -0.5:
            self.intervals_s.pop(mid, None)
            self.next_due_s.pop(mid, None)
            return ap.ACCEPTED
        if interval_us < 0.5:  # 0: back to the default rate of this link
            hz = self.cfg.rates_hz.get(mid)
            if hz is None:
                self.intervals_s.pop(mid, None)
            else:
                self.intervals_s[mid] = 1.0 / hz
            return ap.ACCEPTED
        self.intervals_s[mid] = max(interval_us * 1e-6, MIN_INTERVAL_S)
        self.next_due_s[mid] = now_s
        return ap.ACCEPTED


FaultClock = Callable[[], tuple[float, "float | None"]]  # () -> (simulated time s, fault clock s or None)


class FaultySocket:
    """A link's UDP socket with the link faults of docs/faults.md between it and the link, both ways.

    ``sendto`` passes each datagram through the outgoing model and sends what is due (delayed ones wait in
    a queue, sent by a later ``sendto`` or ``flush`` once their simulated time has come); ``recvfrom``
    returns the next due datagram of the incoming model, so the reader thread sees loss, delay, duplicates,
    reordering and corruption exactly as from a bad network. Everything else is the socket's own."""

    def __init__(self, sock: socket.socket, spec: FaultSpec, seed: int, name: str, clock: FaultClock) -> None:
        self._sock = sock
        self._clock = clock
        self.out: LinkFaults[bytes] = LinkFaults(spec.down, seed, f"{name}/down")
        self.inb: LinkFaults[bytes] = LinkFaults(spec.up, seed, f"{name}/up")
        self._out_q: list[tuple[float, int, bytes, Any]] = []
        self._in_q: list[tuple[float, int, bytes, Any]] = []
        self._n = itertools.count()
        self._timeout_s: float | None = None
        self._out_lock = threading.Lock()

    def __getattr__(self, name: str) -> Any:  # getsockname, close, fileno, ...
        return getattr(self._sock, name)

    def settimeout(self, timeout_s: float | None) -> None:
        self._timeout_s = timeout_s
        self._sock.settimeout(timeout_s)

    def sendto(self, data: bytes, addr: Any) -> int:
        now_s, clock_s = self._clock()
        with self._out_lock:
            for t, d in self.out.apply(bytes(data), now_s, clock_s):
                heapq.heappush(self._out_q, (t, next(self._n), d, addr))
            self._flush(now_s)
        return len(data)

    def flush(self) -> None:
        """Send the delayed datagrams whose time has come."""
        now_s, _ = self._clock()
        with self._out_lock:
            self._flush(now_s)

    def _flush(self, now_s: float) -> None:
        q = self._out_q
        while q and q[0][0] <= now_s:
            _, _, d, addr = heapq.heappop(q)
            try:
                self._sock.sendto(d, addr)
            except OSError as exc:
                log.debug("send to %s failed: %s", addr, exc)

    def recvfrom(self, bufsize: int) -> tuple[bytes, Any]:
        deadline = None if self._timeout_s is None else time.monotonic() + self._timeout_s
        q = self._in_q
        while True:
            now_s, clock_s = self._clock()
            if q and q[0][0] <= now_s:
                _, _, d, addr = heapq.heappop(q)
                return d, addr
            wait = self._timeout_s
            if deadline is not None:
                wait = max(0.0, deadline - time.monotonic())
            if q:  # a delayed datagram is pending: look again soon
                wait = 0.002 if wait is None else min(wait, 0.002)
            self._sock.settimeout(None if wait is None else max(wait, 1e-4))
            try:
                data, addr = self._sock.recvfrom(bufsize)
            except TimeoutError:
                if deadline is not None and time.monotonic() >= deadline and not (q and q[0][0] <= now_s):
                    raise
                continue
            for t, d in self.inb.apply(data, now_s, clock_s):
                heapq.heappush(q, (t, next(self._n), d, addr))
