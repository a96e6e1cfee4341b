"""Pure helpers of the flight's safety decisions (docs/safety.md): which telemetry is plausible enough to
feed the controller, and the one-line account of the state the vehicle was left in.

Telemetry bounds: a LOCAL_POSITION_NED whose position or velocity is non-finite, or beyond
``POSITION_LIMIT_M`` / ``VELOCITY_LIMIT_MPS``, is not a position (issue 12, defect 3: +-1e38 was taken as
valid and the controller commanded the tilt limit). It never reaches the controller; the runner treats it
as no telemetry at all, so persistent invalid telemetry takes the link-loss path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

POSITION_LIMIT_M = 1e5  # |p| per axis: 100 km from the local origin is not a multicopter's position
VELOCITY_LIMIT_MPS = 1e3  # |v| per axis: three times the speed of sound
# vehicle seconds since the vehicle last said anything (a position or its 1 Hz HEARTBEAT): older, and the
# state it was left in is unknown
FRESH_S = 1.5

MODE_WORDS = {
    "AUTO.LOITER": "holding in Hold mode",
    "AUTO.LAND": "landing (AUTO.LAND)",
    "AUTO.RTL": "returning to launch (AUTO.RTL)",
    "OFFBOARD": "in OFFBOARD",
    "POSCTL": "in Position mode (POSCTL)",
}


def implausible(p_ned_m: Sequence[float], v_ned_mps: Sequence[float]) -> str:
    """Why this position/velocity pair cannot be the vehicle's ("" when it can)."""
    isfinite = math.isfinite
    for x in p_ned_m:
        if not isfinite(x):
            return "non-finite position"
        if abs(x) > POSITION_LIMIT_M:
            return f"position beyond {POSITION_LIMIT_M:g} m"
    for x in v_ned_mps:
        if not isfinite(x):
            return "non-finite velocity"
        if abs(x) > VELOCITY_LIMIT_MPS:
            return f"velocity beyond {VELOCITY_LIMIT_MPS:g} m/s"
    return ""


def vehicle_left(*, seen: bool, age_s: float, mode: str, armed: bool, landed: bool | None) -> str:
    """The state the vehicle was left in, for the outcome line: "landed, disarmed", "holding in Hold mode,
    armed", "unknown (no telemetry for 6.0 s; last seen in OFFBOARD, armed)".

    ``seen``: a heartbeat ever arrived; ``age_s``: vehicle seconds since the vehicle last said anything
    (a position or a heartbeat); ``landed``: the
    landed state (None when the vehicle does not report it)."""
    if not seen:
        return "unknown (no telemetry)"
    what = MODE_WORDS.get(mode, f"in {mode}" if mode else "in an unknown mode")
    arm = "armed" if armed else "disarmed"
    if landed and not armed:
        now = "landed, disarmed"
    elif landed:
        now = f"on the ground, {what}, armed"
    else:
        now = f"{what}, {arm}" + (", in the air" if landed is False and not armed else "")
    if age_s > FRESH_S:
        return f"unknown (no telemetry for {age_s:.1f} s; last seen {now})"
    return now
