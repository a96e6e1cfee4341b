"""What a flight returns and records: FlightResult, the Recorder the runner writes to, and the messages of
the log's flight topics built from what the loop has (no sockets or threads; the runner hands them to
the recorder; ``run_info`` reads the installed packages' versions). The topics and their schemas are
Contract 4 (offboard/recording/topics.py, docs/architecture.md).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from offboard import __version__
from offboard.config import FlightPlan
from offboard.control import StepOutput
from offboard.flight.breach import BreachCounter
from offboard.trajectory import RefSample
from offboard.transport.link import (
    MAV_FRAME_LOCAL_NED,
    TYPE_MASK_ACCEL_ONLY,
    TYPE_MASK_POS_VEL_ACCEL,
    Telemetry,
)

Msg = dict[str, Any]

# STATUSTEXT severity (MAV_SEVERITY) -> the level of its /events line
SEVERITY_LEVEL = {
    0: "fatal",
    1: "fatal",
    2: "error",
    3: "error",
    4: "warning",
    5: "info",
    6: "info",
    7: "debug",
}


def vec(x: np.ndarray) -> list[float]:
    """A JSON-ready list of floats."""
    return [float(c) for c in np.asarray(x).ravel()]


@dataclass
class FlightResult:
    outcome: str  # "completed" | "completed_with_breach" | "aborted" (machine.OUTCOMES)
    reason: str
    log: str | None
    duration_s: float
    rms_position_m: list[float]
    max_position_m: list[float]
    envelope_violations: int
    samples: int
    extra: dict[str, Any] = field(default_factory=dict)
    vehicle_left: str = ""  # the state the vehicle was left in ("landed, disarmed", ...; docs/safety.md)
    tracking_violations: int = 0  # envelope violations while tracking (completed_with_breach if > 0)
    # the breach vocabulary (flight/breach.py BREACH_KEYS): steps_outside (= tracking_violations), ...
    breach: dict[str, Any] = field(default_factory=lambda: BreachCounter().to_json())

    @property
    def steps_outside_takeoff(self) -> int:
        """Control steps outside the take-off envelope (the climb and the settle)."""
        return int(self.breach.get("steps_outside_takeoff", 0))

    @property
    def flown(self) -> bool:
        """The plan was flown to its end (completed, with or without a breach)."""
        return self.outcome in ("completed", "completed_with_breach")

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "outcome": self.outcome,
            "reason": self.reason,
            "vehicle_left": self.vehicle_left,
            "tracking_violations": self.tracking_violations,
            "log": self.log,
            "duration_s": round(self.duration_s, 3),
            "rms_position_m": [round(x, 4) for x in self.rms_position_m],
            "max_position_m": [round(x, 4) for x in self.max_position_m],
            **self.breach,
            "envelope_violations": self.envelope_violations,
            "samples": self.samples,
        }


class Recorder(Protocol):
    """What the runner needs of the flight log (``offboard.recording.Recorder``, an MCAP file)."""

    dropped: int  # messages lost to a full queue
    error: str | None  # why the log is incomplete, if it is

    def write(self, topic: str, log_time_ns: int, msg: dict[str, Any]) -> None: ...
    def event(self, log_time_ns: int, level: str, text: str, *, t_s: float | None = None) -> None: ...
    def mavlink(
        self,
        direction: str,
        log_time_ns: int,
        raw: bytes,
        msgid: int,
        sysid: int,
        compid: int,
        seq: int,
        *,
        name: str = "",
    ) -> None: ...
    def pose(
        self, log_time_ns: int, p_ned_m: list[float], q_ned_frd: list[float], *, t_s: float | None = None
    ) -> None: ...
    def pace(self, until_s: float, busy: Callable[[], bool] | None = None) -> None: ...
    def finish(self, summary: dict[str, Any] | None = None) -> Path: ...


def setpoint_msg(t_s: float, accel: np.ndarray, pos_vel: tuple[np.ndarray, np.ndarray] | None) -> Msg:
    """``/setpoint``: what was just sent (LOCAL_NED; position and velocity only when the setpoint carried
    them, for PX4's own position controller)."""
    rec: Msg = {
        "t_s": t_s,
        "type_mask": TYPE_MASK_ACCEL_ONLY if pos_vel is None else TYPE_MASK_POS_VEL_ACCEL,
        "frame": MAV_FRAME_LOCAL_NED,
        "acceleration_ned_mps2": vec(accel),
    }
    if pos_vel is not None:
        rec["position_ned_m"] = vec(pos_vel[0])
        rec["velocity_ned_mps"] = vec(pos_vel[1])
    return rec


def status_msg(tel: Telemetry, t_s: float | None) -> Msg:
    """``/vehicle/status`` (once per new heartbeat)."""
    return {
        "t_s": t_s if t_s is not None else 0.0,
        "armed": tel.armed,
        "mode": tel.mode,
        "landed_state": tel.landed_state,
        "battery_v": tel.battery_v,
        "battery_remaining": tel.battery_remaining,
    }


def local_position_msg(tel: Telemetry, t_s: float) -> Msg:
    """``/vehicle/local_position``: the estimate as the vehicle reported it."""
    return {
        "t_s": t_s,
        "time_boot_ms": tel.time_boot_ms,
        "position_ned_m": vec(tel.position_ned_m),
        "velocity_ned_mps": vec(tel.velocity_ned_mps),
    }


def control_msgs(t_s: float, ref: RefSample, out: StepOutput) -> list[tuple[str, Msg]]:
    """One control step's topics: the reference, the error, the envelope, the USDE and the critic."""
    return [
        (
            "/reference",
            {
                "t_s": t_s,
                "position_ned_m": vec(ref.p_ned_m),
                "velocity_ned_mps": vec(ref.v_ned_mps),
                "acceleration_ned_mps2": vec(ref.a_ned_mps2),
            },
        ),
        ("/control/error", {"t_s": t_s, "position_m": vec(out.e_p_m), "velocity_mps": vec(out.e_v_mps)}),
        (
            "/control/envelope",
            {
                "t_s": t_s,
                "lower": vec(out.lower),
                "upper": vec(out.upper),
                "margin": float(out.margin),
                "inside": bool(out.inside),
            },
        ),
        ("/control/usde", {"t_s": t_s, "delta_hat_mps2": vec(out.delta_hat_mps2)}),
        (
            "/control/critic",
            {
                "t_s": t_s,
                "weights": vec(out.weights),
                "lambda_min_N": float(out.lambda_min_N),
                "u_d_mps2": vec(out.u_d_mps2),
                "u_star_mps2": vec(out.u_star_mps2),
                "saturated": bool(out.saturated),
                "clip_count": int(out.clip_count),
            },
        ),
    ]


class ErrorStats:
    """Running per-axis statistics of the tracking error: count, sum of squares, largest magnitude. Constant
    memory however long the flight (a list per control step grew without bound over a soak flight)."""

    __slots__ = ("maxabs", "n", "sumsq")

    def __init__(self) -> None:
        self.n = 0
        self.sumsq = [0.0, 0.0, 0.0]
        self.maxabs = [0.0, 0.0, 0.0]

    def add(self, e: Any) -> None:
        x, y, z = float(e[0]), float(e[1]), float(e[2])
        s, m = self.sumsq, self.maxabs
        s[0] += x * x
        s[1] += y * y
        s[2] += z * z
        ax, ay, az = abs(x), abs(y), abs(z)
        if ax > m[0]:
            m[0] = ax
        if ay > m[1]:
            m[1] = ay
        if az > m[2]:
            m[2] = az
        self.n += 1

    def rms(self) -> list[float]:
        n = self.n
        return [float(np.sqrt(s / n)) for s in self.sumsq] if n else [0.0, 0.0, 0.0]

    def max(self) -> list[float]:
        return list(self.maxabs)


def result_of(outcome: str, reason: str, stats: Mapping[str, Any]) -> FlightResult:
    """The FlightResult of a flight from the runner's counters: the tracking errors' running statistics
    (``err``, an ErrorStats), violations, missed and invalid steps, and the vehicle-time span."""
    err: ErrorStats = stats["err"]
    dur = (stats["last_t"] - stats["first_t"]) if stats["first_t"] is not None else 0.0
    return FlightResult(
        outcome,
        reason,
        None,
        dur,
        err.rms(),
        err.max(),
        int(stats["viol"]),
        err.n,
        extra={
            "missed_steps": stats["missed"],
            "invalid_steps": stats["invalid"],
            "invalid_telemetry": stats.get("bad_telemetry", 0),
        },
        tracking_violations=int(stats.get("track_viol", 0)),
        breach=_breach_json(stats.get("breach") or BreachCounter()),
    )


def _breach_json(c: BreachCounter) -> dict[str, Any]:
    """The breach keys (flight/breach.py), counted step by step by the flight log's control record."""
    return {**c.to_json(), "outside_by_channel_s": c.by_channel()}


def run_info(plan: FlightPlan, connection: str) -> dict[str, str]:
    """The log's "run" metadata: plan, connection, variant and the versions that flew it."""

    def ver(name: str) -> str:
        try:
            return version(name)
        except PackageNotFoundError:
            return "?"

    return {
        "plan": plan.name,
        "connection": connection,
        "variant": plan.controller.variant,
        "versions": f"offboard {__version__}, pymavlink {ver('pymavlink')}, numpy {ver('numpy')}, "
        f"numba {ver('numba')}, mcap {ver('mcap')}",
    }
