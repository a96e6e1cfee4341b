"""Median microseconds per controller step, each variant against a minimal PD step, in one run.

    python benchmarks/controller_step.py [--steps N]

Quadrotor case: each Contract 2 controller flies its own point mass at 50 Hz with a constant disturbance,
following a circle (so the critic learns and nothing is trivially zero). Only the step call is timed; each
variant's run is paired with a PD run just before it, and its x PD is the median of those paired ratios.
Target (docs/benchmarks.md): the ppc step at most 3x the minimal PD step. ppc, wppc and pid fly the compiled
kernels (offboard/control/kernel/, the one copy of each step); paper is numpy. The kernels are compiled,
or loaded from numba's cache, once per process before anything is timed; the time that takes is printed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

_t_import = time.perf_counter()
from offboard.control import VARIANTS, PositionControllerConfig, kernel, make_position_controller  # noqa: E402
from offboard.trajectory import Circle, RefSample  # noqa: E402

IMPORT_S = time.perf_counter() - _t_import  # includes importing numba

KP = np.array([1.0, 1.0, 1.0])
KD = np.array([2.5, 2.5, 2.5])


def pd_step(p: np.ndarray, v: np.ndarray, ref: RefSample) -> np.ndarray:
    """The minimal PD position controller: a = a_d + Kp (p_d - p) + Kd (v_d - v)."""
    return ref.a_ned_mps2 + KP * (ref.p_ned_m - p) + KD * (ref.v_ned_mps - v)


DIST = np.array([0.3, -0.2, 0.4])  # constant unknown disturbance, m/s^2
TRAJ = Circle([0, 0, -2], 2.0, 10.0, laps=100, ramp_s=2.0)


def _fly(step, steps: int) -> list[int]:
    """Closed loop on a point mass p'' = a + DIST at 50 Hz; returns the ns of every timed step call."""
    p, v, t = np.array([2.0, 0.0, -2.0]), np.zeros(3), 0.0
    clock = time.perf_counter_ns
    samples = []
    for _ in range(steps):
        ref = TRAJ.sample(t)
        s = clock()
        a = step(t, p, v, ref)
        samples.append(clock() - s)
        v = v + 0.02 * (a + DIST)
        p = p + 0.02 * v
        t += 0.02
    return samples


def _time_pd(steps: int) -> float:
    """Median us per step of one run of the minimal PD step."""
    return statistics.median(_fly(lambda t, p, v, ref: pd_step(p, v, ref), steps)) / 1000.0


def _time_variant(variant: str, steps: int, repeats: int) -> tuple[float, float, float, float]:
    """(best median us per step, median over the repeats of the ratio to a PD run made just before it,
    best PD median, fraction of saturated steps). Pairing each run with its own PD run keeps the ratio
    steady on a shared machine whose load changes between runs."""
    best, ratios, pds, sat = [], [], [], 0.0
    for _ in range(repeats):
        pd_us = _time_pd(steps)
        cfg = PositionControllerConfig(variant=variant)
        ctl = make_position_controller(cfg)
        ctl.reset(0.0, np.array([2.0, 0.0, -2.0]), np.zeros(3), TRAJ.sample(0.0))
        n_sat = [0]

        def step(t, p, v, ref, ctl=ctl, n_sat=n_sat):
            out = ctl.step(t, p, v, ref)
            n_sat[0] += out.saturated
            return out.accel_sp_ned_mps2

        us = statistics.median(_fly(step, steps)) / 1000.0
        best.append(us)
        pds.append(pd_us)
        ratios.append(us / pd_us)
        sat = n_sat[0] / steps
    return min(best), statistics.median(ratios), min(pds), sat


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    ready = []
    for name, get in (("ppc/wppc", kernel.step_kernel), ("pid", kernel.pid_kernel)):
        t = time.perf_counter()
        kern = get()  # what the first controller of the variant does; timed here, outside any step
        how = "from numba's cache" if sum(kern.stats.cache_hits.values()) else "compiled, no cache yet"
        ready.append(f"{name} {time.perf_counter() - t:.2f} s ({how})")
    rows = [(variant, *_time_variant(variant, args.steps, args.repeats)) for variant in VARIANTS]
    pd_us = min(r[3] for r in rows)
    print(f"controller step, quadrotor case, {args.steps} steps, median of each run, best of {args.repeats}")
    print(f"{'variant':<18}{'us/step':>10}{'x PD':>8}{'saturated':>11}   (x PD: median of paired runs)")
    print(f"{'PD (min)':<18}{pd_us:>10.2f}{1.0:>8.2f}{'-':>11}")
    for variant, us, ratio, _, sat in rows:
        print(f"{variant:<18}{us:>10.2f}{ratio:>8.2f}{sat:>10.0%}")
    print(
        f"kernels: import of offboard.control (numba included) {IMPORT_S:.2f} s; ready once per process, "
        f"{', '.join(ready)}"
    )
    ppc = next(ratio for variant, _, ratio, _, _ in rows if variant == "ppc")
    print(f"target ppc <= 3x PD: {'met' if ppc <= 3 else 'NOT met'} ({ppc:.2f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
