"""The runner's memory over a long flight: a hover of MINUTES simulated minutes, in process on a real
sim_bridge Simulation (no log, so only the runner, machine and controller hold memory), with the
process's resident memory sampled from the step hook. Printed side by side from the same run: resident
memory when tracking starts, at a tenth of the flight and at its end, the growth between them, and what
a list of per-step error vectors (the runner's former statistics) would hold by the end.

    python benchmarks/runner_memory.py [--minutes 30] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from offboard.config import load_plan
from offboard.flight.machine import Phase
from offboard.flight.runner import FlightRunner
from offboard.transport.inprocess import InProcessLink
from sim_bridge.simulation import SimConfig, Simulation

FLIGHTS = Path(__file__).resolve().parents[1] / "flights"
PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE


def fly(minutes: float) -> dict[str, Any]:
    plan = load_plan(FLIGHTS / "hover.toml")
    plan = dataclasses.replace(plan, plan=dataclasses.replace(plan.plan, duration_s=minutes * 60.0))
    samples: list[tuple[float, int]] = []  # (t_s, rss) every 500 steps while tracking
    steps = [0]

    def hook(t_s: float, phase: Phase, ref: Any, out: Any) -> None:
        if phase is Phase.TRACK:
            if steps[0] % 500 == 0:
                samples.append((t_s, rss_bytes()))
            steps[0] += 1

    sim = Simulation(SimConfig(seed=1))
    runner = FlightRunner(
        plan, InProcessLink(sim, position_rate_hz=plan.controller.rate_hz), record_raw=False, on_step=hook
    )
    t0 = time.perf_counter()
    res = runner.run()
    wall = time.perf_counter() - t0
    start = samples[0][1]
    tenth = next(r for t, r in samples if t - samples[0][0] >= 0.1 * minutes * 60.0)
    end = samples[-1][1]
    per_step_list = steps[0] * (sys.getsizeof(np.zeros(3)) + 8)  # an ndarray(3) and its list slot
    return {
        "minutes": minutes,
        "outcome": res.outcome,
        "tracking_steps": steps[0],
        "wall_s": round(wall, 1),
        "rss_start_mib": round(start / 2**20, 2),
        "rss_tenth_mib": round(tenth / 2**20, 2),
        "rss_end_mib": round(end / 2**20, 2),
        "growth_start_to_end_pct": round(100.0 * (end - start) / start, 2),
        "growth_tenth_to_end_pct": round(100.0 * (end - tenth) / tenth, 2),
        "former_list_mib": round(per_step_list / 2**20, 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    r = fly(args.minutes)
    if args.json:
        print(json.dumps(r))
        return
    print(
        f"hover, {r['minutes']:g} simulated minutes, {r['tracking_steps']} tracking steps, "
        f"{r['wall_s']} s wall"
    )
    print(f"outcome: {r['outcome']}")
    print(f"{'':24}{'RSS [MiB]':>12}")
    print(f"{'tracking starts':24}{r['rss_start_mib']:>12.2f}")
    print(f"{'a tenth of the flight':24}{r['rss_tenth_mib']:>12.2f}")
    print(f"{'end of tracking':24}{r['rss_end_mib']:>12.2f}")
    print(
        f"growth: {r['growth_start_to_end_pct']:+.2f} % start->end, {r['growth_tenth_to_end_pct']:+.2f} % "
        f"tenth->end; a list per step would hold {r['former_list_mib']:.2f} MiB by the end"
    )


if __name__ == "__main__":
    main()
