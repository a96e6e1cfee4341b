"""The in-process vehicle link: the same interface as the MAVLink link, directly on a
``sim_bridge.simulation.Simulation`` (Contract 3, docs/architecture.md), with no sockets and no threads.

Simulated time advances only when the flight asks for the next LOCAL_POSITION_NED (``wait_position``
steps the simulation by one telemetry period), so a flight runs as fast as the CPU allows and is
deterministic for a seeded simulation. This module is composition-level: it may import sim_bridge;
``offboard.control`` never does.

Link faults (docs/faults.md): given a ``FaultSpec``, positions pass through the downlink model and
setpoints through the uplink model of ``sim_bridge.faults`` (the one pure model the UDP links use), on the
simulation's clock. A delayed message is delivered at the first telemetry step at or after its time; a
corrupted one is dropped (as a CRC check would); commands and heartbeats are not faulted, except that no
heartbeat gets through a downlink outage.
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from offboard.errors import NoVehicle
from offboard.transport import params as vehicle_params
from offboard.transport.link import (
    MAV_AUTOPILOT_PX4,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_FRAME_LOCAL_NED,
    MSG_LOCAL_POSITION_NED,
    TYPE_MASK_ACCEL_ONLY,
    TYPE_MASK_POS_VEL_ACCEL,
    CommandResult,
    DoneCommand,
    MavResult,
    RawHook,
    Telemetry,
    TextHook,
    evolve,
)
from sim_bridge.faults import FaultSpec, LinkFaults

SRC = (246, 191)
NAN3 = (math.nan, math.nan, math.nan)


class InProcessLink:
    """``VehicleLink`` on a Simulation object. ``sim`` is anything with Contract 3's methods."""

    def __init__(
        self,
        sim: Any,
        *,
        position_rate_hz: float = 50.0,
        url: str = "inprocess://sim_bridge",
        faults: FaultSpec | None = None,
        fault_seed: int = 0,
    ) -> None:
        self.sim = sim
        self.url = url
        self.raw_hook: RawHook | None = None
        self.text_hook: TextHook | None = None
        self._rate_hz = position_rate_hz
        self._tel = Telemetry()
        self._last_boot_ms: int | None = None
        self.setpoints_sent = 0
        self.closed = False
        on = faults is not None and faults.link_active
        self._up: LinkFaults[Any] | None = LinkFaults(faults.up, fault_seed, "inprocess/up") if on else None  # type: ignore[union-attr]
        self._down: LinkFaults[Any] | None = (
            LinkFaults(faults.down, fault_seed, "inprocess/down") if on else None  # type: ignore[union-attr]
        )
        self._up_q: list[tuple[float, int, Any]] = []
        self._down_q: list[tuple[float, int, Any]] = []
        self._n = itertools.count()

    # --- lifecycle -------------------------------------------------------------------------------------

    def open(self, timeout_s: float) -> Telemetry:
        if self.closed:
            raise NoVehicle(f"no PX4 autopilot heartbeat on {self.url} within {timeout_s:g} s (link closed)")
        self._poll(new_position=True)
        return self._tel

    def close(self) -> None:
        self.closed = True

    # --- telemetry -------------------------------------------------------------------------------------

    def _clocks(self) -> tuple[float, float | None]:
        return float(self.sim.time_s), getattr(self.sim, "fault_clock_s", None)

    def _poll(self, new_position: bool) -> None:
        sim = self.sim
        down = self._down
        if down is not None and down.spec.in_outage(self._clocks()[1]):
            sim.drain_statustexts()  # lost with everything else
            return
        base_mode, custom_mode, system_status = sim.heartbeat()
        now = time.monotonic()
        old = self._tel
        changes: dict[str, Any] = {
            "heartbeat_count": old.heartbeat_count + 1,
            "autopilot": MAV_AUTOPILOT_PX4,
            "vehicle_type": 2,
            "sysid": 1,
            "base_mode": int(base_mode),
            "custom_mode": int(custom_mode),
            "system_status": int(system_status),
            "heartbeat_mono_s": now,
            "landed_state": int(sim.landed_state),
            "q_ned_frd": np.asarray(sim.attitude()[1], dtype=float),
        }
        if new_position:
            lp = sim.local_position()
            if down is None:
                received = [lp]
            else:
                now_s, clock_s = self._clocks()
                for t, item in down.apply(lp, now_s, clock_s, corruptible=False):
                    heapq.heappush(self._down_q, (t, next(self._n), item))
                received = []
                while self._down_q and self._down_q[0][0] <= now_s + 1e-9:
                    received.append(heapq.heappop(self._down_q)[2])
            seq = old.position_seq
            for lp in received:
                if lp.time_boot_ms != self._last_boot_ms:
                    self._last_boot_ms = lp.time_boot_ms
                    seq += 1
                    changes["position_seq"] = seq
                    changes["time_boot_ms"] = int(lp.time_boot_ms)
                    changes["position_ned_m"] = np.array([lp.x, lp.y, lp.z], dtype=float)
                    changes["velocity_ned_mps"] = np.array([lp.vx, lp.vy, lp.vz], dtype=float)
                    changes["position_mono_s"] = now
        # one copy per poll (evolve: no dataclasses.replace on the hot path)
        tel = evolve(old, **changes)
        self._tel = tel
        th = self.text_hook
        for severity, text in sim.drain_statustexts():
            if th is not None:
                th(int(severity), str(text).strip())  # PX4 ends event texts with a tab

    def snapshot(self) -> Telemetry:
        return self._tel

    def wait_position(self, after_seq: int, timeout_s: float) -> Telemetry:
        if self._tel.position_seq <= after_seq and not self.closed:
            self.sim.step(1.0 / self._rate_hz)
            self._deliver_setpoints()
            self._poll(new_position=True)
        return self._tel

    # --- sending -----------------------------------------------------------------------------------------

    def send_accel_ned(self, accel_ned_mps2: np.ndarray, time_boot_ms: int) -> None:
        self._send_target(TYPE_MASK_ACCEL_ONLY, NAN3, NAN3, accel_ned_mps2)

    def send_position_target_ned(
        self, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray, accel_ned_mps2: np.ndarray, time_boot_ms: int
    ) -> None:
        self._send_target(
            TYPE_MASK_POS_VEL_ACCEL,
            (float(pos_ned_m[0]), float(pos_ned_m[1]), float(pos_ned_m[2])),
            (float(vel_ned_mps[0]), float(vel_ned_mps[1]), float(vel_ned_mps[2])),
            accel_ned_mps2,
        )

    def _send_target(
        self,
        type_mask: int,
        pos: tuple[float, float, float],
        vel: tuple[float, float, float],
        accel_ned_mps2: np.ndarray,
    ) -> None:
        a = accel_ned_mps2
        msg = (
            MAV_FRAME_LOCAL_NED,
            type_mask,
            pos,
            vel,
            (float(a[0]), float(a[1]), float(a[2])),
            math.nan,
            math.nan,
        )
        self.setpoints_sent += 1
        up = self._up
        if up is None:
            self.sim.set_position_target_local_ned(*msg)
            return
        now_s, clock_s = self._clocks()
        for t, item in up.apply(msg, now_s, clock_s, corruptible=False):
            heapq.heappush(self._up_q, (t, next(self._n), item))
        self._deliver_setpoints()

    def _deliver_setpoints(self) -> None:
        q = self._up_q
        now_s = float(self.sim.time_s)
        while q and q[0][0] <= now_s + 1e-9:
            self.sim.set_position_target_local_ned(*heapq.heappop(q)[2])

    def command(self, command: int, params: Sequence[float]) -> CommandResult:
        p = [float(x) for x in params] + [math.nan] * (7 - len(params))
        if command == MAV_CMD_SET_MESSAGE_INTERVAL and int(p[0]) == MSG_LOCAL_POSITION_NED and p[1] > 0:
            self._rate_hz = 1e6 / p[1]
        res = self.sim.command_long(command, p[:7], SRC[0], SRC[1])
        result = MavResult(res.result) if res.result in MavResult._value2member_map_ else MavResult.FAILED
        texts = tuple(str(t).strip() for t in res.texts)  # as the MAVLink link strips them
        self._poll(new_position=False)
        return CommandResult(command, result, texts, 1)

    def command_async(self, command: int, params: Sequence[float]) -> DoneCommand:
        return DoneCommand(self.command(command, params))

    def read_parameters(self, timeout_s: float = 0.0, cancel: Any = None) -> vehicle_params.ParamSet:
        """The simulation's PX4 parameters as the MAVLink link reads them (in process nothing is lost;
        a simulation without parameters answers nothing)."""
        params = getattr(self.sim, "params", None)
        if params is None:
            return vehicle_params.ParamSet(requests=1)
        from sim_bridge.params import SPEC_BY_NAME

        values: dict[str, float | int] = {
            name: int(v) if name in SPEC_BY_NAME and SPEC_BY_NAME[name].is_int else float(v)
            for name, v in params.as_dict().items()
        }
        return vehicle_params.ParamSet(values=values, count=len(values), requests=1)

    def set_message_interval(self, msgid: int, rate_hz: float) -> CommandResult:
        interval_us = 1e6 / rate_hz if rate_hz > 0 else -1.0
        return self.command(
            MAV_CMD_SET_MESSAGE_INTERVAL, [float(msgid), interval_us, 0.0, 0.0, 0.0, 0.0, 0.0]
        )
