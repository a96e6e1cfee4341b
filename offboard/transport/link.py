"""The vehicle-link interface shared by the MAVLink link and the in-process link, and its value types.

A link gives: a consistent telemetry snapshot (one lock, copied out), a way to wait for the next
LOCAL_POSITION_NED, acceleration setpoints out, commands with typed results, and a raw-frame hook.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Protocol

import numpy as np

from px4common import modes

# MAVLink constants used here (common.xml), named so the code reads without pymavlink.
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_LAND = 21
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_FRAME_LOCAL_NED = 1
TYPE_MASK_ACCEL_ONLY = 3135  # ignore position, velocity, yaw, yaw rate (docs/px4.md §5)
TYPE_MASK_POS_VEL_ACCEL = 3072  # ignore yaw and yaw rate only: PX4's position controller flies it (§5)
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_AUTOPILOT_PX4 = 12
MAV_LANDED_STATE_UNDEFINED = 0
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
MSG_LOCAL_POSITION_NED = 32
MSG_ATTITUDE_QUATERNION = 31
MSG_EXTENDED_SYS_STATE = 245
MSG_HEARTBEAT = 0


class MavResult(IntEnum):
    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6
    TIMEOUT = 100  # ours: no COMMAND_ACK after every retransmission


@dataclass(frozen=True)
class CommandResult:
    command: int
    result: MavResult
    texts: tuple[str, ...] = ()  # the vehicle's STATUSTEXTs around the command (its reasons)
    tries: int = 1
    hint: str = ""  # after a timeout: what probably happened (e.g. signing), or ""

    @property
    def accepted(self) -> bool:
        return self.result is MavResult.ACCEPTED

    @property
    def reason(self) -> str:
        if self.accepted:
            return ""
        if self.result is MavResult.TIMEOUT:
            return f"no COMMAND_ACK after {self.tries} tries" + (f" ({self.hint})" if self.hint else "")
        said = "; ".join(self.texts)
        return f"{self.result.name}" + (f" ({said})" if said else "")


# PX4 custom_mode = (sub << 24) | (main << 16)   (docs/px4.md §2): the common leaf's table
PX4_MODES = modes.PX4_MODES
MODE_OFFBOARD = modes.MAIN_SUB[modes.OFFBOARD]
MODE_HOLD = modes.MAIN_SUB[modes.AUTO_LOITER]
MODE_LAND = modes.MAIN_SUB[modes.AUTO_LAND]
px4_mode_name = modes.mode_name


@dataclass(frozen=True)
class Telemetry:
    """One consistent copy of what the vehicle last said. Times: ``*_mono_s`` are our monotonic clock."""

    heartbeat_count: int = 0
    autopilot: int = 0
    vehicle_type: int = 0
    sysid: int = 0
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    heartbeat_mono_s: float = math.nan
    position_seq: int = 0  # how many LOCAL_POSITION_NED have arrived (new ones only)
    time_boot_ms: int = 0
    position_ned_m: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    velocity_ned_mps: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    position_mono_s: float = math.nan
    q_ned_frd: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    landed_state: int = MAV_LANDED_STATE_UNDEFINED
    battery_v: float = math.nan
    battery_remaining: int = -1

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        return px4_mode_name(self.custom_mode) if self.heartbeat_count else ""

    @property
    def position_valid(self) -> bool:
        # math.isfinite on the six floats: numpy's isfinite + all on 3-vectors costs ~40 us in the loop
        # (cold caches on every wake-up), this ~2 us.
        if self.position_seq <= 0:
            return False
        isfinite = math.isfinite
        return all(map(isfinite, np.asarray(self.position_ned_m, dtype=float).tolist())) and all(
            map(isfinite, np.asarray(self.velocity_ned_mps, dtype=float).tolist())
        )


def evolve(tel: Telemetry, **changes: object) -> Telemetry:
    """``dataclasses.replace`` for the hot path: a copy of ``tel`` with ``changes`` (field names only; no
    validation, Telemetry has no ``__post_init__``). About 1 us instead of ``replace``'s 15 us."""
    new = object.__new__(Telemetry)
    d = new.__dict__
    d.update(tel.__dict__)
    d.update(changes)
    return new


RawHook = Callable[[str, bytes, int, int, int, int, str], None]
"""(direction "in"|"out", raw frame, msgid, sysid, compid, seq, message name)"""

TextHook = Callable[[int, str], None]
"""(severity, text) for every STATUSTEXT from the vehicle."""

PositionHandler = Callable[[Telemetry], None]
"""``handler(telemetry)`` for every new position, on a link's reader thread (``set_position_handler``)."""


class PendingCommand(Protocol):
    def done(self) -> bool: ...
    def result(self) -> CommandResult: ...


@dataclass
class DoneCommand:
    value: CommandResult

    def done(self) -> bool:
        return True

    def result(self) -> CommandResult:
        return self.value


class VehicleLink(Protocol):
    """What the runner needs of a link. Optional beyond this: ``set_position_handler(handler | None)``, on a
    link with a reader thread (MAVLink): ``handler(telemetry)`` on that thread for every new position, before
    ``wait_position`` waiters wake; the runner then steps its loop there (the in-process link has no thread
    and no handler: the runner steps what ``wait_position`` returns)."""

    url: str
    raw_hook: RawHook | None
    text_hook: TextHook | None

    def open(self, timeout_s: float) -> Telemetry:
        """Wait for a PX4 autopilot heartbeat (compid 1, autopilot 12); NoVehicle naming the URL if none."""
        ...

    def set_message_interval(self, msgid: int, rate_hz: float) -> CommandResult: ...
    def snapshot(self) -> Telemetry: ...

    def wait_position(self, after_seq: int, timeout_s: float) -> Telemetry:
        """Return once a LOCAL_POSITION_NED newer than ``after_seq`` arrived, or after ``timeout_s`` of wall
        time (the caller compares ``position_seq``)."""
        ...

    def send_accel_ned(self, accel_ned_mps2: np.ndarray, time_boot_ms: int) -> None:
        """SET_POSITION_TARGET_LOCAL_NED, acceleration only (TYPE_MASK_ACCEL_ONLY), gravity excluded."""
        ...

    def send_position_target_ned(
        self, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray, accel_ned_mps2: np.ndarray, time_boot_ms: int
    ) -> None:
        """SET_POSITION_TARGET_LOCAL_NED with position, velocity and acceleration feed-forward
        (TYPE_MASK_POS_VEL_ACCEL): PX4's own position controller tracks it."""
        ...

    def command(self, command: int, params: Sequence[float]) -> CommandResult: ...
    def command_async(self, command: int, params: Sequence[float]) -> PendingCommand: ...
    def close(self) -> None: ...


def set_mode_params(main: int, sub: int, armed: bool) -> list[float]:
    base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return [float(base), float(main), float(sub), math.nan, math.nan, math.nan, math.nan]
