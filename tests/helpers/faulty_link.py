"""The in-process link with the few faults the flight-safety tests need (issue 12), on simulated time:
a link outage (both directions: no telemetry, no heartbeat, commands and setpoints lost), positions
replaced from a time on (NaN, 1e38), telemetry delayed by whole samples (latency), and the vehicle's
``time_boot_ms`` shifted or restarted (the 32-bit wrap, a reboot).

Latency is sim_bridge's own link-fault model (``sim_bridge.faults``, docs/faults.md), which InProcessLink
runs on its positions; outage windows are its ``LinkSpec`` too, but on simulated time from boot and over
commands as well (sim_bridge's count from the first arming and leave commands alone: these tests need our
Hold lost in an outage). Replaced positions and the shifted clock have no counterpart there (its
``corrupt`` fails a frame's CRC; its ``reboot`` really restarts the vehicle). A subclass of InProcessLink
that only uses its public methods. ``vehicle_clock_s`` gives the runner the simulation's clock, so
telemetry ages (link loss) are measured in simulated seconds however fast the flight runs."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from offboard.transport.inprocess import InProcessLink
from offboard.transport.link import CommandResult, DoneCommand, MavResult, Telemetry
from sim_bridge.faults import FaultSpec, LinkSpec

PositionFault = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


class FaultyInProcessLink(InProcessLink):
    def __init__(
        self,
        sim: Any,
        *,
        outages: Sequence[tuple[float, float]] = (),
        corrupt: PositionFault | None = None,
        corrupt_from_s: float = math.inf,
        delay_samples: int = 0,
        boot_ms: Callable[[float, int], int] | None = None,
        position_rate_hz: float = 50.0,
    ) -> None:
        """``outages``: (start_s, duration_s) in simulated time; ``corrupt``: replaces (p, v) of every
        position from ``corrupt_from_s`` on; ``delay_samples``: telemetry arrives this many samples late;
        ``boot_ms(sim_time_s, time_boot_ms)``: the stamp the vehicle reports instead."""
        latency = FaultSpec(down=LinkSpec(latency_s=delay_samples / position_rate_hz))
        super().__init__(sim, position_rate_hz=position_rate_hz, faults=latency if delay_samples else None)
        self.outage = LinkSpec(outages=tuple(outages))  # on simulated time, not sim_bridge's fault clock
        self.corrupt = corrupt
        self.corrupt_from_s = corrupt_from_s
        self.boot_ms = boot_ms
        self._seen: Telemetry | None = None
        self.lost_commands = 0
        self.lost_setpoints = 0

    def vehicle_clock_s(self) -> float:
        return float(self.sim.time_s)

    def down(self) -> bool:
        return self.outage.in_outage(float(self.sim.time_s))

    def _view(self, tel: Telemetry) -> Telemetry:
        """What the vehicle's new telemetry looks like through the faults."""
        if self._seen is not None and tel.position_seq == self._seen.position_seq:
            return replace(
                tel,
                time_boot_ms=self._seen.time_boot_ms,
                position_ned_m=self._seen.position_ned_m,
                velocity_ned_mps=self._seen.velocity_ned_mps,
            )
        ms, p, v = tel.time_boot_ms, tel.position_ned_m, tel.velocity_ned_mps
        if self.corrupt is not None and self.sim.time_s >= self.corrupt_from_s:
            p, v = self.corrupt(p, v)
        if self.boot_ms is not None:
            ms = self.boot_ms(float(self.sim.time_s), ms)
        return replace(tel, time_boot_ms=ms, position_ned_m=p, velocity_ned_mps=v)

    def open(self, timeout_s: float) -> Telemetry:
        self._seen = self._view(super().open(timeout_s))
        return self._seen

    def snapshot(self) -> Telemetry:
        return self._seen if self._seen is not None else super().snapshot()

    def wait_position(self, after_seq: int, timeout_s: float) -> Telemetry:
        if self.down() and self._seen is not None:
            self.sim.step(1.0 / self._rate_hz)  # the vehicle flies on; nothing reaches us
            self.sim.drain_statustexts()
            return self._seen
        self._seen = self._view(super().wait_position(after_seq, timeout_s))
        return self._seen

    def send_accel_ned(self, accel_ned_mps2: np.ndarray, time_boot_ms: int) -> None:
        if self.down():
            self.lost_setpoints += 1
            return
        super().send_accel_ned(accel_ned_mps2, time_boot_ms)

    def command(self, command: int, params: Sequence[float]) -> CommandResult:
        if self.down():
            self.lost_commands += 1
            return CommandResult(command, MavResult.TIMEOUT, (), 4)
        res = super().command(command, params)
        if self._seen is not None:  # the heartbeat the command's answer brought
            self._seen = replace(
                self._seen,
                heartbeat_count=super().snapshot().heartbeat_count,
                base_mode=super().snapshot().base_mode,
                custom_mode=super().snapshot().custom_mode,
                landed_state=super().snapshot().landed_state,
                heartbeat_mono_s=super().snapshot().heartbeat_mono_s,
            )
        return res

    def command_async(self, command: int, params: Sequence[float]) -> DoneCommand:
        return DoneCommand(self.command(command, params))
