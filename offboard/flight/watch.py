"""What the runner knows of the vehicle beyond one telemetry snapshot (composition: it reads the link and
the monotonic clock): when it last said anything, valid or not, on the vehicle's clock; the bounded wait
for a commanded mode after an abort; the state the vehicle was left in; the Hold after an error
(docs/safety.md)."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable

from offboard.flight.failsafe import vehicle_left
from offboard.transport.link import (
    MAV_LANDED_STATE_ON_GROUND,
    MAV_LANDED_STATE_UNDEFINED,
    Telemetry,
    VehicleLink,
)

log = logging.getLogger(__name__)

MODE_CONFIRM_S = 3.0  # vehicle seconds for the heartbeat to show the abort command's mode


class VehicleWatch:
    """Stamps on the vehicle clock: a link may give that clock (``vehicle_clock_s()``: the in-process link
    in tests, simulated seconds); otherwise it is the monotonic clock times ``speed``."""

    def __init__(self, link: VehicleLink, speed: float) -> None:
        self.link = link
        self.speed = speed
        self._clock: Callable[[], float] | None = getattr(link, "vehicle_clock_s", None)
        self.valid_stamp: float | None = None  # the last valid position (its age: link loss)
        self.rx_stamp: float | None = None  # the last position received, valid or not
        self.hb_count = 0
        self.hb_stamp: float | None = None  # the last new heartbeat

    def now(self) -> float:
        f = self._clock
        return f() if f is not None else time.monotonic() * self.speed

    def stamp(self, mono_s: float) -> float:
        """A monotonic receive time on the vehicle clock (with the link's own clock: now)."""
        return self.now() if self._clock is not None else mono_s * self.speed

    def heartbeat(self, tel: Telemetry) -> None:
        if tel.heartbeat_count != self.hb_count:
            self.hb_count = tel.heartbeat_count
            self.hb_stamp = self.stamp(tel.heartbeat_mono_s)

    def position(self, tel: Telemetry, valid: bool) -> None:
        self.rx_stamp = self.stamp(tel.position_mono_s)
        if valid:
            self.valid_stamp = self.rx_stamp

    def valid_age_s(self) -> float:
        """Vehicle seconds since the last valid position (0 before the first)."""
        return self.now() - self.valid_stamp if self.valid_stamp is not None else 0.0

    def await_mode(self, mode: str, rate_hz: float, timeout_s: float = MODE_CONFIRM_S) -> bool:
        """After the abort's command: wait (bounded: ``timeout_s`` vehicle seconds) for the heartbeat to show
        ``mode`` (for AUTO.LAND, disarmed also counts)."""
        link = self.link
        tel = link.snapshot()
        deadline = self.now() + timeout_s
        for _ in range(int(timeout_s * rate_hz * 1.5) + 2):  # the in-process link steps once per call
            self.heartbeat(tel)
            if tel.mode == mode or (mode == "AUTO.LAND" and tel.heartbeat_count and not tel.armed):
                return True
            if self.now() >= deadline:
                break
            tel = link.wait_position(tel.position_seq, min(0.1, timeout_s / self.speed))
        return False

    def left(self) -> str:
        """The state the vehicle was left in, from the last telemetry ("unknown" when it is stale)."""
        try:
            tel = self.link.snapshot()
        except Exception:  # a link that failed to open
            return "unknown (no telemetry)"
        self.heartbeat(tel)
        stamps = [s for s in (self.hb_stamp, self.rx_stamp) if s is not None]
        age = self.now() - max(stamps) if stamps else math.inf  # since the vehicle last said anything
        ls = tel.landed_state
        return vehicle_left(
            seen=tel.heartbeat_count > 0,
            age_s=age,
            mode=tel.mode,
            armed=tel.armed,
            landed=None if ls == MAV_LANDED_STATE_UNDEFINED else ls == MAV_LANDED_STATE_ON_GROUND,
        )

    def hold_if_offboard(
        self, hold_args: tuple[int, list[float]], rate_hz: float, event: Callable[[str, str], None]
    ) -> None:
        """An error ended the flight in the air: a vehicle armed in OFFBOARD gets Hold (bounded), never left
        in OFFBOARD with nobody commanding it."""
        try:
            tel = self.link.snapshot()
            if tel.armed and tel.mode == "OFFBOARD":
                r = self.link.command(*hold_args)
                event("info" if r.accepted else "error", f"hold: {'accepted' if r.accepted else r.reason}")
                if r.accepted:
                    self.await_mode("AUTO.LOITER", rate_hz)
        except Exception:  # the flight is ending on an error already; the log must still be finished
            log.exception("the Hold after an error failed")
