"""The vehicle clock. The controller runs on *vehicle time* (MAVLink ``time_boot_ms``/``time_usec``), so
the loop is right at any simulation speed and under jitter."""

from __future__ import annotations

MS_WRAP = 1 << 32  # time_boot_ms is a uint32: it wraps to 0 after 49.7 days of uptime
WRAP_WINDOW_MS = 60_000  # a step from the last minute before the wrap into the first minute after it
REBOOT_UPTIME_S = 120.0  # a rebooted vehicle's clock starts again from 0: its new stamps are this young


class VehicleClock:
    """Maps the vehicle's boot time (ms or µs stamps of its messages) to controller time in seconds.

    Controller time is ``vehicle_s - epoch_s`` where the epoch is the first stamp seen (or set by
    ``set_epoch``); it never goes backwards. What a step back in the stamps means (issue 12, defect 4):

    - the 32-bit ``time_boot_ms`` wrapping (4294967295 -> 0 after 49.7 days): unwrapped, time goes on
      with the true step (``wraps`` counts them);
    - a step back of up to ``reboot_jump_s`` (jitter between streams): time is held;
    - a larger step back to a young boot time (under REBOOT_UPTIME_S): the vehicle rebooted, ``rebooted``
      is set (the flight machine aborts, asking for Hold first);
    - a larger step back anywhere else is a clock jump, not a reboot (``jumps`` counts them).

    After any step back, time continues from the last value.
    """

    def __init__(self, reboot_jump_s: float = 1.0) -> None:
        self._epoch: float | None = None
        self._last_vehicle_s: float | None = None
        self._offset = 0.0
        self._last = 0.0
        self.rebooted = False
        self.jumps = 0
        self.wraps = 0
        self._last_ms: int | None = None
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
        ms = int(time_boot_ms) % MS_WRAP
        last = self._last_ms
        if last is not None and last >= MS_WRAP - WRAP_WINDOW_MS and ms < WRAP_WINDOW_MS:
            self.wraps += 1
        elif last is not None and last < WRAP_WINDOW_MS and ms >= MS_WRAP - WRAP_WINDOW_MS and self.wraps:
            return self.update((ms + (self.wraps - 1) * MS_WRAP) * 1e-3)  # a late stamp from before it
        self._last_ms = ms
        return self.update((ms + self.wraps * MS_WRAP) * 1e-3)

    def update_us(self, time_usec: int) -> float:
        return self.update(time_usec * 1e-6)

    def update(self, vehicle_s: float) -> float:
        if self._epoch is None:
            self.set_epoch(vehicle_s)
        assert self._epoch is not None
        if self._last_vehicle_s is not None and vehicle_s < self._last_vehicle_s - self._reboot_jump_s:
            if vehicle_s - self.wraps * MS_WRAP * 1e-3 < REBOOT_UPTIME_S:
                self.rebooted = True
            else:
                self.jumps += 1
            self._offset = self._last - (vehicle_s - self._epoch)
        self._last_vehicle_s = vehicle_s
        t = vehicle_s - self._epoch + self._offset
        self._last = max(self._last, t)
        return self._last

    def now_s(self) -> float:
        return self._last
