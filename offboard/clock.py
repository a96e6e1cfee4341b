"""Clocks. The controller runs on *vehicle time* (MAVLink ``time_boot_ms``/``time_usec``), so the loop is
right at any simulation speed and under jitter; wall-clock timeouts use a monotonic clock; tests use a
manual one."""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now_s(self) -> float: ...


class MonotonicClock:
    """Wall time since construction (time.monotonic)."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now_s(self) -> float:
        return time.monotonic() - self._t0


class ManualClock:
    """A clock tests move by hand."""

    def __init__(self, t_s: float = 0.0) -> None:
        self._t = float(t_s)

    def now_s(self) -> float:
        return self._t

    def advance(self, dt_s: float) -> None:
        self._t += float(dt_s)

    def set(self, t_s: float) -> None:
        self._t = float(t_s)


class VehicleClock:
    """Maps the vehicle's boot time (ms or µs stamps of its messages) to controller time in seconds.

    Controller time is ``vehicle_s - epoch_s`` where the epoch is the first stamp seen (or set by
    ``set_epoch``). Stamps going backwards by more than ``reboot_jump_s`` mean the vehicle rebooted:
    ``rebooted`` is set and time continues from the last value (the flight machine treats this as an abort).
    A stamp that repeats or steps back slightly (jitter between streams) never makes time go backwards.
    """

    def __init__(self, reboot_jump_s: float = 1.0) -> None:
        self._epoch: float | None = None
        self._last_vehicle_s: float | None = None
        self._offset = 0.0
        self._last = 0.0
        self.rebooted = False
        self._reboot_jump_s = reboot_jump_s

    @property
    def started(self) -> bool:
        return self._epoch is not None

    def set_epoch(self, vehicle_s: float) -> None:
        self._epoch = vehicle_s
        self._offset = 0.0
        self._last = 0.0
        self._last_vehicle_s = vehicle_s

    def update_ms(self, time_boot_ms: int) -> float:
        return self.update(time_boot_ms * 1e-3)

    def update_us(self, time_usec: int) -> float:
        return self.update(time_usec * 1e-6)

    def update(self, vehicle_s: float) -> float:
        if self._epoch is None:
            self.set_epoch(vehicle_s)
        assert self._epoch is not None
        if self._last_vehicle_s is not None and vehicle_s < self._last_vehicle_s - self._reboot_jump_s:
            self.rebooted = True
            self._offset = self._last - (vehicle_s - self._epoch)
        self._last_vehicle_s = vehicle_s
        t = vehicle_s - self._epoch + self._offset
        self._last = max(self._last, t)
        return self._last

    def now_s(self) -> float:
        return self._last
