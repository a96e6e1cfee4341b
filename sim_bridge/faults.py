"""PURE seeded fault model (docs/faults.md): what a bad network or a failing vehicle does to a flight.

``parse_faults(["loss=0.05", "outage=10:2", ...])`` turns ``--fault`` tokens into a frozen
:class:`FaultSpec`; a bad token is a :class:`FaultSpecError` (a ``ValueError``) whose one-line message
names it. The spec has two halves:

* link faults, applied to every datagram (or in-process message) in each direction by a
  :class:`LinkFaults` (one per link and direction, each with its own seeded generator): ``loss``,
  ``latency``, ``jitter``, ``duplicate``, ``reorder``, ``corrupt`` and ``outage`` windows, both ways unless
  the value ends in ``@up`` (to the vehicle only: ``outage=6:8@up`` stops the setpoints but not the
  telemetry) or ``@down`` (from the vehicle only). The model
  never touches a socket: :meth:`LinkFaults.apply` takes an item and the clocks and returns the
  deliveries ``(deliver_at_s, item)``; the caller (``sim_bridge/links.py``, the in-process link) sends
  each when its time comes. ``corrupt_bytes`` flips one byte of a MAVLink frame so that its CRC fails.
* vehicle faults, run by the simulation at their time: ``freeze`` (the reported estimate stops
  changing), ``reboot``, ``mode`` (a pilot's mode change), ``motor`` (a motor stops) and ``battery`` (the
  battery goes critical: PX4's low-battery failsafe).

Clocks: every time here is simulated time in seconds. Fault windows and scheduled faults count from the
vehicle's first arming (the *fault clock*), so a fault lands at the same point of a flight however long the
client took to connect; before the first arming only the probabilistic link faults act. Latency and
jitter delay a delivery in simulated time too (at ``--speed 10`` a 100 ms latency is 10 ms of wall time),
so the controller, whose clock is the vehicle's, sees the same delay at any speed.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

__all__ = [
    "FAULT_KINDS",
    "FaultSpec",
    "FaultSpecError",
    "LinkFaults",
    "LinkSpec",
    "corrupt_bytes",
    "parse_faults",
]

T = TypeVar("T")

# kind -> (value syntax, help); the order is the order of docs/faults.md
FAULT_KINDS: dict[str, tuple[str, str]] = {
    "loss": ("P", "drop each message with probability P"),
    "latency": ("MS", "delay every message by MS milliseconds of simulated time"),
    "jitter": ("MS", "add a uniform 0..MS ms delay per message (order kept unless reorder is on)"),
    "duplicate": ("P", "deliver a message twice with probability P"),
    "reorder": ("P", "hold a message back behind the next one with probability P"),
    "corrupt": ("P", "flip one byte of a frame with probability P (its CRC fails; it is dropped)"),
    "outage": ("START:DURATION", "nothing gets through either way for DURATION s from START s"),
    "freeze": ("START:DURATION", "telemetry keeps coming but the reported position/velocity stop changing"),
    "reboot": ("T", "the autopilot restarts at T s: time_boot_ms from 0, disarmed, boot mode"),
    "mode": ("T:NAME", "a pilot switches the mode at T s (POSCTL, AUTO.LOITER, AUTO.LAND, AUTO.RTL)"),
    "motor": ("T:INDEX", "motor INDEX (1-4) stops at T s"),
    "battery": ("T", "the battery goes critical at T s: PX4's low-battery failsafe (Hold, then Return)"),
}
LINK_KINDS = ("loss", "latency", "jitter", "duplicate", "reorder", "corrupt", "outage")
PILOT_MODES = ("POSCTL", "AUTO.LOITER", "AUTO.LAND", "AUTO.RTL")
MAX_LATENCY_MS = 10000.0


class FaultSpecError(ValueError):
    """A ``--fault`` token that cannot be parsed; the message names the token."""


@dataclass(frozen=True)
class LinkSpec:
    """The link faults of one direction. Probabilities 0..1; latency and jitter in s; outage windows
    (START, DURATION) in simulated seconds on the fault clock."""

    loss: float = 0.0
    latency_s: float = 0.0
    jitter_s: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    outages: tuple[tuple[float, float], ...] = ()

    @property
    def active(self) -> bool:
        return bool(
            self.loss
            or self.latency_s
            or self.jitter_s
            or self.duplicate
            or self.reorder
            or self.corrupt
            or self.outages
        )

    def in_outage(self, clock_s: float | None) -> bool:
        return clock_s is not None and any(s <= clock_s < s + d for s, d in self.outages)


@dataclass(frozen=True)
class FaultSpec:
    """All faults of one run: the link faults ``up`` (to the vehicle) and ``down`` (from it), and the
    vehicle faults, at simulated seconds counted from the first arming."""

    up: LinkSpec = field(default_factory=LinkSpec)
    down: LinkSpec = field(default_factory=LinkSpec)
    freezes: tuple[tuple[float, float], ...] = ()
    reboots: tuple[float, ...] = ()
    modes: tuple[tuple[float, str], ...] = ()
    motors: tuple[tuple[float, int], ...] = ()
    batteries: tuple[float, ...] = ()
    tokens: tuple[str, ...] = field(default=(), compare=False)

    @property
    def link_active(self) -> bool:
        return self.up.active or self.down.active

    @property
    def vehicle_active(self) -> bool:
        return bool(self.freezes or self.reboots or self.modes or self.motors or self.batteries)

    def __bool__(self) -> bool:
        return self.link_active or self.vehicle_active

    def in_freeze(self, clock_s: float | None) -> bool:
        return clock_s is not None and any(s <= clock_s < s + d for s, d in self.freezes)

    def vehicle_events(self) -> list[tuple[float, str, object]]:
        """The scheduled vehicle faults as (fault-clock time, kind, argument), in time order."""
        ev: list[tuple[float, str, object]] = [(t, "reboot", None) for t in self.reboots]
        ev += [(t, "mode", name) for t, name in self.modes]
        ev += [(t, "motor", idx) for t, idx in self.motors]
        ev += [(t, "battery", None) for t in self.batteries]
        return sorted(ev, key=lambda e: e[0])

    def describe(self) -> str:
        return " ".join(self.tokens) or "none"


def _number(token: str, text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise FaultSpecError(f"fault {token!r}: {what} is not a number: {text!r}") from None
    if not math.isfinite(value):
        raise FaultSpecError(f"fault {token!r}: {what} must be finite, got {text!r}")
    return value


def _probability(token: str, text: str) -> float:
    p = _number(token, text, "the probability")
    if not 0.0 <= p <= 1.0:
        raise FaultSpecError(f"fault {token!r}: the probability must be in 0..1, got {text!r}")
    return p


def _time(token: str, text: str, what: str = "the time") -> float:
    t = _number(token, text, what)
    if t < 0.0:
        raise FaultSpecError(f"fault {token!r}: {what} must be >= 0 s, got {text!r}")
    return t


def _pair(token: str, text: str) -> tuple[str, str]:
    a, sep, b = text.partition(":")
    if not sep or not a or not b:
        raise FaultSpecError(f"fault {token!r}: expected {FAULT_KINDS[token.partition('=')[0]][0]}")
    return a.strip(), b.strip()


def _token_parts(token: str) -> tuple[str, str, tuple[str, ...]]:
    """(kind, VALUE, directions) of one ``KIND=VALUE[@up|@down]`` token, kind and shape checked."""
    kind, sep, value = token.partition("=")
    kind = kind.strip().lower()
    value, _, direction = value.strip().partition("@")
    value, direction = value.strip(), direction.strip().lower()
    if direction and (direction not in ("up", "down") or kind not in LINK_KINDS):
        raise FaultSpecError(
            f"fault {token!r}: only link faults take a direction, @up (to the vehicle) or @down (from it)"
        )
    if kind not in FAULT_KINDS:
        known = ", ".join(FAULT_KINDS)
        raise FaultSpecError(f"unknown fault {token!r} (known: {known})")
    if not sep or not value:
        raise FaultSpecError(f"fault {token!r}: expected {kind}={FAULT_KINDS[kind][0]}")
    return kind, value, (direction,) if direction else ("up", "down")


def _delay_s(token: str, value: str) -> float:
    ms = _number(token, value, "the delay")
    if ms < 0.0:
        raise FaultSpecError(f"fault {token!r}: the delay must be >= 0 ms, got {value!r}")
    if ms > MAX_LATENCY_MS:
        raise FaultSpecError(f"fault {token!r}: at most {MAX_LATENCY_MS:g} ms")
    return ms * 1e-3


def _window(token: str, value: str) -> tuple[float, float]:
    a, b = _pair(token, value)
    start, dur = _time(token, a, "START"), _time(token, b, "DURATION")
    if dur <= 0.0:
        raise FaultSpecError(f"fault {token!r}: DURATION must be > 0 s")
    return start, dur


def _mode(token: str, value: str) -> tuple[float, str]:
    a, b = _pair(token, value)
    name = b.upper()
    if name not in PILOT_MODES:
        raise FaultSpecError(f"fault {token!r}: mode must be one of {', '.join(PILOT_MODES)}")
    return _time(token, a), name


def _motor(token: str, value: str) -> tuple[float, int]:
    a, b = _pair(token, value)
    try:
        idx = int(b)
    except ValueError:
        raise FaultSpecError(f"fault {token!r}: INDEX must be a motor number 1-4, got {b!r}") from None
    if not 1 <= idx <= 4:
        raise FaultSpecError(f"fault {token!r}: INDEX must be a motor number 1-4, got {b!r}")
    return _time(token, a), idx


class _FaultsBuilder:
    """The faults read so far: link settings and outages per direction, vehicle faults by kind."""

    def __init__(self) -> None:
        self.link: dict[str, dict[str, object]] = {"up": {}, "down": {}}
        self.outages: dict[str, list[tuple[float, float]]] = {"up": [], "down": []}
        self.lists: dict[str, list[Any]] = {
            k: [] for k in ("freezes", "reboots", "modes", "motors", "batteries")
        }

    def add(self, token: str) -> None:
        kind, value, dirs = _token_parts(token)
        if kind in ("loss", "duplicate", "reorder", "corrupt"):
            for d in dirs:
                self.link[d][kind] = _probability(token, value)
        elif kind in ("latency", "jitter"):
            delay_s = _delay_s(token, value)
            for d in dirs:
                self.link[d][f"{kind}_s"] = delay_s
        elif kind in ("outage", "freeze"):
            window = _window(token, value)
            if kind == "freeze":
                self.lists["freezes"].append(window)
            for d in dirs if kind == "outage" else ():
                self.outages[d].append(window)
        elif kind in ("reboot", "battery"):
            self.lists["reboots" if kind == "reboot" else "batteries"].append(_time(token, value))
        elif kind == "mode":
            self.lists["modes"].append(_mode(token, value))
        else:  # motor
            self.lists["motors"].append(_motor(token, value))

    def spec(self, tokens: tuple[str, ...]) -> FaultSpec:
        up, down = (
            LinkSpec(**self.link[d], outages=tuple(sorted(self.outages[d])))  # type: ignore[arg-type]
            for d in ("up", "down")
        )
        return FaultSpec(
            up=up, down=down, **{k: tuple(sorted(v)) for k, v in self.lists.items()}, tokens=tokens
        )


def parse_faults(tokens: Sequence[str]) -> FaultSpec:
    """``--fault`` tokens (each ``KIND=VALUE``; a token may hold several, comma-separated) -> FaultSpec."""
    flat: list[str] = []
    for raw in tokens:
        flat += [t.strip() for t in str(raw).split(",") if t.strip()]
    built = _FaultsBuilder()
    for token in flat:
        built.add(token)
    return built.spec(tuple(flat))


def corrupt_bytes(data: bytes, rng: random.Random) -> bytes:
    """Flip one byte of a MAVLink frame after the start marker and before the checksum, so that the
    frame's CRC (or its framing) fails and a receiver drops it, or its message id becomes one the receiver
    does not know (a frame too short to hold a CRC is garbled whole)."""
    if len(data) < 4:
        return bytes(b ^ 0xFF for b in data)
    i = rng.randrange(1, len(data) - 2)
    out = bytearray(data)
    out[i] ^= rng.randrange(1, 256)
    return bytes(out)


class LinkFaults(Generic[T]):
    """One direction of one link. ``apply(item, now_s, clock_s)`` returns the deliveries of ``item``:
    ``[]`` (lost), ``[(t, item)]``, or more (duplicated, or a held-back item released behind it); ``t`` is
    the simulated time at which to deliver, ``>= now_s``. ``clock_s`` is the fault clock (None before the
    first arming). ``corrupt`` turns an item into a corrupted one (bytes by default; the in-process link
    passes None: a corrupted message is one the receiver's CRC check drops)."""

    def __init__(self, spec: LinkSpec, seed: int, stream: str) -> None:
        self.spec = spec
        # one generator per link and direction: a seeded run draws the same faults in the same order
        self.rng = random.Random(f"{seed}/{stream}")
        self._held: T | None = None
        self._held_set = False
        self._last_t = -math.inf
        self.counts = {"in": 0, "lost": 0, "outage": 0, "corrupted": 0, "duplicated": 0, "reordered": 0}

    def _delay(self) -> float:
        s = self.spec
        d = s.latency_s
        if s.jitter_s > 0.0:
            d += self.rng.uniform(0.0, s.jitter_s)
        return d

    def apply(
        self, item: T, now_s: float, clock_s: float | None, *, corruptible: bool = True
    ) -> list[tuple[float, T]]:
        s = self.spec
        c = self.counts
        c["in"] += 1
        if s.in_outage(clock_s):
            c["outage"] += 1
            return []
        r = self.rng
        if s.loss > 0.0 and r.random() < s.loss:
            c["lost"] += 1
            return []
        if s.corrupt > 0.0 and r.random() < s.corrupt:
            c["corrupted"] += 1
            if not (corruptible and isinstance(item, bytes | bytearray)):
                return []  # in process: the receiver's CRC check would drop it
            item = corrupt_bytes(bytes(item), r)  # type: ignore[assignment]
        t = now_s + self._delay()
        if not s.reorder:
            # jitter without reordering keeps the order, as one network path does
            t = max(t, self._last_t)
        out = [(t, item)]
        if s.duplicate > 0.0 and r.random() < s.duplicate:
            c["duplicated"] += 1
            out.append((t, item))
        if s.reorder > 0.0:
            if self._held_set:
                out.append((t, self._held))  # type: ignore[arg-type]
                self._held, self._held_set = None, False
            elif r.random() < s.reorder:
                c["reordered"] += 1
                self._held, self._held_set = item, True
                return out[1:]  # its duplicate (if any) goes now, the item after the next one
        self._last_t = t
        return out
