"""The wind player: flies a wind schedule (offboard/wind.py) on PX4 SIH by PARAM_SET of SIH_WIND_N /
SIH_WIND_E during the flight, and records ``/wind`` (commanded, echoed, felt) into the flight's log.

I/O only: one UDP socket to PX4's GCS link (18570+N; PX4 latches the first peer that speaks to it, so its
PARAM_VALUE echoes come back here) and one thread. Every ``1 / rate_hz`` (10 Hz) it takes the schedule's value
at the schedule's time (wall time since ``start`` times the simulation's speed factor), rounded to 0.02 m/s,
and sends a PARAM_SET (REAL32, to sysid N+1, compid 1) for each component that changed, or that PX4 has not
echoed within ``RESEND_S``: at most 20 sets/s. PX4 echoes in about 1 ms and applies a change at its next 4 ms
SIH step. The archive's README measured 40 sets/s as sustained on an idle machine; but every set makes each
PX4 module reload its parameters, and on a loaded machine (campaigns at 20 sets/s per instance, load 12-16
on 2 cores) PX4's streams then came at half rate in some runs, so the player stays at 10 Hz (gusts with
time constants of 1-2 s and the paper's d_v up to 4 rad/s are still sampled 15 times per period or more).
The GCS link's telemetry stream is read and skipped by its MAVLink header (only PARAM_VALUE frames are
decoded).

The felt wind: ``tap(recorder)`` returns the sink to give the ground truth (offboard/transport/truth.py): it
passes every sample on to the recorder and feeds ``FeltWind``.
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
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2

from offboard.errors import OffboardError
from offboard.wind import FeltWind, rounded, wind_message

log = logging.getLogger(__name__)

TOPIC = "/wind"
TRUTH_TOPIC = "/vehicle/ground_truth"
OUR_SYSID = 246
OUR_COMPID = 193  # beside the vehicle link (191) and the ground truth (192)
PARAM_VALUE_ID = 22
REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32
RATE_HZ = 10.0
RESEND_S = 0.25
CALM_WAIT_S = 1.0
NAMES = ("SIH_WIND_N", "SIH_WIND_E")


def param_value_frames(data: bytes) -> list[bytes]:
    """The PARAM_VALUE frames in a datagram, found by their MAVLink 1/2 headers (the rest is skipped)."""
    out = []
    i, n = 0, len(data)
    while i + 8 <= n:
        stx = data[i]
        if stx == 0xFD and i + 10 <= n:
            size = 10 + data[i + 1] + 2 + (13 if data[i + 2] & 1 else 0)
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        elif stx == 0xFE:
            size, msgid = 6 + data[i + 1] + 2, data[i + 5]
        else:
            i += 1
            continue
        if msgid == PARAM_VALUE_ID:
            out.append(data[i : i + size])
        i += size
    return out


class WindPlayer:
    """Plays ``schedule`` (an object with ``wind_from(t_s) -> (N, E)``) on the PX4 with ``sysid`` whose GCS
    link binds ``gcs_port``; ``mass_kg`` and ``kdv`` are SIH_MASS and SIH_KDV (for the felt wind)."""

    def __init__(
        self,
        schedule: Any,
        *,
        sysid: int,
        gcs_port: int,
        mass_kg: float,
        kdv_n_per_mps: float,
        rate_hz: float = RATE_HZ,
        speed: float = 1.0,
        host: str = "127.0.0.1",
        description: str = "",
    ) -> None:
        self.schedule = schedule
        self.description = description or "a wind schedule"
        self.sysid = int(sysid)
        self._addr = (host, int(gcs_port))
        self.period_s = 1.0 / float(rate_hz)
        self.speed = float(speed)
        self._mav = mavlink2.MAVLink(None, srcSystem=OUR_SYSID, srcComponent=OUR_COMPID)
        self._mav.robust_parsing = True
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.felt = FeltWind(mass_kg, kdv_n_per_mps)
        self.recorder: Any = None
        self.t0_s = 0.0
        self.sets = 0
        self.echoes = 0
        self.max_echo_s = 0.0
        self.error: str | None = None
        self.sent: list[float | None] = [None, None]  # last value sent per component
        self._sent_at = [0.0, 0.0]
        self.echoed: list[float | None] = [None, None]
        self.commanded = (0.0, 0.0)
        self.history: list[tuple[float, tuple[float, float], tuple[float, float] | None]] = []

    # --- lifecycle -------------------------------------------------------------------------------------

    def bind(self) -> None:
        if self._sock is not None:
            return
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self._addr[0], 0))
        except OSError as exc:
            sock.close()
            raise OffboardError(f"wind player: cannot bind a UDP socket: {exc.strerror or exc}") from None
        sock.setblocking(False)
        self._sock = sock

    def tap(self, recorder: Any) -> _TruthTap:
        """The sink for the ground truth (to the recorder, and into the felt wind); ``/wind`` goes to
        ``recorder`` too."""
        self.recorder = recorder
        return _TruthTap(self, recorder)

    def start(self, recorder: Any = None) -> None:
        """Start playing (schedule time 0 now); ``recorder`` gets ``/wind`` and an event saying what."""
        self.bind()
        if recorder is not None:
            self.recorder = recorder
            text = f"wind on PX4 SIH (sysid {self.sysid}, SIH_WIND_N/E, horizontal only): {self.description}"
            recorder.event(time.time_ns(), "info", text)
        if self._thread is None:
            self.t0_s = time.monotonic()
            self._thread = threading.Thread(target=self._run, name="offboard-wind", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop playing, set the wind back to 0 (waiting up to ``CALM_WAIT_S`` for the echo). Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._sock is not None:
            with contextlib.suppress(OffboardError, OSError):
                self._calm()
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None

    def _calm(self) -> None:
        """Both components back to 0, resent until echoed (a flight's end leaves PX4 in calm air)."""
        if all(v in (None, 0.0) for v in self.sent) and all(v in (None, 0.0) for v in self.echoed):
            return
        deadline = time.monotonic() + CALM_WAIT_S
        self.commanded = (0.0, 0.0)
        while time.monotonic() < deadline and self.echoed != [0.0, 0.0]:
            now = time.monotonic()
            for i in (0, 1):
                if self.echoed[i] != 0.0 and (self.sent[i] != 0.0 or now - self._sent_at[i] > RESEND_S):
                    self._send(i, 0.0, now)
            self._drain(0.05)
        if self.echoed != [0.0, 0.0]:
            log.warning("wind player: PX4 did not echo the wind set back to 0 within %.1f s", CALM_WAIT_S)

    def __enter__(self) -> WindPlayer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def on_truth(self, log_time_ns: int, msg: dict[str, Any]) -> None:
        v, q = msg.get("velocity_ned_mps"), msg.get("q_ned_frd")
        if v is not None and q is not None:
            with self._lock:
                self.felt.push(log_time_ns * 1e-9 * self.speed, v, q, msg.get("alt_m"))

    def summary(self) -> dict[str, Any]:
        return {"sets": self.sets, "echoes": self.echoes, "max_echo_ms": round(self.max_echo_s * 1e3, 2)}

    # --- the thread ------------------------------------------------------------------------------------

    def _run(self) -> None:
        next_tick = time.monotonic()
        while not self._stop.is_set():
            try:
                self._tick()
            except Exception as exc:  # the player must never take the flight down: say it, stop playing
                self.error = f"wind player stopped: {exc}"
                log.warning("%s", self.error)
                return
            next_tick += self.period_s
            while True:
                wait = next_tick - time.monotonic()
                if wait <= 0.0 or self._stop.is_set():
                    break
                self._drain(wait)
            if next_tick < time.monotonic() - 1.0:  # far behind (a stalled machine): do not catch up
                next_tick = time.monotonic()

    def _tick(self) -> None:
        now = time.monotonic()
        t_s = (now - self.t0_s) * self.speed
        want = rounded(self.schedule.wind_from(t_s))
        self.commanded = want
        for i in (0, 1):
            fresh = self.sent[i] != want[i]
            unechoed = self.echoed[i] != want[i] and now - self._sent_at[i] > RESEND_S
            if fresh or unechoed:
                self._send(i, want[i], now)
        with self._lock:
            felt = self.felt.estimate()
        echoed = None if None in self.echoed else (float(self.echoed[0]), float(self.echoed[1]))  # type: ignore[arg-type]
        self.history.append((t_s, want, None if felt is None else felt.from_ne_mps))
        rec = self.recorder
        if rec is not None:
            rec.write(TOPIC, time.time_ns(), wind_message(t_s, want, echoed, felt, self.sets, self.echoes))

    def _send(self, i: int, value: float, now: float) -> None:
        assert self._sock is not None
        msg = self._mav.param_set_encode(self.sysid, 1, NAMES[i].encode(), value, REAL32)
        try:
            self._sock.sendto(msg.pack(self._mav), self._addr)
        except OSError as exc:
            raise OffboardError(f"PARAM_SET {NAMES[i]} to {self._addr[0]}:{self._addr[1]}: {exc}") from None
        self.sent[i] = value
        self._sent_at[i] = now
        self.sets += 1

    def _drain(self, timeout_s: float) -> None:
        sock = self._sock
        assert sock is not None
        try:
            ready, _, _ = select.select([sock], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return
        if not ready:
            return
        while True:
            try:
                data = sock.recv(65535)
            except (BlockingIOError, OSError):
                return
            for frame in param_value_frames(data):
                self._echo(frame)

    def _echo(self, frame: bytes) -> None:
        try:
            msgs = self._mav.parse_buffer(frame) or []
        except Exception:  # a malformed frame: ignore it
            return
        for m in msgs:
            if m.get_type() != "PARAM_VALUE" or m.get_srcSystem() != self.sysid:
                continue
            name = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else str(m.param_id)
            if name in NAMES:
                i = NAMES.index(name)
                value = float(m.param_value)
                sent = self.sent[i]
                if sent is not None and self.echoed[i] != sent and math.isclose(value, sent, abs_tol=1e-4):
                    self.echoed[i] = sent  # the first echo of this set (PX4 may send more)
                    self.echoes += 1
                    self.max_echo_s = max(self.max_echo_s, time.monotonic() - self._sent_at[i])


class _TruthTap:
    """The ground truth's sink: every message to the recorder (if any), the truth samples to the player."""

    def __init__(self, player: WindPlayer, recorder: Any) -> None:
        self.player = player
        self.recorder = recorder

    def write(self, topic: str, log_time_ns: int, msg: dict[str, Any]) -> None:
        if topic == TRUTH_TOPIC:
            self.player.on_truth(log_time_ns, msg)
        if self.recorder is not None:
            self.recorder.write(topic, log_time_ns, msg)

    def event(self, log_time_ns: int, level: str, text: str, *, t_s: float | None = None) -> None:
        if self.recorder is not None:
            self.recorder.event(log_time_ns, level, text, t_s=t_s)


def player_for(
    spec: Any, *, sysid: int, gcs_port: int, mass_kg: float, kdv_n_per_mps: float, speed: float
) -> WindPlayer:
    """A bound player of ``spec`` (offboard.wind.WindSpec) for one PX4 SIH instance."""
    player = WindPlayer(
        spec.schedule(mass_kg, kdv_n_per_mps),
        sysid=sysid,
        gcs_port=gcs_port,
        mass_kg=mass_kg,
        kdv_n_per_mps=kdv_n_per_mps,
        speed=speed,
        description=spec.describe(),
    )
    player.bind()
    return player
