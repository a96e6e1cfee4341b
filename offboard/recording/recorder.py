"""The flight recorder: one MCAP file per flight, written by a background thread.

The caller's side (``write``, ``event``, ``mavlink``, ``pose``) only appends a small tuple to a bounded
deque: no JSON, no compression, no file I/O, no lock. A full queue drops the message and counts it
(``rec.dropped``); the writer thread logs the drops and records them as a warning on ``/events``.

Crash safety: the writer thread closes the MCAP chunk in progress and flushes (and fsyncs) the file
every ``flush_interval_s`` (0.5 s by default), so a process killed with SIGKILL loses at most the messages
of the last half second plus whatever was still queued; ``offboard recover`` / the reader salvage the rest.
Chunks are zstd-compressed and at most ``chunk_size`` bytes (256 KiB) before compression.

Pacing (a periodic control loop in the same process): the loop calls ``pace(until, busy)`` after each
step to say it is idle until ``until`` (``time.monotonic()``) or until ``busy()`` says its next input is
waiting (a socket poll: telemetry jitters; from sim_bridge at 250 Hz one position in ten comes within
2.25 ms of the one before). While such calls keep coming, the writer works only in those windows (it
waits for the next one otherwise, asking nothing of the GIL) and closes a chunk only when the window has
room for it, so it does not hold the interpreter when the loop's next telemetry arrives. Chunks then
close after at most ``PACED_CHUNK_MESSAGES`` messages (a close costs ~1.2 us a message of mcap's
Python). Without ``pace`` calls for ``PACE_LAPSE_S`` it writes freely again.

``finish(summary)`` is idempotent and thread-safe: it drains the queue, writes the "summary" metadata,
the MCAP summary section and footer, and closes the file. An ``atexit`` hook finishes a recorder that
its owner forgot (normal interpreter exit, including after an unhandled exception or SIGINT's
KeyboardInterrupt); SIGTERM needs the owner's handler to turn it into an exception or a call to finish.
"""

from __future__ import annotations

import atexit
import collections
import contextlib
import logging
import math
import os
import re
import socket
import threading
import time
import weakref
from collections.abc import Callable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from offboard.errors import LogError
from offboard.recording.encoding import (
    as_str_map,
    encode_json,
    event_message,
    mavlink_message,
    pose_messages,
    stamp,
)
from offboard.recording.topics import (
    GLOBAL_POSITION_INT_ID,
    LOCATION_FIX_INTERVAL_NS,
    TOPICS,
    TopicSpec,
    generic_spec,
    location_fix,
)

log = logging.getLogger(__name__)

CHUNK_SIZE_BYTES = 256 * 1024
FLUSH_INTERVAL_S = 0.5
QUEUE_SIZE = 50_000
PROFILE = ""  # JSON + JSON Schema needs no MCAP profile
LIBRARY = "offboard-recorder"

# The writer thread works in slices of at most _SLICE_S, then sleeps _YIELD_S (a real sleep: a sleep of 0
# can re-take the GIL at once) so a control loop that woke up meanwhile gets the GIL within ~0.1 ms.
_SLICE_S = float(os.environ.get("OFFBOARD_REC_SLICE_S", "0.0001"))
_YIELD_S = float(os.environ.get("OFFBOARD_REC_YIELD_S", "0.00005"))
_IDLE_POLL_S = 0.002
PACE_LAPSE_S = 0.1  # no pace() call for this long: the loop stopped pacing, write freely
PACED_BACKLOG = 5_000  # paced, with more than this queued: write on past the window (never drop for it)
PACED_CHUNK_MESSAGES = 200  # paced: close a chunk by this many messages (~0.25 ms), so it fits a window
_FLUSH_COST_S_PER_MSG = 1.5e-6  # first guess of a chunk close's cost per message; then measured
MAX_LOG_TIME_NS = (1 << 63) - 1  # what a reader's signed 64-bit time holds
DERIVED_MAX_S = 1.0  # on the flight clock, a message's derived t_s is at most this far from the latest step's

_KIND_MSG = 0
_KIND_EVENT = 1
_KIND_MAVLINK = 2
_KIND_POSE = 3


def default_log_path(
    plan_name: str, logs_dir: str | Path = "flights/logs", now: datetime | None = None
) -> Path:
    """``flights/logs/YYYYMMDDTHHMMSSZ_<plan>.mcap`` (UTC), creating the directory.

    ``plan_name`` may be a plan path: its stem is used; characters unsafe in file names become ``_``.
    If that name is taken (two flights in one second), ``_1``, ``_2``... is appended.
    """
    stem = Path(plan_name).stem if plan_name else "flight"
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", stem).strip("._") or "flight"
    stamp = (now or datetime.now(UTC)).strftime("%Y%m%dT%H%M%SZ")
    directory = Path(logs_dir)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogError(f"{directory}: cannot create the log directory: {exc.strerror or exc}") from None
    path = directory / f"{stamp}_{stem}.mcap"
    n = 1
    while path.exists():
        path = directory / f"{stamp}_{stem}_{n}.mcap"
        n += 1
    return path


class LogClock:
    """The MCAP log time of a flight's messages (Foxglove's timeline).

    ``wall``: the wall-clock receive or send time the caller gives (Contract 4). ``flight``: the flight's own
    clock, ``t_s`` on the vehicle, so that a flight that ran faster than real time (in process, sim_bridge at
    ``--speed`` > 1, a campaign) plays back at its real pace: log time = the wall time when the flight clock
    took over + (t_s - t_s then). ``auto`` (the default): the wall clock until DECIDE_AFTER_S of flight time
    have passed, then the flight clock if it ran at least FASTER times faster than the wall clock meanwhile,
    else the wall clock for good; the timeline stays continuous at the switch.

    ``explicit`` is a message's own ``t_s`` (the owner's step time), which decides; every message's log time
    then follows its ``t_s``, which for a message without one (raw MAVLink frames, events the owner did not
    stamp) the recorder derives from the latest explicit pair and the wall clock since, scaled by ``speed``.
    """

    DECIDE_AFTER_S = 1.0
    FASTER = 1.5

    def __init__(self, mode: str = "auto") -> None:
        if mode not in ("auto", "wall", "flight"):
            raise ValueError(f"log clock must be auto, wall or flight, got {mode!r}")
        self.mode = mode
        self.clock = "wall" if mode == "wall" else ""  # "" until decided
        self.speed = 1.0  # flight seconds per wall second, measured when the flight clock took over
        self._first: tuple[int, float] | None = None  # the first explicit (wall_ns, t_s)
        self._base: tuple[int, float] = (0, 0.0)  # (log time, t_s) when the flight clock took over
        self._last = 0  # the last log time given on the flight clock

    def explicit(self, wall_ns: int, t_s: float) -> None:
        """A message's own flight time: feeds the decision and the mapping."""
        if not math.isfinite(t_s) or self.clock:
            return
        if self._first is None:
            self._first = (wall_ns, t_s)
            if self.mode == "flight":
                self._take_over(wall_ns, t_s, 1.0)
            return
        ns0, t0 = self._first
        if t_s <= t0:  # the flight clock has not moved (connecting: phases at t_s 0): measure from here
            self._first = (wall_ns, t_s)
        elif t_s - t0 >= self.DECIDE_AFTER_S:
            speed = (t_s - t0) / max((wall_ns - ns0) * 1e-9, 1e-9)
            if speed >= self.FASTER:
                self._take_over(wall_ns, t_s, speed)
            else:
                self.clock = "wall"

    def _take_over(self, wall_ns: int, t_s: float, speed: float) -> None:
        self.clock, self.speed, self._base, self._last = "flight", speed, (wall_ns, t_s), wall_ns

    def log_time(self, wall_ns: int, t_s: float) -> int:
        """The log time of a message received or sent at ``wall_ns`` with flight time ``t_s``."""
        if self.clock != "flight":
            return wall_ns
        if math.isfinite(t_s):  # never back: a frame derived ahead of the next step's t_s (the wall clock
            base_ns, base_t = self._base  # scaled by a measured speed) must not let later ones sort before
            mapped = min(max(base_ns + round((t_s - base_t) * 1e9), 0), MAX_LOG_TIME_NS)
            self._last = max(self._last, mapped)  # it: log-time order stays the order of arrival
        return self._last

    def describe(self) -> str:
        if self.clock == "flight":
            return f"flight (vehicle clock t_s; the flight ran {self.speed:.3g}x faster than the wall clock)"
        return "wall (receive/send time)"


class Recorder:
    """Contract 4 (docs/architecture.md). ``log_time_ns`` is the wall-clock receive/send time
    (``time.time_ns()``), which is Foxglove's timeline, unless the flight runs faster than real time: then
    the log time follows the flight's clock (``log_clock``, LogClock; the summary's ``log_clock`` says which);
    ``t_s`` in every message is flight time on the vehicle clock. ``write`` callers
    put ``t_s`` in ``msg``; for ``event``/``mavlink``/``pose`` (and a ``msg`` without it) the recorder
    derives it from the latest (log_time_ns, t_s) pair it has seen, or passes ``t_s=`` explicitly.

    ``msg`` dicts are taken over by the recorder (values that are arrays are copied, containers are not):
    do not mutate a dict after passing it.
    """

    def __init__(
        self,
        path: str | Path,
        metadata: Mapping[str, Mapping[str, Any]] | None = None,
        plan_path: Path | None = None,
        *,
        queue_size: int = QUEUE_SIZE,
        flush_interval_s: float = FLUSH_INTERVAL_S,
        chunk_size: int = CHUNK_SIZE_BYTES,
        fsync: bool = True,
        log_clock: str = "auto",
    ) -> None:
        self.path = Path(path)
        self.log_clock = LogClock(log_clock)
        self.dropped = 0
        self.written = 0
        self.error: str | None = None
        self._queue: collections.deque[tuple[Any, ...]] = collections.deque()
        self._queue_size = int(queue_size)
        self._flush_interval_s = float(flush_interval_s)
        self._fsync = fsync
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._counts: collections.Counter[str] = collections.Counter()
        self._bad_topics: set[str] = set()
        self._finish_lock = threading.Lock()
        self._finished = False  # finish() has begun
        self._closed = False  # finish() has drained the queue: later messages come after the log's end
        self.after_close = 0  # messages given after that (e.g. a reader thread's last frames): not drops
        self._stop = threading.Event()
        self._dropped_reported = 0
        # flight-time mapping: the latest (log_time_ns, t_s) pair seen in a message
        self._time_pair: tuple[int, float] | None = None
        self._first_log_ns: int | None = None
        self._last_fix_ns = -LOCATION_FIX_INTERVAL_NS  # the last /vehicle/location's log time
        # pacing: the owner's loop is idle until _pace_until_s (monotonic); _pace_at_s: when it last said so
        self._pace_event = threading.Event()
        self._pace_until_s = 0.0
        self._pace_at_s = -math.inf
        self._pace_busy: Callable[[], bool] | None = None
        self._chunk_messages = 0  # messages in the chunk in progress
        self._flush_cost_s_per_msg = _FLUSH_COST_S_PER_MSG
        self.tap: Callable[[str, int, bytes], None] | None = None  # (topic, log_time_ns, JSON): live.py

        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "xb")  # noqa: SIM115  (closed by finish); never overwrite a log
        except FileExistsError:
            raise LogError(f"{self.path}: a log already exists there (logs are never overwritten)") from None
        except OSError as exc:
            raise LogError(f"{self.path}: cannot open the log for writing: {exc.strerror or exc}") from None
        try:
            self._writer = Writer(
                self._file,
                chunk_size=chunk_size,
                compression=CompressionType.ZSTD,
                enable_data_crcs=True,  # the DataEnd CRC: review tells a damaged log from a finished one
            )
            self._writer.start(profile=PROFILE, library=LIBRARY)
            for spec in TOPICS.values():
                self._channel(spec)
            for name, record in (metadata or {}).items():
                self._writer.add_metadata(name, as_str_map(record))
            if plan_path is not None:
                self._attach(Path(plan_path))
            self._writer.flush()
        except OSError as exc:  # a full disk or a device that takes no data
            self._file.close()
            raise LogError(f"{self.path}: cannot write the log: {exc.strerror or exc}") from None
        self._thread = threading.Thread(target=self._run, name=f"recorder:{self.path.name}", daemon=True)
        self._thread.start()
        _live.add(self)

    # --- caller side: never blocks ----------------------------------------------------------------------

    def _put(self, item: tuple[Any, ...]) -> None:
        if self._closed:
            self.after_close += 1
            return
        if len(self._queue) >= self._queue_size:
            self.dropped += 1
            return
        self._queue.append(item)

    def write(self, topic: str, log_time_ns: int, msg: dict[str, Any]) -> None:
        """Queue one message on ``topic`` (a dict matching the topic's schema, including ``t_s``)."""
        if self._closed:
            self.after_close += 1
            return
        if len(self._queue) >= self._queue_size:
            self.dropped += 1
            return
        ndarray = np.ndarray
        self._queue.append(
            (
                _KIND_MSG,
                topic,
                log_time_ns,
                {k: v.tolist() if isinstance(v, ndarray) else v for k, v in msg.items()},
            )
        )

    def event(self, log_time_ns: int, level: str, text: str, *, t_s: float | None = None) -> None:
        """A ``foxglove.Log`` on ``/events``; level is debug|info|warning|error|fatal."""
        self._put((_KIND_EVENT, "/events", int(log_time_ns), (level, str(text), t_s)))

    def mavlink(
        self,
        direction: str,
        log_time_ns: int,
        raw: bytes,
        msgid: int,
        sysid: int,
        compid: int,
        seq: int,
        *,
        name: str = "",
        t_s: float | None = None,
    ) -> None:
        """One raw MAVLink frame, lossless, on ``/mavlink/in`` or ``/mavlink/out``."""
        topic = "/mavlink/in" if direction == "in" else "/mavlink/out"
        self._put(
            (_KIND_MAVLINK, topic, int(log_time_ns), (bytes(raw), msgid, sysid, compid, seq, name, t_s))
        )

    def pose(
        self,
        log_time_ns: int,
        p_ned_m: Sequence[float],
        q_ned_frd: Sequence[float],
        *,
        t_s: float | None = None,
    ) -> None:
        """``/pose`` (foxglove.PoseInFrame in frame "ned") and ``/tf`` (enu -> ned, ned -> base_link_frd)."""
        p = [float(v) for v in p_ned_m]
        q = [float(v) for v in q_ned_frd]
        self._put((_KIND_POSE, "/pose", int(log_time_ns), (p, q, t_s)))

    def pace(self, until_s: float, busy: Callable[[], bool] | None = None) -> None:
        """The caller's loop is idle until ``until_s`` (``time.monotonic()``) or until ``busy()`` is true:
        write now, and stop by then. Call it after each step of a periodic loop (see the module's
        docstring); cheap, never blocks. ``busy`` is called from the writer thread, between messages."""
        self._pace_busy = busy
        self._pace_until_s = until_s
        self._pace_at_s = time.monotonic()
        self._pace_event.set()

    @property
    def queued(self) -> int:
        return len(self._queue)

    # --- finish ------------------------------------------------------------------------------------------

    def finish(self, summary: Mapping[str, Any] | None = None) -> Path:
        """Drain, write the "summary" metadata and the MCAP summary, close. Idempotent; never raises for
        I/O trouble (it logs it and keeps ``rec.error``)."""
        with self._finish_lock:
            if self._finished:
                return self.path
            self._finished = True
            self._stop.set()
            self._pace_event.set()  # a writer waiting for the loop's next window stops waiting
            if self._thread.is_alive() and self._thread is not threading.current_thread():
                self._thread.join()
            try:
                self._drain()  # anything the thread had not taken (or if it died)
                self._closed = True
                self._drain()  # what other threads queued while the first drain ran
                self._report_drops()
                record = {
                    "messages_written": self.written,
                    "dropped": self.dropped,
                    "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
                    "topic_counts": dict(self._counts),
                    "log_clock": self.log_clock.describe(),
                }
                record.update(summary or {})
                self._writer.flush()
                self._writer.add_metadata("summary", as_str_map(record))
                self._writer.finish()
                self._file.flush()
                if self._fsync:
                    os.fsync(self._file.fileno())
            except Exception as exc:  # disk full, closed fd, ...: keep the exit path going
                self.error = self.error or f"{self.path}: finishing the log failed: {exc}"
                log.error("%s", self.error)
            finally:
                with contextlib.suppress(OSError):
                    self._file.close()
                _live.discard(self)
            if self.dropped:
                log.warning("%s: recorder dropped %d messages (queue full)", self.path, self.dropped)
            return self.path

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.finish({"exit": "exception" if exc[0] is not None else "normal"})

    # --- writer thread -----------------------------------------------------------------------------------

    def _run(self) -> None:
        """Paced (see ``pace``): write in the loop's idle windows only. Free: drain in short slices and flush
        when due, preferably right after a burst has been written.

        Why it is shaped like this: what delays a control loop is the writer *holding* the GIL when the
        loop's telemetry arrives (the loop then waits up to a switch interval for it, at every GIL release
        in its step). Paced, the writer holds it only while the loop says it is idle; free, slices of at
        most ``_SLICE_S`` bound that delay, and the flush (closing a chunk, a few ms of Python in mcap's
        writer) is done just after the queue has been emptied, which in a periodic loop is just after a
        step, when the loop has most of a period of sleep ahead.
        """
        last_flush = time.monotonic()
        try:
            while True:
                now = time.monotonic()
                if now - self._pace_at_s < PACE_LAPSE_S and not self._stop.is_set():
                    last_flush = self._paced_window(last_flush)
                    continue
                n = self._drain_slice()
                if self._queue:  # more to do: let a waiting control loop in first
                    time.sleep(_YIELD_S)  # (a plain sleep: cheaper than an Event wait)
                    continue
                if time.monotonic() - last_flush >= self._flush_interval_s:
                    self._report_drops()
                    last_flush = self._flush()
                if self._stop.is_set():
                    return
                time.sleep(_YIELD_S if n else _IDLE_POLL_S)
        except Exception as exc:
            self.error = f"{self.path}: writing the log failed: {exc}"
            log.error("%s; further messages are dropped", self.error)
            self._queue_size = 0  # every later put counts as a drop

    def _paced_window(self, last_flush: float) -> float:
        """Wait for the loop's next idle window, write until it ends, close the chunk if due and it fits."""
        ev = self._pace_event
        if not ev.wait(PACE_LAPSE_S):
            return last_flush  # the loop stopped pacing (or is stalled): the caller writes freely
        ev.clear()
        until, busy = self._pace_until_s, self._pace_busy
        queue = self._queue
        n = 0
        while queue:
            if len(queue) <= PACED_BACKLOG and (
                time.monotonic() >= until or (busy is not None and n % 2 == 0 and busy())
            ):
                return last_flush  # the window is over: the loop's input is (about to be) there
            self._write_item(queue.popleft())
            n += 1
        now = time.monotonic()
        due = now - last_flush >= self._flush_interval_s or self._chunk_messages >= PACED_CHUNK_MESSAGES
        if due and not (busy is not None and busy()):
            fits = now + self._chunk_messages * self._flush_cost_s_per_msg < until
            overdue = now - last_flush >= 2.0 * self._flush_interval_s
            if fits or overdue:
                self._report_drops()
                return self._flush()
        return last_flush

    def _flush(self) -> float:
        """Flush, and learn what closing a chunk costs per message (the part that holds the GIL; fsync
        releases it); the time it ended."""
        n = self._chunk_messages
        t0 = time.monotonic()
        self._writer.flush()  # closes the chunk in progress, writes it and its index, flushes the stream
        self._chunk_messages = 0
        t1 = time.monotonic()
        if self._fsync:
            os.fsync(self._file.fileno())
        if n >= 50:  # smoothed
            self._flush_cost_s_per_msg = 0.8 * self._flush_cost_s_per_msg + 0.2 * (t1 - t0) / n
        return time.monotonic()

    def _drain_slice(self) -> int:
        """Write queued messages for at most ``_SLICE_S`` (holding the GIL that long)."""
        n = 0
        queue = self._queue
        end = time.perf_counter() + _SLICE_S
        while queue:
            self._write_item(queue.popleft())
            n += 1
            if n % 4 == 0 and time.perf_counter() > end:
                break
        return n

    def _drain(self, limit: int | None = None) -> int:
        n = 0
        queue = self._queue
        while queue and (limit is None or n < limit):
            self._write_item(queue.popleft())
            n += 1
        return n

    def _report_drops(self) -> None:
        if self.dropped > self._dropped_reported:
            new = self.dropped - self._dropped_reported
            self._dropped_reported = self.dropped
            text = f"recorder queue full: dropped {new} messages ({self.dropped} in total)"
            log.warning("%s: %s", self.path, text)
            now = time.time_ns()
            self._write_item((_KIND_EVENT, "/events", now, ("warning", text, None)))

    def _flight_time(self, log_time_ns: int, t_s: float | None) -> float:
        if t_s is not None:
            return float(t_s)
        if self._time_pair is not None:
            ns0, t0 = self._time_pair
            speed = self.log_clock.speed  # flight s per wall s, once the flight clock is the log's
            if speed == 1.0:
                return t0 + (log_time_ns - ns0) * 1e-9
            # a message far from the latest step on the wall clock (a drop report at finish) stays near it
            return t0 + max(-DERIVED_MAX_S, min(DERIVED_MAX_S, (log_time_ns - ns0) * 1e-9 * speed))
        if self._first_log_ns is None:
            self._first_log_ns = log_time_ns
        return (log_time_ns - self._first_log_ns) * 1e-9

    def _write_item(self, item: tuple[Any, ...]) -> None:
        kind, topic, wall_ns, payload = item
        wall_ns = int(wall_ns)
        clock = self.log_clock
        if kind == _KIND_MSG:
            msg = payload
            t_s = msg.get("t_s")
            if isinstance(t_s, int | float) and not isinstance(t_s, bool):
                self._time_pair = (wall_ns, float(t_s))
                clock.explicit(wall_ns, float(t_s))
                t = float(t_s)
            else:
                t = self._flight_time(wall_ns, None)
                msg = {"t_s": t, **msg}
            self._emit(topic, clock.log_time(wall_ns, t), msg)
        elif kind == _KIND_EVENT:
            level, text, t_s = payload
            t = self._flight_time(wall_ns, t_s)
            log_time_ns = clock.log_time(wall_ns, t)
            self._emit(topic, log_time_ns, event_message(log_time_ns, level, text, t))
        elif kind == _KIND_MAVLINK:
            raw, msgid, sysid, compid, seq, name, t_s = payload
            t = self._flight_time(wall_ns, t_s)
            log_time_ns = clock.log_time(wall_ns, t)
            self._emit(topic, log_time_ns, mavlink_message(raw, msgid, sysid, compid, seq, name, t))
            if (  # Foxglove's Map panel, at most every LOCATION_FIX_INTERVAL_NS of log time
                msgid == GLOBAL_POSITION_INT_ID
                and topic == "/mavlink/in"
                and log_time_ns - self._last_fix_ns >= LOCATION_FIX_INTERVAL_NS
            ):
                fix = location_fix(raw, stamp(log_time_ns))
                if fix is not None:
                    self._last_fix_ns = log_time_ns
                    self._emit("/vehicle/location", log_time_ns, {**fix, "t_s": t})
        elif kind == _KIND_POSE:
            p, q, t_s = payload
            t = self._flight_time(wall_ns, t_s)
            log_time_ns = clock.log_time(wall_ns, t)
            pose, tf = pose_messages(p, q, stamp(log_time_ns), t)
            self._emit("/pose", log_time_ns, pose)
            self._emit("/tf", log_time_ns, tf)

    def _emit(self, topic: str, log_time_ns: int, msg: Mapping[str, Any]) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            log.warning(
                "%s: topic %s is not in the topic list; logged with a generic schema", self.path, topic
            )
            channel = self._channel(generic_spec(topic))
        try:
            data = encode_json(msg)
        except (TypeError, ValueError) as exc:
            if topic not in self._bad_topics:  # once per topic: this can happen at the loop rate
                self._bad_topics.add(topic)
                log.warning(
                    "%s: %s message not logged (and later ones counted as drops): %s", self.path, topic, exc
                )
            self.dropped += 1
            return
        self._writer.add_message(channel, log_time_ns, data, log_time_ns, self._counts[topic] & 0xFFFFFFFF)
        self._counts[topic] += 1
        self.written += 1
        self._chunk_messages += 1
        tap = self.tap  # the live view (recording/live.py): the same bytes; a failing tap is dropped
        if tap is not None:
            try:
                tap(topic, log_time_ns, data)
            except Exception as exc:
                self.tap = None
                log.warning("%s: the live view stopped (the log goes on): %s", self.path, exc)

    # --- setup helpers ----------------------------------------------------------------------------------

    def _channel(self, spec: TopicSpec) -> int:
        schema_id = self._schemas.get(spec.schema_name)
        if schema_id is None:
            schema_id = self._writer.register_schema(
                spec.schema_name, SchemaEncoding.JSONSchema, spec.schema_bytes()
            )
            self._schemas[spec.schema_name] = schema_id
        channel_id = self._writer.register_channel(spec.topic, MessageEncoding.JSON, schema_id)
        self._channels[spec.topic] = channel_id
        return channel_id

    def _attach(self, plan_path: Path) -> None:
        try:
            data = plan_path.read_bytes()
            create_ns = plan_path.stat().st_mtime_ns
        except OSError as exc:
            raise LogError(f"{plan_path}: cannot read the plan to attach it: {exc.strerror or exc}") from None
        media = "application/toml" if plan_path.suffix == ".toml" else "application/octet-stream"
        self._writer.add_attachment(create_ns, time.time_ns(), plan_path.name, media, data)


def host_info() -> dict[str, str]:
    """Handy fields for the "run" metadata record."""
    import platform

    return {
        "host": socket.gethostname(),
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


# Recorders still open at interpreter exit are finished there (normal exit, unhandled exception, Ctrl-C).
_live: weakref.WeakSet[Recorder] = weakref.WeakSet()


@atexit.register
def _finish_live_recorders() -> None:
    for rec in list(_live):
        rec.finish({"exit": "atexit"})
