"""A MAVLink vehicle link on pymavlink's mavutil connections (framing and CRCs are pymavlink's).

One reader thread decodes every message (and is the only reader of the socket); one heartbeat thread
sends our HEARTBEAT at 1 Hz. A position handler (``set_position_handler``) runs on the reader thread for
every new LOCAL_POSITION_NED, so a control loop goes recv -> decode -> step -> encode -> send on one thread
with no wake-up of and GIL hand-off to another. Commands are matched to their COMMAND_ACK, re-sent on
timeout (0.5 s x 3 re-sends by default, as MAVSDK) and carry the vehicle's STATUSTEXTs as their reasons.
Every frame in and out can be passed to a raw hook (the recorder); an incoming position's frame only after
the position handler has run.

Identity: we send HEARTBEAT type MAV_TYPE_GCS (6), autopilot MAV_AUTOPILOT_INVALID (8) from sysid 246,
compid 191 (onboard computer). Type GCS is what PX4 counts as a ground-station link (docs/px4.md §6:
MAV_TYPE_ONBOARD_CONTROLLER counts only from the vehicle's own sysid), as MAVSDK does.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import os
import select
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from offboard.errors import NoVehicle, OffboardError
from offboard.transport import params as vehicle_params
from offboard.transport.commands import FutureCommand, PendingAck, StatusTextJoiner, send_until_acked
from offboard.transport.link import (
    MAV_AUTOPILOT_PX4,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_FRAME_LOCAL_NED,
    TYPE_MASK_ACCEL_ONLY,
    TYPE_MASK_POS_VEL_ACCEL,
    CommandResult,
    MavResult,
    RawHook,
    Telemetry,
    TextHook,
    evolve,
)
from offboard.transport.signing import ClientSigning, SigningError
from offboard.transport.udpin import LatchedUdpIn
from offboard.transport.url import ConnectionSpec, parse_url

log = logging.getLogger(__name__)

OUR_SYSID = 246
OUR_COMPID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
NAN3 = (math.nan, math.nan, math.nan)
CATCH_UP = 3  # at most this many positions behind are each answered; further behind skips to the newest


class MavlinkLink:
    """``VehicleLink`` over MAVLink. ``time_scale`` = vehicle seconds per wall second (sim speed)."""

    def __init__(
        self,
        url: str,
        *,
        source_system: int = OUR_SYSID,
        source_component: int = OUR_COMPID,
        command_timeout_s: float = 0.5,
        command_retries: int = 3,
        raw_hook: RawHook | None = None,
        text_hook: TextHook | None = None,
        control_priority: int = 0,
        vehicle_sysid: int | None = None,
        signing_key: bytes | None = None,
    ) -> None:
        self.spec: ConnectionSpec = parse_url(url)
        # None: the first PX4 autopilot heard is the vehicle; a number: only that sysid (several vehicles
        # can send to one port: PX4 SITL instances above 9 all send their API link to 14549)
        self._want_sysid = vehicle_sysid
        self.url = url
        self.raw_hook = raw_hook
        self.text_hook = text_hook
        self._src = (source_system, source_component)
        self._cmd_timeout_s = command_timeout_s
        self._cmd_retries = command_retries
        self._conn: Any = None
        self._signing_key = signing_key  # MAVLink 2 signing (docs/signing.md); None: we sign nothing
        self._signing: ClientSigning | None = None
        self._lock = threading.Lock()  # guards the telemetry snapshot and the pending commands
        self._cond = threading.Condition(self._lock)
        self._send_lock = threading.Lock()
        self._tel = Telemetry()
        self._target: tuple[int, int] = (1, 1)
        self._pending: dict[int, PendingAck] = {}
        self._texts: deque[tuple[float, int, str]] = deque(maxlen=64)
        self._statustexts = StatusTextJoiner()
        self._stop = threading.Event()
        self._hb_wake = threading.Event()
        self._threads: list[threading.Thread] = []
        self._executor: ThreadPoolExecutor | None = None
        self._last_pos_boot_ms: int | None = None
        self._pos_hist: deque[Telemetry] = deque(maxlen=CATCH_UP)
        self._on_position: Callable[[Telemetry], None] | None = None
        self.messages_in = 0
        self.autopilot_version = ""  # "major.minor.patch" from AUTOPILOT_VERSION, once requested
        self.messages_out = 0
        self._params: vehicle_params.ParamCollector | None = None  # while read_parameters runs
        # > 0: the reader thread (it runs the position handler: the control step) asks for SCHED_FIFO at
        # this priority; ``scheduling`` says what it got.
        self._control_priority = int(control_priority)
        self.scheduling = "normal"

    # --- lifecycle -----------------------------------------------------------------------------------

    @property
    def local_port(self) -> int:
        """The bound local UDP port (useful with ``udpin://127.0.0.1:0``)."""
        sock = getattr(self._conn, "port", None)
        if sock is not None and hasattr(sock, "getsockname"):
            return int(sock.getsockname()[1])
        return 0

    def bind(self) -> None:
        """Create the connection (bind/connect) without waiting for the vehicle."""
        if self._conn is not None:
            return
        spec = self.spec
        kwargs: dict[str, Any] = {
            "source_system": self._src[0],
            "source_component": self._src[1],
            "dialect": "development",  # what PX4 builds with (CURRENT_MODE, AVAILABLE_MODES, ...)
            "autoreconnect": False,
            "retries": 1,
        }
        if spec.kind == "serial":
            kwargs["baud"] = spec.baud
        try:
            if spec.kind == "udpin":  # one peer, not pymavlink's set of every sender (udpin.py)
                mavutil.set_dialect(kwargs["dialect"])
                self._conn = LatchedUdpIn(
                    spec.host, spec.port, source_system=self._src[0], source_component=self._src[1]
                )
            else:
                with contextlib.redirect_stdout(io.StringIO()):  # pymavlink prints TCP retries to stdout
                    self._conn = mavutil.mavlink_connection(spec.mavutil, **kwargs)
        except OSError as exc:
            raise OffboardError(f"cannot open {self.url}: {exc.strerror or exc}") from None
        except Exception as exc:  # pymavlink raises bare Exceptions for some device errors
            raise OffboardError(f"cannot open {self.url}: {exc}") from None
        self._conn.mav.robust_parsing = True
        self._signing = ClientSigning(self._conn, self._signing_key, self._send_lock)
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="offboard-cmd")
        for name, fn in (("offboard-rx", self._reader), ("offboard-hb", self._heartbeats)):
            t = threading.Thread(target=fn, name=name, daemon=True)
            t.start()
            self._threads.append(t)

    def open(self, timeout_s: float) -> Telemetry:
        self.bind()
        deadline = time.monotonic() + timeout_s
        signing = self._signing
        with self._cond:
            while self._tel.heartbeat_count == 0:
                left = deadline - time.monotonic()
                if left <= 0 or self._stop.is_set() or (signing and signing.refusal(False)):
                    break
                self._cond.wait(min(left, 0.1))
            tel = self._tel
        why = signing.refusal(tel.heartbeat_count > 0) if signing else None
        if why:  # the vehicle's signing and ours do not match: say so, rather than time out
            raise SigningError(f"{self.url}: {why}")
        if tel.heartbeat_count == 0:
            raise NoVehicle(f"no PX4 autopilot heartbeat on {self.url} within {timeout_s:g} s")
        return tel

    def close(self) -> None:
        self._stop.set()
        self._hb_wake.set()
        for t in self._threads:
            t.join(timeout=1.0)
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
        if self._conn is not None:
            with contextlib.suppress(OSError):
                self._conn.close()

    # --- reading ---------------------------------------------------------------------------------------

    def _set_scheduling(self) -> None:
        """On the reader thread: SCHED_FIFO at ``control_priority`` if asked and permitted. A waking
        real-time thread runs at once instead of after the running process's time slice (the runner at
        250 Hz here: latency p50 0.37-0.43 ms at normal priority, 0.29-0.32 ms at SCHED_FIFO). It sleeps
        in select() between positions, so it takes little CPU; the kernel's RT throttling still leaves
        others 5 % of a core if it ever spins."""
        prio = self._control_priority
        if prio <= 0:
            return
        if not hasattr(os, "sched_setscheduler"):
            self.scheduling = "normal (no SCHED_FIFO on this platform)"
            return
        try:
            os.sched_setscheduler(threading.get_native_id(), os.SCHED_FIFO, os.sched_param(prio))
        except PermissionError:
            self.scheduling = (
                f"normal (SCHED_FIFO {prio} not permitted: needs root, CAP_SYS_NICE or an rtprio limit)"
            )
            return
        except OSError as exc:
            self.scheduling = f"normal (SCHED_FIFO {prio} refused: {exc.strerror or exc})"
            return
        self.scheduling = f"SCHED_FIFO {prio}"

    def _reader(self) -> None:
        self._set_scheduling()
        conn = self._conn
        fd = conn.fd
        while not self._stop.is_set():
            try:
                msg = self._recv_msg(conn)
            except (OSError, ValueError) as exc:
                if self._stop.is_set():
                    return
                log.debug("recv failed: %s", exc)
                time.sleep(0.01)
                continue
            except Exception as exc:  # a malformed frame must never kill the reader
                log.debug("bad frame: %s", exc)
                continue
            if msg is None:
                try:
                    if fd is not None:
                        select.select([fd], [], [], 0.1)
                    else:
                        time.sleep(0.001)
                except (OSError, ValueError):
                    if self._stop.is_set():
                        return
                    time.sleep(0.01)
                continue
            tel = self._handle(msg)
            if tel is not None:  # a new position: the hot path, before anything else
                handler = self._on_position
                if handler is not None:
                    try:
                        handler(tel)
                    except Exception:  # a failing handler must never kill the reader
                        log.exception("position handler failed")
                with self._cond:
                    self._cond.notify_all()
                if handler is None:
                    # A new position woke a control loop waiting in wait_position: hand it the GIL now
                    # rather than after the interpreter's switch interval.
                    time.sleep(0)
            self._raw_in(msg)  # the recorder's copy of the frame only after the control step

    @staticmethod
    def _recv_msg(conn: Any) -> Any:
        """The next message, or None when no more bytes are waiting: mavutil's ``recv_msg`` without its
        per-message bookkeeping (``post_message``: per-sysid message tables, loss counters and flight-mode
        strings this link never reads; 13 us a message in flight, paid for every message that arrives just
        before a position). Framing, CRC and decoding stay pymavlink's ``parse_char``."""
        mav = conn.mav
        if mav.buf_len() >= 8:  # a datagram holding several frames: its next one, before another is read
            msg = mav.parse_char(b"")  # (so a message's sender is the datagram's: ``last_from``)
            if msg is not None:
                return msg
        while True:
            data = conn.recv(mav.bytes_needed())
            if data and conn.first_byte:
                conn.auto_mavlink_version(data)
            msg = mav.parse_char(data)  # also parses what an earlier datagram left in the buffer
            if msg is not None or not data:
                return msg

    def _raw_in(self, msg: Any) -> None:
        hook = self.raw_hook
        if hook is None:
            return
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            return
        try:
            hook(
                "in",
                bytes(msg.get_msgbuf()),
                msg.get_msgId(),
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                msg.get_seq(),
                mtype,
            )
        except Exception:  # the recorder must never break the link
            log.exception("raw hook failed")

    def input_pending(self) -> bool:
        """True when bytes from the vehicle are waiting to be read (a zero-timeout poll of the socket; any
        thread). The recorder's writer stops its window on it, so the reader gets the GIL at once."""
        fd = getattr(self._conn, "fd", None)
        if fd is None:
            return False
        try:
            return bool(select.select([fd], [], [], 0)[0])
        except (OSError, ValueError):
            return False

    def set_position_handler(self, handler: Callable[[Telemetry], None] | None) -> None:
        """Call ``handler(telemetry)`` on the reader thread for every new LOCAL_POSITION_NED, in order, after
        the snapshot has been updated and before ``wait_position`` waiters wake. It must not block on the
        link (no ``command``: its ACK comes through this thread); ``command_async`` and sends are fine.
        ``None`` removes it; once this returns, a removed handler is no longer called for new positions
        (one already running may finish)."""
        self._on_position = handler

    def _handle(self, msg: Any) -> Telemetry | None:
        """Update the snapshot from one message; the new snapshot when it was a new LOCAL_POSITION_NED.
        Waiters are notified by the caller for positions (after the position handler), here otherwise.
        Only the vehicle's messages count (its sysid, once its first heartbeat chose it)."""
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            if self._signing is not None:
                self._signing.rejected(msg)  # a HEARTBEAT turned away by signing tells why none arrive
            return None
        now = time.monotonic()
        self.messages_in += 1
        with self._cond:
            if mtype == "HEARTBEAT":
                self._on_heartbeat(msg, now)
                return None
            if msg.get_srcSystem() != self._target[0] or self._tel.heartbeat_count == 0:
                return None
            handler = _HANDLERS.get(mtype)
            return handler(self, msg, now) if handler is not None else None

    def _on_heartbeat(self, msg: Any, now: float) -> None:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        ours = sysid != 0 and self._want_sysid in (None, sysid)
        if not (compid == 1 and msg.autopilot == MAV_AUTOPILOT_PX4 and ours):
            return
        tel = self._tel
        if tel.heartbeat_count == 0:
            self._target = (sysid, compid)
            latch = getattr(self._conn, "latch", None)
            if latch is not None:  # udpin: the vehicle's address is the one peer from now on
                latch(self._conn.last_from)
            self._hb_wake.set()  # answer at once: the vehicle latches its first peer
        if sysid != self._target[0]:
            return
        if self._signing is not None:
            self._signing.heartbeat(msg)
        self._tel = evolve(
            tel,
            heartbeat_count=tel.heartbeat_count + 1,
            autopilot=msg.autopilot,
            vehicle_type=msg.type,
            sysid=sysid,
            base_mode=msg.base_mode,
            custom_mode=msg.custom_mode,
            system_status=msg.system_status,
            heartbeat_mono_s=now,
        )
        self._cond.notify_all()

    def _on_local_position(self, msg: Any, now: float) -> Telemetry | None:
        if self._last_pos_boot_ms == msg.time_boot_ms:
            return None  # a duplicate, not new telemetry
        self._last_pos_boot_ms = msg.time_boot_ms
        tel = self._tel
        new = self._tel = evolve(
            tel,
            position_seq=tel.position_seq + 1,
            time_boot_ms=msg.time_boot_ms,
            position_ned_m=np.array((msg.x, msg.y, msg.z)),
            velocity_ned_mps=np.array((msg.vx, msg.vy, msg.vz)),
            position_mono_s=now,
        )
        self._pos_hist.append(new)
        return new

    def _on_attitude(self, msg: Any, now: float) -> None:
        self._tel = evolve(self._tel, q_ned_frd=np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float))

    def _on_autopilot_version(self, msg: Any, now: float) -> None:
        sw = int(msg.flight_sw_version)
        self.autopilot_version = f"{(sw >> 24) & 0xFF}.{(sw >> 16) & 0xFF}.{(sw >> 8) & 0xFF}"

    def _on_extended_sys_state(self, msg: Any, now: float) -> None:
        self._tel = evolve(self._tel, landed_state=msg.landed_state)

    def _on_sys_status(self, msg: Any, now: float) -> None:
        v = msg.voltage_battery / 1000.0 if msg.voltage_battery != 65535 else math.nan
        self._tel = evolve(self._tel, battery_v=v, battery_remaining=msg.battery_remaining)

    def _on_param_value(self, msg: Any, now: float) -> None:
        collector = self._params
        if collector is not None and msg.get_srcComponent() == self._target[1]:
            collector.feed_message(msg)

    def _on_command_ack(self, msg: Any, now: float) -> None:
        p = self._pending.get(msg.command)
        tgt_ok = getattr(msg, "target_system", 0) in (0, self._src[0])
        if p is None or msg.get_srcComponent() != self._target[1] or not tgt_ok:
            return
        if msg.result == MavResult.IN_PROGRESS:
            p.in_progress = True
        else:
            p.result = msg.result
            p.event.set()

    def _on_statustext(self, msg: Any, now: float) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
        whole = self._statustexts.join(getattr(msg, "id", 0), text.rstrip("\x00"))
        if whole is None:
            return  # a chunk of a longer text: the rest follows
        text = whole.strip()
        self._texts.append((now, msg.severity, text))
        th = self.text_hook
        if th is not None:
            try:
                th(msg.severity, text)
            except Exception:
                log.exception("text hook failed")

    @property
    def foreign_datagrams(self) -> int:
        """Datagrams from addresses other than the vehicle's, dropped (udpin; 0 on other links)."""
        return int(getattr(self._conn, "foreign", 0))

    def silence_hint(self) -> str:
        """After no PX4 heartbeat came: what the socket saw, and what that probably means ("" if
        nothing to add). Appended to the "no PX4 autopilot heartbeat" error."""
        conn = self._conn
        got = getattr(conn, "datagrams_in", None)
        if got is None:
            return ""
        if got == 0:
            return (
                f"; nothing at all arrived on port {conn.bound[1]}: the vehicle is not running or "
                "sends elsewhere. A vehicle answers only the first address that sent to its port (PX4 "
                "and sim_bridge latch it): if another program sent to it first, it talks to that "
                "program now; restart the vehicle (docs/signing.md)"
            )
        want = f" from sysid {self._want_sysid}" if self._want_sysid is not None else ""
        return f"; {got} datagram(s) arrived, none with a PX4 autopilot heartbeat{want}"

    # --- telemetry ---------------------------------------------------------------------------------------

    def snapshot(self) -> Telemetry:
        with self._lock:
            return self._tel

    def wait_position(self, after_seq: int, timeout_s: float) -> Telemetry:
        """The snapshot of the next position after ``after_seq``. When the caller fell behind by a few samples
        (two arrived in one burst), it gets each in turn, so every sample is one control step with its own
        dt; when it is further behind than ``CATCH_UP`` samples it skips to the newest (never lags)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._tel.position_seq <= after_seq and not self._stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(left)
            latest = self._tel
            if latest.position_seq - after_seq > 1 and latest.position_seq - after_seq <= CATCH_UP:
                for old in self._pos_hist:
                    if old.position_seq == after_seq + 1:
                        # the older sample, with the newest heartbeat/status fields
                        return evolve(
                            latest,
                            position_seq=old.position_seq,
                            time_boot_ms=old.time_boot_ms,
                            position_ned_m=old.position_ned_m,
                            velocity_ned_mps=old.velocity_ned_mps,
                            position_mono_s=old.position_mono_s,
                        )
            return latest

    # --- sending -------------------------------------------------------------------------------------------

    def _send(self, msg: Any) -> None:
        with self._send_lock:
            self._conn.mav.send(msg)
            self.messages_out += 1
            hook = self.raw_hook
            if hook is not None:
                try:
                    hook(
                        "out",
                        bytes(msg.get_msgbuf()),
                        msg.get_msgId(),
                        self._src[0],
                        self._src[1],
                        msg.get_seq(),
                        msg.get_type(),
                    )
                except Exception:
                    log.exception("raw hook failed")

    def _heartbeats(self) -> None:
        while not self._stop.is_set():
            with contextlib.suppress(OSError, ValueError):
                self._send(
                    self._conn.mav.heartbeat_encode(
                        MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE
                    )
                )
            self._hb_wake.wait(1.0)
            self._hb_wake.clear()

    def send_accel_ned(self, accel_ned_mps2: np.ndarray, time_boot_ms: int) -> None:
        self._send_target(TYPE_MASK_ACCEL_ONLY, NAN3, NAN3, accel_ned_mps2, time_boot_ms)

    def send_position_target_ned(
        self, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray, accel_ned_mps2: np.ndarray, time_boot_ms: int
    ) -> None:
        self._send_target(
            TYPE_MASK_POS_VEL_ACCEL,
            (float(pos_ned_m[0]), float(pos_ned_m[1]), float(pos_ned_m[2])),
            (float(vel_ned_mps[0]), float(vel_ned_mps[1]), float(vel_ned_mps[2])),
            accel_ned_mps2,
            time_boot_ms,
        )

    def _send_target(
        self,
        type_mask: int,
        pos: tuple[float, float, float],
        vel: tuple[float, float, float],
        accel_ned_mps2: np.ndarray,
        time_boot_ms: int,
    ) -> None:
        a = accel_ned_mps2
        sysid, compid = self._target
        msg = self._conn.mav.set_position_target_local_ned_encode(
            int(time_boot_ms) & 0xFFFFFFFF,
            sysid,
            compid,
            MAV_FRAME_LOCAL_NED,
            type_mask,
            *pos,
            *vel,
            float(a[0]),
            float(a[1]),
            float(a[2]),
            math.nan,
            math.nan,
        )
        self._send(msg)

    def command(self, command: int, params: Sequence[float]) -> CommandResult:
        p = list(params) + [math.nan] * (7 - len(params))
        pend = PendingAck(command)
        t0 = time.monotonic()
        with self._lock:
            self._pending[command] = pend

        def send_try(confirmation: int) -> None:
            sysid, compid = self._target
            msg = self._conn.mav.command_long_encode(sysid, compid, command, min(confirmation, 255), *p[:7])
            self._send(msg)

        try:
            tries = send_until_acked(send_try, pend, self._cmd_timeout_s, self._cmd_retries, self._stop)
        finally:
            with self._lock:
                self._pending.pop(command, None)
        if pend.result is None:
            return CommandResult(command, MavResult.TIMEOUT, self._texts_since(t0), tries)
        result = MavResult(pend.result) if pend.result in MavResult._value2member_map_ else MavResult.FAILED
        if result is not MavResult.ACCEPTED:
            # PX4 sends its reason as STATUSTEXT around the ACK; give it a moment to arrive.
            end = time.monotonic() + 0.2
            while not self._texts_since(t0) and time.monotonic() < end:
                time.sleep(0.01)
        return CommandResult(command, result, self._texts_since(t0), tries)

    def _texts_since(self, t0: float) -> tuple[str, ...]:
        with self._lock:
            return tuple(text for (t, sev, text) in self._texts if t >= t0 - 0.05 and sev <= 4)

    def command_async(self, command: int, params: Sequence[float]) -> FutureCommand:
        assert self._executor is not None, "open() first"
        return FutureCommand(self._executor.submit(self.command, command, params))

    def read_parameters(
        self, timeout_s: float = vehicle_params.TIMEOUT_S, cancel: Callable[[], bool] | None = None
    ) -> vehicle_params.ParamSet:
        """The vehicle's parameters (PARAM_REQUEST_LIST, then reads of what is missing; bounded by
        ``timeout_s``: offboard/transport/params.py). Not from a position handler (answers come through
        the reader thread)."""
        collector = self._params = vehicle_params.ParamCollector()
        sysid, compid = self._target
        mav = self._conn.mav
        try:
            return vehicle_params.read_all(
                collector,
                lambda: self._send(mav.param_request_list_encode(sysid, compid)),
                lambda index: self._send(mav.param_request_read_encode(sysid, compid, b"", index)),
                timeout_s=timeout_s,
                cancel=cancel,
            )
        finally:
            self._params = None

    def set_message_interval(self, msgid: int, rate_hz: float) -> CommandResult:
        interval_us = 1e6 / rate_hz if rate_hz > 0 else -1.0
        return self.command(
            MAV_CMD_SET_MESSAGE_INTERVAL, [float(msgid), interval_us, 0.0, 0.0, 0.0, 0.0, 0.0]
        )


# message type -> MavlinkLink handler (the vehicle's messages after its first heartbeat; HEARTBEAT apart)
_HANDLERS: dict[str, Callable[[MavlinkLink, Any, float], Telemetry | None]] = {
    "LOCAL_POSITION_NED": MavlinkLink._on_local_position,
    "ATTITUDE_QUATERNION": MavlinkLink._on_attitude,
    "AUTOPILOT_VERSION": MavlinkLink._on_autopilot_version,
    "EXTENDED_SYS_STATE": MavlinkLink._on_extended_sys_state,
    "SYS_STATUS": MavlinkLink._on_sys_status,
    "PARAM_VALUE": MavlinkLink._on_param_value,
    "COMMAND_ACK": MavlinkLink._on_command_ack,
    "STATUSTEXT": MavlinkLink._on_statustext,
}
