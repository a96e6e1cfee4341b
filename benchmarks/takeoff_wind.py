"""Take-off in a steady wind, PX4 SIH and sim_bridge side by side (docs/takeoff.md).

    python benchmarks/takeoff_wind.py [--px4 DIR_OR_ARCHIVE] [--instance 4] [--variant ppc]
                                      [--cases N] [--ground-hold S] [--no-px4] [--no-sim] [--json]

Each case is a steady wind of 3-4 m/s from its own direction (CASES, SIH's FROM convention: the air moves
the other way). PX4: a fresh SIH instance booted with SIH_WIND_N / SIH_WIND_E, flown over MAVLink; its true
position from SIH's display link (offboard/transport/truth.py). sim_bridge: its sihsim_quadx with the same
air velocity (``disturbance = "wind"``), in this process behind real UDP, truth from the plant. The plan is
flights/hover.toml with 2 s of tracking. Per case: the largest downwind displacement of the truth (and of
the estimate) from the climb's start over the take-off (climb and settle), and the control steps outside
the take-off envelope (``steps_outside_takeoff``). ``--ground-hold 0`` flies the take-off as it was before
the ground hold (the climb at arming).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from offboard.config import FlightPlan, load_plan  # noqa: E402
from offboard.flight.machine import Phase  # noqa: E402
from offboard.flight.runner import FlightRunner  # noqa: E402

DEFAULT_ARCHIVE = ROOT.parent / "shared" / "px4-sitl" / "px4-sitl-sih.tar.zst"
# (wind speed m/s, direction it blows FROM, deg from north): several directions, 3-4 m/s
CASES = [(3.35, 26.57), (3.0, 90.0), (4.0, 180.0), (3.5, 270.0), (3.8, 135.0)]
SIM_SPEED = 1.0  # real time: the in-thread sim and the runner share the interpreter


def air_ned_mps(speed_mps: float, from_deg: float) -> np.ndarray:
    """The air's velocity over ground (NED) of a wind blowing FROM ``from_deg`` (SIH's convention)."""
    a = math.radians(from_deg)
    return np.array([-speed_mps * math.cos(a), -speed_mps * math.sin(a), 0.0])


def sih_params(speed_mps: float, from_deg: float) -> dict[str, float]:
    a = math.radians(from_deg)
    return {"SIH_WIND_N": round(speed_mps * math.cos(a), 4), "SIH_WIND_E": round(speed_mps * math.sin(a), 4)}


class DriftProbe:
    """The on_step hook: over the take-off (phase TAKEOFF, from the climb's start), the largest downwind
    displacement of the truth and of the estimate from where the climb started."""

    def __init__(self, downwind: np.ndarray, truth: Callable[[], np.ndarray | None]) -> None:
        self.downwind = downwind[:2] / np.linalg.norm(downwind[:2])
        self.truth = truth
        self.t0: np.ndarray | None = None
        self.e0: np.ndarray | None = None
        self.truth_m: list[float] = []
        self.est_m: list[float] = []
        self.outside = np.zeros(6, dtype=int)  # steps outside per channel px py pz vx vy vz

    def __call__(self, t_s: float, phase: Phase, ref: Any, out: Any) -> None:
        if phase is not Phase.TAKEOFF or not out.valid:
            return
        e = np.concatenate([out.e_p_m, out.e_v_mps])
        self.outside += (e <= out.lower) | (e >= out.upper)
        est = np.asarray(ref.p_ned_m[:2], dtype=float) + np.asarray(out.e_p_m[:2], dtype=float)
        if self.e0 is None:
            self.e0 = est
        self.est_m.append(float(self.downwind @ (est - self.e0)))
        p = self.truth()
        if p is None or not np.all(np.isfinite(p)):
            return
        if self.t0 is None:
            self.t0 = p[:2]
        self.truth_m.append(float(self.downwind @ (p[:2] - self.t0)))

    def result(self) -> dict[str, Any]:
        names = ("px", "py", "pz", "vx", "vy", "vz")
        return {
            "drift_truth_m": max(self.truth_m) if self.truth_m else math.nan,
            "drift_est_m": max(self.est_m) if self.est_m else math.nan,
            "outside_channels": ",".join(f"{n}:{k}" for n, k in zip(names, self.outside, strict=True) if k),
        }


def hover_plan(variant: str, ground_hold_s: float | None, profile: str | None = None) -> FlightPlan:
    """flights/hover.toml with 2 s of tracking, ``variant``, and a vehicle profile if given."""
    path = ROOT / "flights" / "hover.toml"
    if profile is not None:  # the profile's actuator model, gains and caps (offboard/vehicle.py)
        tmp = Path(tempfile.mkdtemp(prefix="takeoff_wind_")) / "hover.toml"
        tmp.write_text(path.read_text() + f'\n[vehicle]\nprofile = "{profile}"\n')
        path = tmp
    plan = load_plan(path)
    plan = dataclasses.replace(
        plan,
        plan=dataclasses.replace(plan.plan, duration_s=2.0),
        controller=dataclasses.replace(plan.controller, variant=variant),
    )
    if ground_hold_s is not None:
        plan = dataclasses.replace(
            plan, takeoff=dataclasses.replace(plan.takeoff, ground_hold_s=ground_hold_s)
        )
    return plan


def _row(res: Any, probe: DriftProbe) -> dict[str, Any]:
    return {
        **probe.result(),
        "steps_outside_takeoff": int(res.steps_outside_takeoff),
        "tracking_violations": int(res.tracking_violations),
        "outcome": res.outcome,
        "reason": res.reason,
    }


def fly_px4(root: Path, instance: int, plan: FlightPlan, speed: float, from_deg: float) -> dict[str, Any]:
    from offboard.px4sitl import Px4Sitl
    from offboard.transport.mavlink import MavlinkLink
    from offboard.transport.truth import GroundTruth

    with Px4Sitl(root, instance, params=sih_params(speed, from_deg)).start() as px4:
        gt = GroundTruth(px4.truth_url)
        gt.start(None)
        try:

            def truth() -> np.ndarray | None:
                last = gt.last
                return None if last is None else np.array(last["position_ned_m"], dtype=float)

            probe = DriftProbe(air_ned_mps(speed, from_deg), truth)
            link = MavlinkLink(px4.offboard_url, vehicle_sysid=px4.sysid)
            res = FlightRunner(plan, link, connection=px4.offboard_url, on_step=probe).run()
        finally:
            gt.stop()
    return _row(res, probe)


def fly_sim(plan: FlightPlan, speed: float, from_deg: float, seed: int) -> dict[str, Any]:
    from offboard.transport.mavlink import MavlinkLink
    from sim_bridge.links import ServerConfig
    from sim_bridge.server import SimServer
    from sim_bridge.simulation import SimConfig, Simulation

    air = air_ned_mps(speed, from_deg)
    wind = (float(air[0]), float(air[1]), 0.0)
    sim = Simulation(SimConfig(airframe="sihsim_quadx", disturbance="wind", wind_ned_mps=wind, seed=seed))
    link = MavlinkLink("udpin://127.0.0.1:0")
    link.bind()
    server = SimServer(
        sim,
        ServerConfig(
            bind_host="127.0.0.1", api_port=0, api_remote_port=link.local_port, gcs_port=None, speed=SIM_SPEED
        ),
    )

    def truth() -> np.ndarray:
        with server.lock:
            return np.array(server.sim.truth.p_ned_m, dtype=float)

    probe = DriftProbe(air, truth)
    server.start()
    try:
        res = FlightRunner(plan, link, speed=SIM_SPEED, on_step=probe, connection=link.url).run()
    finally:
        server.stop()
    return _row(res, probe)


def _fmt(x: float) -> str:
    return "   -" if not math.isfinite(x) else f"{x:5.2f}"


def table(rows: list[dict[str, Any]]) -> str:
    head = (
        f"{'vehicle':10s} {'from':>5s} {'m/s':>5s} {'drift truth m':>13s} {'drift est m':>11s} "
        f"{'steps_outside_takeoff':>21s} {'track viol':>10s}  outcome"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['vehicle']:10s} {r['from_deg']:5.0f} {r['wind_mps']:5.2f} {_fmt(r['drift_truth_m']):>13s} "
            f"{_fmt(r['drift_est_m']):>11s} {r['steps_outside_takeoff']:21d} {r['tracking_violations']:10d}  "
            f"{r['outcome']} {r['outside_channels']}"
        )
    for vehicle in sorted({r["vehicle"] for r in rows}):
        mine = [r for r in rows if r["vehicle"] == vehicle]
        worst = max((r["drift_truth_m"] for r in mine), default=math.nan)
        outside = sum(r["steps_outside_takeoff"] for r in mine)
        lines.append(
            f"{vehicle}: worst downwind drift {worst:.2f} m, {outside} steps outside in {len(mine)} runs"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px4", default=os.environ.get("OFFBOARD_PX4_SITL", str(DEFAULT_ARCHIVE)))
    ap.add_argument("--instance", type=int, default=4)
    ap.add_argument("--variant", default="ppc")
    ap.add_argument("--cases", type=int, default=len(CASES))
    ap.add_argument("--first", type=int, default=0, help="start at this case")
    ap.add_argument(
        "--ground-hold", type=float, default=None, help="[takeoff] ground_hold_s (default: plan's)"
    )
    ap.add_argument("--profile", default=None, help="a vehicle profile for the plan (e.g. px4_sih)")
    ap.add_argument("--usde-k", type=float, default=None, help="[controller] usde_k_s for the whole flight")
    ap.add_argument("--no-px4", action="store_true")
    ap.add_argument("--no-sim", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    plan = hover_plan(args.variant, args.ground_hold, args.profile)
    if args.usde_k is not None:
        ctrl = dataclasses.replace(plan.controller, usde_k_s=args.usde_k)
        plan = dataclasses.replace(plan, controller=ctrl)
    rows: list[dict[str, Any]] = []
    root = None
    if not args.no_px4:
        from offboard.px4sitl import find_sitl

        root = find_sitl(args.px4)
    for i, (speed, from_deg) in list(enumerate(CASES))[args.first : args.first + args.cases]:
        base = {"from_deg": from_deg, "wind_mps": speed}
        if root is not None:
            rows.append({"vehicle": "px4_sih", **base, **fly_px4(root, args.instance, plan, speed, from_deg)})
            print(table(rows[-1:]).splitlines()[2], flush=True)
        if not args.no_sim:
            rows.append({"vehicle": "sim_bridge", **base, **fly_sim(plan, speed, from_deg, seed=10 + i)})
            print(table(rows[-1:]).splitlines()[2], flush=True)
    hold = plan.takeoff.ground_hold_s
    prof = f", profile {args.profile}" if args.profile else ""
    print(
        f"\nvariant {args.variant}, ground_hold_s {hold:g}, hover.toml (2 s tracking){prof}\n" + table(rows)
    )
    if args.json:
        print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
