"""Fly a flight plan with offboard's ``ppc`` controller in your own pymavlink loop (docs/library.md).

    python examples/pymavlink_ppc.py flights/square.toml udpin:0.0.0.0:14540

One loop, one thread: each LOCAL_POSITION_NED is one control step on the vehicle's clock (``time_boot_ms``),
answered by one SET_POSITION_TARGET_LOCAL_NED (type_mask 3135: acceleration only, NED, gravity excluded).
Before the first step the loop streams hover setpoints for 1 s (PX4 refuses OFFBOARD without them), asks for
OFFBOARD and arms; after the plan it lands with AUTO.LAND and waits for PX4 to disarm.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass

import numpy as np

os.environ.setdefault("MAVLINK20", "1")  # PX4 speaks MAVLink 2
from pymavlink import mavutil

from offboard import Controller, ControllerStep
from offboard.config import FlightPlan

mavlink = mavutil.mavlink
TYPE_MASK_ACCEL = 3135  # ignore position, velocity, yaw and yaw rate: acceleration only
PX4_OFFBOARD = 6 << 16  # HEARTBEAT custom_mode of PX4's OFFBOARD (main mode 6, px4_custom_mode.h)
PRESTREAM_S = 1.0
WANTED = ["LOCAL_POSITION_NED", "HEARTBEAT"]


@dataclass
class Result:
    steps: int = 0  # control steps while tracking the trajectory
    max_error_m: float = 0.0  # the largest |p - p_ref| over them (the estimate's position)
    sum_sq_m2: float = 0.0
    steps_outside: int = 0  # of the prescribed-performance envelope
    landed: bool = False  # landed and disarmed at the end

    @property
    def rms_error_m(self) -> float:
        return (self.sum_sq_m2 / self.steps) ** 0.5 if self.steps else float("nan")

    def add(self, out: ControllerStep) -> None:
        if out.tracking and out.valid:
            e = float(np.linalg.norm(out.e_p_m))
            self.steps += 1
            self.sum_sq_m2 += e * e
            self.max_error_m = max(self.max_error_m, e)
            self.steps_outside += 0 if out.inside else 1


class Vehicle:
    """The link to PX4: its messages, our heartbeat, setpoints and commands."""

    def __init__(self, url: str) -> None:
        # sysid 246 / compid 191: a ground station, as MAVSDK identifies itself
        self.mav = mavutil.mavlink_connection(url, source_system=246, source_component=191)
        hb = self.mav.wait_heartbeat(timeout=15)
        if hb is None:
            raise TimeoutError(f"no heartbeat on {url}")
        self.target = (hb.get_srcSystem(), hb.get_srcComponent())  # PX4: sysid 1, compid 1 (autopilot)
        self.custom_mode = 0
        self.armed = False
        self._last_hb_s = 0.0

    def recv(self, timeout_s: float = 1.0):
        """The newest LOCAL_POSITION_NED (None on timeout): after the first message, whatever else is
        waiting is read too, so that a loop that fell behind steps on the newest position, never on a
        backlog. Heartbeats update mode and arming on the way."""
        now = time.monotonic()
        if now - self._last_hb_s >= 1.0:  # ours, at 1 Hz
            self._last_hb_s = now
            self.mav.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        newest = None
        msg = self.mav.recv_match(type=WANTED, blocking=True, timeout=timeout_s)
        while msg is not None:
            if msg.get_type() == "LOCAL_POSITION_NED":
                newest = msg
            elif msg.get_srcComponent() == self.target[1]:  # the autopilot's HEARTBEAT
                self.custom_mode = msg.custom_mode
                self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            msg = self.mav.recv_match(type=WANTED, blocking=False)
        return newest

    def command(self, command: int, *params: float) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.mav.mav.command_long_send(*self.target, command, 0, *p)

    def send_accel(self, accel_ned_mps2: np.ndarray, time_boot_ms: int) -> None:
        ax, ay, az = accel_ned_mps2.tolist()
        self.mav.mav.set_position_target_local_ned_send(
            time_boot_ms, *self.target, mavlink.MAV_FRAME_LOCAL_NED, TYPE_MASK_ACCEL,
            0, 0, 0, 0, 0, 0, ax, ay, az, 0, 0,
        )  # fmt: skip


def _sample(msg) -> tuple[float, np.ndarray, np.ndarray]:
    return msg.time_boot_ms / 1000.0, np.array([msg.x, msg.y, msg.z]), np.array([msg.vx, msg.vy, msg.vz])


class PreFlight:
    """Before the first control step: hover setpoints for PRESTREAM_S of vehicle time (PX4 refuses OFFBOARD
    without a setpoint stream), then OFFBOARD, then arming, each asked again every second until the
    heartbeat shows it."""

    def __init__(self) -> None:
        self.t_first_s: float | None = None
        self.t_asked_s = -1e9

    def step(self, vehicle: Vehicle, t_s: float, time_boot_ms: int) -> None:
        vehicle.send_accel(np.zeros(3), time_boot_ms)  # 0 = hover: gravity is excluded
        if self.t_first_s is None:
            self.t_first_s = t_s
        if t_s - self.t_first_s < PRESTREAM_S or t_s - self.t_asked_s < 1.0:
            return
        self.t_asked_s = t_s
        if vehicle.custom_mode != PX4_OFFBOARD:
            vehicle.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
        else:
            vehicle.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)


def fly(
    plan: FlightPlan | str, url: str = "udpin:0.0.0.0:14540", variant: str = "ppc", timeout_s: float = 120.0
) -> Result:
    """Fly ``plan`` (a plan file or a FlightPlan) on the PX4 at ``url`` and land. Timeouts are wall-clock."""
    ctl = Controller.from_plan(plan, variant)
    vehicle = Vehicle(url)
    vehicle.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 1e6 / ctl.rate_hz)  # LOCAL_POSITION_NED
    pre, result, landing = PreFlight(), Result(), False
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            msg = vehicle.recv()
            if landing:  # AUTO.LAND: PX4 disarms itself after touchdown
                if not vehicle.armed:
                    result.landed = True
                    return result
                continue
            if msg is None:
                continue
            t_s, p, v = _sample(msg)
            in_offboard = vehicle.custom_mode == PX4_OFFBOARD
            if not ctl.started and not (in_offboard and vehicle.armed):
                ctl.observe(t_s, p, v)  # (the velocity filter learns the estimate's bias meanwhile)
                pre.step(vehicle, t_s, msg.time_boot_ms)
                continue
            if not in_offboard:  # a pilot or PX4's failsafe took over: never fight it
                raise RuntimeError(f"the vehicle left OFFBOARD (custom_mode {vehicle.custom_mode:#x})")
            out = ctl.step(t_s, p, v)  # the first one starts the take-off (its ground hold) from here
            vehicle.send_accel(out.accel_sp_ned_mps2, msg.time_boot_ms)
            result.add(out)
            if out.done:
                vehicle.command(mavlink.MAV_CMD_NAV_LAND)
                landing = True
        raise TimeoutError(f"the flight did not end within {timeout_s:g} s")
    finally:
        vehicle.mav.close()


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3):
        sys.exit("usage: pymavlink_ppc.py PLAN.toml [URL]  (default URL udpin:0.0.0.0:14540)")
    r = fly(sys.argv[1], sys.argv[2] if len(sys.argv) == 3 else "udpin:0.0.0.0:14540")
    print(
        f"tracked {r.steps} steps: rms {r.rms_error_m:.3f} m, max {r.max_error_m:.3f} m, "
        f"{r.steps_outside} outside the envelope; {'landed' if r.landed else 'not landed'}"
    )
