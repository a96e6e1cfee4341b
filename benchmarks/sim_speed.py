"""Headless simulation speed: simulated seconds per wall-clock second at 1 kHz physics.

Prints sim_bridge's full stack (plant + motors + autopilot cascade + estimator + disturbance) next to a
minimal point-mass integrator (p' = v, v' = a + g, semi-implicit, 1 kHz) measured in the same run, and
the ratio between them. The scenario is a flight as the controller flies it: armed in OFFBOARD, an
acceleration setpoint every 20 ms (50 Hz), the vehicle airborne. The plant, attitude and rate loops, mixer
and estimator run compiled (numba, sim_bridge/kernels.py); commander, position loop and setpoint handling
in Python. Also printed: how long importing the simulation took (loading the kernels from numba's cache,
or compiling them into a cold one), which no flight pays once it has started.

    python benchmarks/sim_speed.py [--seconds 20] [--disturbance gusts] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

_t0 = time.perf_counter()
from sim_bridge.simulation import SimConfig, Simulation  # noqa: E402  (loads the compiled kernels)

IMPORT_S = time.perf_counter() - _t0

NAN = math.nan


def point_mass(seconds: float, physics_hz: float = 1000.0) -> float:
    """Wall seconds to integrate a point mass for `seconds` of simulated time."""
    dt = 1.0 / physics_hz
    px = py = pz = vx = vy = vz = 0.0
    ax, ay, az = 0.1, -0.1, -9.80665
    t0 = time.perf_counter()
    for _ in range(round(seconds * physics_hz)):
        vx += ax * dt
        vy += ay * dt
        vz += (az + 9.80665) * dt
        px += vx * dt
        py += vy * dt
        pz += vz * dt
    wall = time.perf_counter() - t0
    assert math.isfinite(px + py + pz)
    return wall


def full_stack(seconds: float, disturbance: str) -> tuple[float, float, Simulation]:
    sim = Simulation(SimConfig(disturbance=disturbance, physics_hz=1000.0, seed=1))
    n3 = (NAN, NAN, NAN)
    sim.set_position_target_local_ned(1, 3576, (0.0, 0.0, -5.0), n3, n3, NAN, NAN)
    sim.command_long(176, (1, 6, 0, 0, 0, 0, 0))
    sim.command_long(400, (1, NAN, NAN, NAN, NAN, NAN, NAN))
    for _ in range(400):  # climb to 5 m first (not timed)
        sim.set_position_target_local_ned(1, 3576, (0.0, 0.0, -5.0), n3, n3, NAN, NAN)
        sim.step(0.02)
    t_start = sim.time_s
    c0 = time.process_time()
    t0 = time.perf_counter()
    k = 0
    while sim.time_s - t_start < seconds:
        a = 0.5 * math.sin(0.5 * k * 0.02)
        sim.set_position_target_local_ned(1, 3135, n3, n3, (a, -a, 0.0), NAN, NAN)
        sim.step(0.02)
        k += 1
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    assert sim.armed and sim.mode == "OFFBOARD" and not sim.truth.on_ground
    return wall, cpu, sim


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per measurement")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs (default 3)")
    ap.add_argument("--disturbance", default="gusts", help="disturbance for the full stack (default gusts)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args()
    seconds = args.seconds
    reps = max(1, args.repeat)
    wall_pm = min(point_mass(seconds) for _ in range(reps))
    plain = [full_stack(seconds, "none") for _ in range(reps)]
    dist = [full_stack(seconds, args.disturbance) for _ in range(reps)]
    wall_plain, cpu_plain = min(r[0] for r in plain), min(r[1] for r in plain)
    wall_full, cpu_full = min(r[0] for r in dist), min(r[1] for r in dist)
    sim = plain[0][2]
    rows = [
        ("point mass (p'=v, v'=a+g)", wall_pm, wall_pm),
        ("sim_bridge full stack, no disturbance", wall_plain, cpu_plain),
        (f"sim_bridge full stack, {args.disturbance}", wall_full, cpu_full),
    ]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    result: dict[str, object] = {
        name: {"wall_s": w, "cpu_s": c, "realtime_x": seconds / w, "realtime_x_cpu": seconds / c}
        for name, w, c in rows
    }
    result["full_over_point_mass"] = wall_plain / wall_pm
    result["physics_hz"] = sim.physics_hz
    result["simulated_s"] = seconds
    result["load_average_1min"] = load
    result["import_s"] = IMPORT_S
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(
        f"headless, {sim.physics_hz:g} Hz physics, {seconds:g} simulated s per run, best of {reps}, "
        f"{os.cpu_count()} CPUs, load average {load:.2f}"
    )
    print(f"{'integrator':<40} {'wall s':>7} {'x real time':>12} {'us/step':>8} {'x (CPU time)':>13}")
    for name, w, c in rows:
        print(
            f"{name:<40} {w:7.3f} {seconds / w:12.1f} {1e6 * w / (seconds * sim.physics_hz):8.2f} "
            f"{seconds / c:13.1f}"
        )
    x = seconds / wall_plain
    print(
        f"full stack costs {wall_plain / wall_pm:.0f}x the point mass per simulated second; "
        f"target >= 100x real time: {'met' if x >= 100.0 else 'NOT met'} ({x:.0f}x wall clock)"
    )
    print(
        f"importing the simulation (compiled kernels from numba's cache, or compiled into a cold one) "
        f"took {IMPORT_S:.2f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
