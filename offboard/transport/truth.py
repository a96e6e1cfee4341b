"""Ground truth from PX4 SITL (SIH): HIL_STATE_QUATERNION on its display link -> ``/vehicle/ground_truth``.

With ``PX4_SIMULATOR=sihsim`` PX4 runs a MAVLink link in custom mode that binds UDP 19450+N and sends to
127.0.0.1:19410+N (docs/px4.md): HIL_STATE_QUATERNION at 25 Hz, filled from SIH's ground-truth topics
(not the estimator's): lat/lon in 1e-7 deg, alt in mm AMSL, velocities in cm/s NED, the attitude
quaternion (FRD -> NED). Its ``time_usec`` is 0 in v1.16, so samples are stamped on arrival (the
recorder maps that onto the flight clock, as for every message without ``t_s``).

The local frame: LOCAL_POSITION_NED is relative to EKF2's origin, a geodetic point EKF2 fixes when it
first gets GPS; it is not SIH's home (they differ by the GPS error at that moment, decimetres). PX4 sends
it as GPS_GLOBAL_ORIGIN on request; this link asks for it (MAV_CMD_REQUEST_MESSAGE 49) on the display
link itself, every second until it comes, then every 10 s to follow an origin reset. Truth positions are
PX4's projection of the true lat/lon/alt about that origin (``frames.geodetic_to_ned``), so truth and
estimate share one frame and ``estimate - truth`` is the estimator's error. Before the origin is known
the position is recorded as nulls (with the raw lat/lon/alt).

One socket, one reader thread; decoding is pymavlink's. The recorder's ``write`` is thread-safe (a deque
append), so samples go to the flight's log as they arrive.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import select
import socket
import threading
import time
from typing import Any, Protocol

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from offboard.errors import OffboardError
from offboard.frames import geodetic_to_ned, quat_normalize
from offboard.transport.url import parse_url

log = logging.getLogger(__name__)

TOPIC = "/vehicle/ground_truth"
MSG_GPS_GLOBAL_ORIGIN = 49
MAV_CMD_REQUEST_MESSAGE = 512
OUR_SYSID = 246
OUR_COMPID = 192  # not the vehicle link's (191): another component of the same companion computer
ORIGIN_RETRY_S = 1.0
ORIGIN_REFRESH_S = 10.0
NAN3 = [math.nan, math.nan, math.nan]


class Sink(Protocol):
    """What the ground truth writes to: the flight recorder."""

    def write(self, topic: str, log_time_ns: int, msg: dict[str, Any]) -> None: ...

    def event(self, log_time_ns: int, level: str, text: str, *, t_s: float | None = None) -> None: ...


class GroundTruth:
    """Binds ``url`` (``udpin://HOST:PORT``, where PX4's SIH display link sends) and, once started with a
    sink, records every HIL_STATE_QUATERNION as ``/vehicle/ground_truth``."""

    def __init__(self, url: str) -> None:
        spec = parse_url(url)
        if spec.kind != "udpin":
            raise OffboardError(
                f"--truth {url}: must be udpin://HOST:PORT (PX4's SIH display link sends to 19410+N)"
            )
        self.url = url
        self._addr = (spec.host, spec.port)
        self._sock: socket.socket | None = None
        self._mav = mavlink2.MAVLink(None, srcSystem=OUR_SYSID, srcComponent=OUR_COMPID)
        self._mav.robust_parsing = True
        self._sink: Sink | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._peer: tuple[str, int] | None = None  # latched: the sender of the first autopilot frame
        self._vehicle: tuple[int, int] | None = None
        self.foreign = 0  # datagrams from other senders once the peer is latched (dropped)
        self.origin: tuple[float, float, float] | None = None  # lat deg, lon deg, alt m AMSL
        self.samples = 0
        self.last: dict[str, Any] | None = None

    @property
    def local_port(self) -> int:
        return int(self._sock.getsockname()[1]) if self._sock is not None else 0

    def bind(self) -> None:
        """Open the socket (a port that cannot be bound is the user's error, before anything flies)."""
        if self._sock is not None:
            return
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(self._addr)
        except OSError as exc:
            sock.close()
            raise OffboardError(f"--truth {self.url}: cannot bind: {exc.strerror or exc}") from None
        sock.setblocking(False)
        self._sock = sock

    def start(self, sink: Sink | None) -> None:
        """Start the reader thread; samples go to ``sink`` (none: only ``last`` and ``samples``)."""
        self.bind()
        self._sink = sink
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="offboard-truth", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._sink = None
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()

    def __enter__(self) -> GroundTruth:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- reader thread ----------------------------------------------------------------------------------

    def _run(self) -> None:
        sock = self._sock
        assert sock is not None
        next_request = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if self._peer is not None and self._vehicle is not None and now >= next_request:
                self._request_origin()
                next_request = now + (ORIGIN_REFRESH_S if self.origin is not None else ORIGIN_RETRY_S)
            try:
                ready, _, _ = select.select([sock], [], [], 0.1)
            except (OSError, ValueError):
                return
            if not ready:
                continue
            while True:
                try:
                    data, peer = sock.recvfrom(65535)
                except BlockingIOError:
                    break
                except OSError:
                    if self._stop.is_set():
                        return
                    break
                if self._peer is not None and peer != self._peer:
                    self.foreign += 1  # not the vehicle's display link: dropped unread
                    continue
                try:
                    msgs = self._mav.parse_buffer(data) or []
                except Exception as exc:  # a malformed datagram must never stop the reader
                    log.debug("bad frame on %s: %s", self.url, exc)
                    continue
                if self._peer is None and any(_from_autopilot(m) for m in msgs):
                    self._peer = peer  # the first autopilot frame's sender: the one peer from now on
                for msg in msgs:
                    self._handle(msg, time.time_ns())

    def _request_origin(self) -> None:
        assert self._sock is not None and self._peer is not None and self._vehicle is not None
        msg = self._mav.command_long_encode(
            *self._vehicle, MAV_CMD_REQUEST_MESSAGE, 0, MSG_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0
        )
        with contextlib.suppress(OSError):
            self._sock.sendto(msg.pack(self._mav), self._peer)

    def _handle(self, msg: Any, now_ns: int) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            return
        if self._vehicle is None and msg.get_srcComponent() == 1:
            self._vehicle = (msg.get_srcSystem(), 1)
        if mtype == "GPS_GLOBAL_ORIGIN":
            origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
            if origin != self.origin:
                was = self.origin
                self.origin = origin
                what = "local origin" if was is None else "local origin moved (EKF2 reset it)"
                self._event(
                    now_ns,
                    f"ground truth: {what}: lat {origin[0]:.7f} lon {origin[1]:.7f} alt {origin[2]:.3f} m "
                    "(GPS_GLOBAL_ORIGIN)",
                )
        elif mtype == "HIL_STATE_QUATERNION":
            self._sample(msg, now_ns)

    def _sample(self, msg: Any, now_ns: int) -> None:
        lat_deg, lon_deg, alt_m = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        o = self.origin
        p = geodetic_to_ned(lat_deg, lon_deg, alt_m, *o).tolist() if o is not None else NAN3
        sample = {
            "position_ned_m": p,
            "velocity_ned_mps": [msg.vx * 1e-2, msg.vy * 1e-2, msg.vz * 1e-2],
            "q_ned_frd": quat_normalize(np.array(msg.attitude_quaternion, dtype=float)).tolist(),
            "lat_deg": lat_deg,
            "lon_deg": lon_deg,
            "alt_m": alt_m,
        }
        self.samples += 1
        self.last = sample
        sink = self._sink
        if sink is not None:
            sink.write(TOPIC, now_ns, sample)

    def _event(self, now_ns: int, text: str) -> None:
        log.info("%s", text)
        sink = self._sink
        if sink is not None:
            sink.event(now_ns, "info", text)


def _from_autopilot(msg: Any) -> bool:
    return bool(msg.get_type() != "BAD_DATA" and msg.get_srcComponent() == 1)
