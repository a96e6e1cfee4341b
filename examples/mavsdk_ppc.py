"""Fly a flight plan with offboard's ``ppc`` controller in your own MAVSDK loop (MAVSDK 4's native API,
``pip install "mavsdk>=4"``; docs/library.md).

    python examples/mavsdk_ppc.py flights/square.toml udpin://0.0.0.0:14540

MAVSDK connects, switches to OFFBOARD, arms and lands; offboard's Controller turns each LOCAL_POSITION_NED
(received through MAVSDK's MavlinkDirect plugin, for the vehicle's own ``time_boot_ms``) into an
acceleration setpoint, sent with ``Offboard.set_acceleration_ned``. The plan's takeoff, its trajectory and
the envelope restart between them are the Controller's; landing when it says ``done`` is ours.
"""

from __future__ import annotations

import json
import queue
import sys
import time
from dataclasses import dataclass

import numpy as np
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.mavlink_direct import MavlinkDirect
from mavsdk.plugins.offboard import AccelerationNed, Offboard
from mavsdk.plugins.telemetry import FlightMode, Telemetry

from offboard import Controller, ControllerStep
from offboard.config import FlightPlan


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


def _p(s: dict) -> np.ndarray:
    return np.array([s["x"], s["y"], s["z"]])  # NED, m


def _v(s: dict) -> np.ndarray:
    return np.array([s["vx"], s["vy"], s["vz"]])  # NED, m/s


def _wait(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f"no {what} within {timeout_s:g} s")
        time.sleep(0.05)


def fly(
    plan: FlightPlan | str, url: str = "udpin://0.0.0.0:14540", variant: str = "ppc", timeout_s: float = 120.0
) -> Result:
    """Fly ``plan`` (a plan file or a FlightPlan) on the PX4 at ``url`` and land. Timeouts are wall-clock."""
    ctl = Controller.from_plan(plan, variant)
    drone = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    drone.add_any_connection(url)
    system = drone.first_autopilot(15.0)
    if system is None:
        raise TimeoutError(f"no autopilot on {url}")
    telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)
    direct = MavlinkDirect(system)
    positions: queue.Queue[dict] = queue.Queue()
    # LOCAL_POSITION_NED as the vehicle sent it: position, velocity and the vehicle's clock in one sample.
    # The callback runs on MAVSDK's thread: hand the sample over, never block or call MAVSDK there.
    handle = direct.subscribe_message(
        "LOCAL_POSITION_NED", lambda msg, _: positions.put(json.loads(msg.fields_json))
    )
    result = Result()
    try:
        _wait(lambda: telemetry.health().is_local_position_ok, 20.0, "local position")
        telemetry.set_rate_position_velocity_ned(ctl.rate_hz)  # one control step per position
        offboard.set_acceleration_ned(AccelerationNed(0.0, 0.0, 0.0))  # 0 = hover (gravity excluded)
        offboard.start()  # MAVSDK streams the setpoint, then switches to OFFBOARD
        action.arm()
        _wait(telemetry.armed, 5.0, "arming")
        while not positions.empty():  # before arming: the velocity filter learns the estimate's bias
            s = positions.get_nowait()
            ctl.observe(s["time_boot_ms"] / 1000.0, _p(s), _v(s))
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            s = positions.get(timeout=2.0)
            if telemetry.flight_mode() != FlightMode.OFFBOARD:  # a pilot or PX4 took over: never fight it
                raise RuntimeError(f"the vehicle left OFFBOARD (now {telemetry.flight_mode().name})")
            while not positions.empty():  # fallen behind: step on the newest position, not a backlog
                s = positions.get_nowait()
            out = ctl.step(s["time_boot_ms"] / 1000.0, _p(s), _v(s))  # the first: the take-off begins
            offboard.set_acceleration_ned(AccelerationNed(*out.accel_sp_ned_mps2.tolist()))
            result.add(out)
            if out.done:
                break
        else:
            raise TimeoutError(f"the plan did not finish within {timeout_s:g} s")
        action.land()  # AUTO.LAND; PX4 disarms itself after touchdown
        _wait(lambda: not telemetry.armed(), 60.0, "disarm after landing")
        result.landed = True
    finally:
        direct.unsubscribe_message(handle)
        for plugin in (direct, offboard, action, telemetry):
            plugin.destroy()
        drone.destroy()
    return result


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3):
        sys.exit("usage: mavsdk_ppc.py PLAN.toml [URL]  (default URL udpin://0.0.0.0:14540)")
    r = fly(sys.argv[1], sys.argv[2] if len(sys.argv) == 3 else "udpin://0.0.0.0:14540")
    print(
        f"tracked {r.steps} steps: rms {r.rms_error_m:.3f} m, max {r.max_error_m:.3f} m, "
        f"{r.steps_outside} outside the envelope; {'landed' if r.landed else 'not landed'}"
    )
