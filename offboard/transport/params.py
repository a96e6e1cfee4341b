"""Reading the vehicle's parameters at connect: the MAVLink parameter protocol's read side.

PARAM_REQUEST_LIST makes the vehicle stream one PARAM_VALUE per parameter, each carrying its index and the
total ``param_count``. UDP loses some; when the stream pauses (no PARAM_VALUE for ``idle_s``), every index
still missing is asked for with PARAM_REQUEST_READ, for up to ``rounds`` rounds. Everything is bounded
by ``timeout_s`` of wall time, and a vehicle that never answers costs ``2 x first_s`` (the list is sent
twice): the caller logs that and flies on (docs/vehicle.md, "Vehicle parameters").

Values: PX4 encodes integer parameters byte-wise in the float field (PARAM_ENCODE_BYTEWISE, docs/px4.md
§7); they are decoded from the frame's own four bytes (a float round-trip could quieten a NaN pattern),
so an INT32 comes back as the integer the vehicle holds.

The collector is fed on the link's reader thread (``feed``) and read on the caller's (``read_all``).
"""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

# MAV_PARAM_TYPE -> struct format of the value's bytes (byte-wise encoding)
_INT_FORMATS = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}
_INT_SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4}
MAV_PARAM_TYPE_REAL32 = 9

FIRST_S = 1.0  # the first PARAM_VALUE must come within this of the list request (then once more)
IDLE_S = 0.3  # no PARAM_VALUE for this long: the stream paused; ask for what is missing
ROUNDS = 3  # rounds of PARAM_REQUEST_READ for the missing indices
TIMEOUT_S = 10.0  # the whole read, wall time
HASH_CHECK = "_HASH_CHECK"


def decode_value(raw4: bytes, param_type: int) -> float | int:
    """A PARAM_VALUE's value from the four bytes of its ``param_value`` field."""
    raw4 = raw4[:4].ljust(4, b"\0")
    fmt = _INT_FORMATS.get(param_type)
    if fmt is None:
        return float(struct.unpack("<f", raw4)[0])
    return int(struct.unpack(fmt, raw4[: _INT_SIZES[param_type]])[0])


def value_bytes(msg: Any) -> bytes:
    """The ``param_value`` field's bytes as they came over the wire (the payload's first four bytes:
    MAVLink orders fields by size, the float first)."""
    buf = bytes(msg.get_msgbuf())
    start = 10 if buf[:1] == b"\xfd" else 6
    return buf[start : start + 4]


def param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", "replace")
    return str(raw).split("\x00", 1)[0]


@dataclass
class ParamSet:
    """What a read gave: ``values`` by name; ``count`` as the vehicle announced it (-1: no answer)."""

    values: dict[str, float | int] = field(default_factory=dict)
    count: int = -1
    missing_indices: list[int] = field(default_factory=list)
    requests: int = 0
    duration_s: float = 0.0

    @property
    def answered(self) -> bool:
        return self.count >= 0

    @property
    def complete(self) -> bool:
        return self.answered and not self.missing_indices

    def record(self) -> dict[str, Any]:
        """The ``/vehicle/parameters`` message (offboard/recording/topics.py), without ``t_s``."""
        return {
            "values": dict(sorted(self.values.items())),
            "count": self.count,
            "complete": self.complete,
            "missing_indices": list(self.missing_indices),
            "requests": self.requests,
            "duration_s": self.duration_s,
        }

    def describe(self) -> str:
        """One line for the flight's events."""
        if not self.answered:
            return (
                f"the vehicle did not answer PARAM_REQUEST_LIST ({self.requests} requests, "
                f"{self.duration_s:.1f} s); flying on without its parameters"
            )
        text = f"{len(self.values)} of {self.count} vehicle parameters read in {self.duration_s:.2f} s"
        if self.missing_indices:
            text += f"; {len(self.missing_indices)} indices never came ({self.requests} requests)"
        return text


class ParamCollector:
    """PARAM_VALUEs as they arrive, by index; thread-safe."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._cond = threading.Condition()
        self._clock = clock
        self.count = -1
        self.by_index: dict[int, tuple[str, float | int]] = {}
        self.unindexed: dict[str, float | int] = {}  # index 65535: an answer to a read by name
        self.last_rx_s = -1.0

    def feed(self, name: str, raw4: bytes, param_type: int, count: int, index: int) -> None:
        value = decode_value(raw4, param_type)
        with self._cond:
            self.last_rx_s = self._clock()
            self._cond.notify_all()
            if name == HASH_CHECK:  # PX4's hash of the whole set after the list, index 65535: no parameter
                return
            if 0 < count < 65535:
                self.count = count
            if 0 <= index < 65535:
                self.by_index[index] = (name, value)
            else:
                self.unindexed[name] = value

    def feed_message(self, msg: Any) -> None:
        """One pymavlink PARAM_VALUE."""
        self.feed(
            param_name(msg.param_id), value_bytes(msg), int(msg.param_type), msg.param_count, msg.param_index
        )

    def missing(self) -> list[int]:
        with self._cond:
            if self.count < 0:
                return []
            return [i for i in range(self.count) if i not in self.by_index]

    def values(self) -> dict[str, float | int]:
        with self._cond:
            out = dict(self.unindexed)
            out.update(dict(self.by_index.values()))
            return out

    def wait(self, timeout_s: float) -> None:
        """Until something arrives or ``timeout_s`` passes."""
        with self._cond:
            self._cond.wait(max(0.0, timeout_s))


def read_all(
    collector: ParamCollector,
    send_list: Callable[[], None],
    send_read: Callable[[int], None],
    *,
    timeout_s: float = TIMEOUT_S,
    first_s: float = FIRST_S,
    idle_s: float = IDLE_S,
    rounds: int = ROUNDS,
    cancel: Callable[[], bool] | None = None,
    clock: Callable[[], float] = time.monotonic,
) -> ParamSet:
    """Drive one read (module docstring); never longer than ``timeout_s`` (plus one wait slice)."""
    t0 = clock()
    deadline = t0 + timeout_s
    requests = 0

    def stop() -> bool:
        return clock() >= deadline or (cancel is not None and cancel())

    for _ in range(2):  # the list request, once more if nothing came
        send_list()
        requests += 1
        until = min(deadline, clock() + first_s)
        while collector.last_rx_s < 0 and clock() < until and not stop():
            collector.wait(min(0.05, until - clock()))
        if collector.last_rx_s >= 0 or stop():
            break
    if collector.last_rx_s >= 0:
        done_rounds = 0
        while not stop():
            missing = collector.missing()
            if collector.count >= 0 and not missing:
                break
            quiet = clock() - collector.last_rx_s
            if quiet < idle_s:
                collector.wait(min(0.05, idle_s - quiet))
                continue
            if done_rounds >= rounds or collector.count < 0:
                break  # the stream ended and the retries are spent (or it never said how many)
            for index in missing:
                send_read(index)
                requests += 1
            done_rounds += 1
            collector.last_rx_s = clock()  # give the answers their idle window
    return ParamSet(
        values=collector.values(),
        count=collector.count if collector.last_rx_s >= 0 else -1,
        missing_indices=collector.missing(),
        requests=requests,
        duration_s=clock() - t0,
    )
