"""PURE definitions the autopilot modules share: the MAVLink enums it answers with, PX4's mode table
(custom_mode encoding, docs/px4.md), and the uORB stand-in records (estimate, trajectory setpoint)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from px4common import modes

NAN = math.nan

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_SEVERITY
SEV_EMERGENCY, SEV_ALERT, SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 0, 1, 2, 3, 4, 5, 6
# MAV_LANDED_STATE
LANDED_UNDEFINED, ON_GROUND, IN_AIR, TAKEOFF, LANDING = 0, 1, 2, 3, 4
# MAV_STATE
STATE_UNINIT, STATE_STANDBY, STATE_ACTIVE, STATE_CRITICAL, STATE_TERMINATION = 0, 3, 4, 5, 8
# MAV_MODE_FLAG
FLAG_CUSTOM, FLAG_AUTO, FLAG_GUIDED, FLAG_STABILIZE, FLAG_MANUAL, FLAG_ARMED = 1, 4, 8, 16, 64, 128
# MAV_CMD
CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_LAND, CMD_NAV_TAKEOFF = 20, 21, 22
CMD_DO_SET_MODE, CMD_DO_FLIGHTTERMINATION, CMD_DO_REPOSITION = 176, 185, 192
CMD_COMPONENT_ARM_DISARM = 400
FORCE_MAGIC = 21196

# POSITION_TARGET_TYPEMASK
M_X, M_Y, M_Z, M_VX, M_VY, M_VZ, M_AX, M_AY, M_AZ = 1, 2, 4, 8, 16, 32, 64, 128, 256
M_FORCE, M_YAW, M_YAW_RATE = 512, 1024, 2048
FRAME_LOCAL_NED, FRAME_BODY_NED = 1, 8

# PX4 modes: name -> (main, sub, user-facing name)
MODES: dict[str, tuple[int, int, str]] = {
    "POSCTL": (3, 0, "Position"),
    "AUTO.TAKEOFF": (4, 2, "Takeoff"),
    "AUTO.LOITER": (4, 3, "Hold"),
    "AUTO.RTL": (4, 5, "Return"),
    "AUTO.LAND": (4, 6, "Land"),
    "OFFBOARD": (6, 0, "Offboard"),
}
# Modes PX4 has but this stand-in does not fly (requests are refused as "not available").
OTHER_PX4_MODES: dict[tuple[int, int], str] = {
    (1, 0): "Manual",
    (2, 0): "Altitude",
    (3, 1): "Orbit",
    (3, 2): "Position Slow",
    (4, 1): "Ready",
    (4, 4): "Mission",
    (4, 7): "Auto",
    (4, 8): "Follow Target",
    (4, 9): "Precision Land",
    (4, 10): "Vtol Takeoff",
    (5, 0): "Acro",
    (7, 0): "Stabilized",
    (8, 0): "Rattitude",
}
MODE_BY_MAIN_SUB: dict[tuple[int, int], str] = {(m, s): name for name, (m, s, _) in MODES.items()}


def custom_mode_of(mode: str) -> int:
    main, sub, _ = MODES[mode]
    return modes.custom_mode(main, sub)


mode_of_custom = modes.main_sub


AttSp = tuple[tuple[float, float, float, float] | None, tuple[float, float, float], float]


@dataclass(slots=True)
class Estimate:
    """The estimator output (vehicle_local_position + vehicle_attitude stand-in)."""

    t_s: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    valid: bool = True
    dist_bottom_m: float = NAN  # height above ground from the range finder (NaN: none)


@dataclass(slots=True)
class Setpoint:
    """trajectory_setpoint: NaN = unset."""

    pos: list[float] = field(default_factory=lambda: [NAN, NAN, NAN])
    vel: list[float] = field(default_factory=lambda: [NAN, NAN, NAN])
    acc: list[float] = field(default_factory=lambda: [NAN, NAN, NAN])
    yaw: float = NAN
    yawspeed: float = NAN


def fin(v: float) -> bool:
    return math.isfinite(v)


def lround(v: float) -> int:
    """C lroundf: halves away from zero (Python's round() goes to even)."""
    return int(math.copysign(math.floor(abs(v) + 0.5), v))


def nan_if_inf(v: float) -> float:
    return v if math.isfinite(v) else NAN


# PX4's failsafe setpoint for invalid offboard input: stop (zero velocity), keep heading
FAILSAFE_SP = Setpoint(vel=[0.0, 0.0, 0.0])
# modes that refuse arming (and are not restored after a disarm)
MODES_PREVENTING_ARMING = ("AUTO.LAND", "AUTO.RTL")
# modes that cannot arm without manual control input (the failsafe may still switch to them)
MODES_NEEDING_MANUAL_CONTROL = ("POSCTL",)
# PX4 1.16 appends a tab to the STATUSTEXTs it also sends as EVENTs (so a GCS can hide the duplicate)
EVENT = "\t"
# PX4 1.16's one STATUSTEXT for any arming refusal (the reason goes out as an EVENT)
ARMING_DENIED_TEXT = "Arming denied: Resolve system health failures first" + EVENT


def setpoint_valid(sp: Setpoint) -> bool:
    """PositionControl::_inputValid: every axis needs a finite setpoint; x/y come in pairs."""
    for i in range(3):
        if not (fin(sp.pos[i]) or fin(sp.vel[i]) or fin(sp.acc[i])):
            return False
    return all(fin(v[0]) == fin(v[1]) for v in (sp.pos, sp.vel, sp.acc))
