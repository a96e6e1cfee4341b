"""Campaign throughput: flights per second with 1 and 2 local worker processes and through a Dask
LocalCluster (2 workers), the same flights in one run, side by side; optionally PX4 SITL (SIH) with 1
and 2 instances in parallel.

The flights are what ``offboard campaign`` flies: the in-process sim_bridge, the full flight (connect,
prestream, takeoff, track, land, disarm) of flights/figure8.toml (31 s of simulated time each) with the
``ppc`` controller under flights/campaigns/paper_disturbance.toml's conditions (the paper's d_v at a
random scale, gusts, mass +-20 %, sensor noise), no logs. Every configuration flies the same runs (the
same sampled conditions), so the rows differ only in where they ran. Each configuration's time includes
starting its workers (the pool forks with the compiled kernels loaded; Dask's workers load them from
numba's cache), as a campaign pays it once.

Printed: flights/s, the ratio to 1 worker, and the time 1000 such flights would take at that rate (the
target: 1000 in-process 30-s flights in under 3 minutes on 2 cores). With --px4: PX4 SITL runs (each boots
a fresh PX4, flies figure-8 with ``ppc``, stops it) with 1 and 2 workers (target: 2 instances >= 1.6x one).
The machine's load average is printed before and after; a busy machine lowers every number alike.

    python benchmarks/campaign_scaling.py [--flights 40] [--configs pool1,pool2,dask] [--no-dask]
        [--px4 DIR_OR_ARCHIVE --px4-flights 4]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offboard.campaign import execute
from offboard.campaign.session import make_tasks
from offboard.campaign.spec import load_spec

ROOT = Path(__file__).resolve().parents[1]


def _tasks(n: int, vehicle: str, px4: str | None) -> list[dict]:
    spec = load_spec(ROOT / "flights" / "campaigns" / "paper_disturbance.toml")
    spec = type(spec)(
        **{**spec.__dict__, "plans": (ROOT / "flights" / "figure8.toml",), "variants": ("ppc",)}
    )
    if vehicle == "px4":  # SIH takes the airframe's conditions only
        spec = type(spec)(**{**spec.__dict__, "profiles": {"px4": "px4_sih"}})
    return make_tasks(spec, n, vehicle, out=Path("/nonexistent"), logs="none", px4=px4)


def _time(label: str, run: object) -> dict:
    t0 = time.perf_counter()
    rows = []
    for _task, row, err in run:  # type: ignore[attr-defined]
        if row is None:
            print(f"  {label}: failed: {err}", file=sys.stderr)
        else:
            rows.append(row)
    wall = time.perf_counter() - t0
    done = [r for r in rows if r["outcome"] == "completed"]
    return {
        "label": label,
        "flights": len(rows),
        "completed": len(done),
        "wall_s": wall,
        "per_s": len(rows) / wall,
    }


def _print(results: list[dict], base: dict, per: str = "1000 flights") -> None:
    print(
        f"{'configuration':<28} {'flights':>7} {'ok':>4} {'wall s':>8} {'flights/s':>9} "
        f"{'x 1 worker':>10} {per:>14}"
    )
    for r in results:
        t1000 = 1000.0 / r["per_s"]
        print(
            f"{r['label']:<28} {r['flights']:>7} {r['completed']:>4} {r['wall_s']:>8.1f} {r['per_s']:>9.2f} "
            f"{r['per_s'] / base['per_s']:>10.2f} {t1000 / 60:>11.1f} min"
        )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=40, help="in-process flights per configuration (0: none)")
    ap.add_argument("--no-dask", action="store_true", help="skip the Dask LocalCluster row")
    ap.add_argument(
        "--configs",
        default="pool1,pool2,dask",
        help="which rows, comma-separated among pool1, pool2, dask (e.g. pool2 with --flights 1000)",
    )
    ap.add_argument(
        "--px4", default=None, help="PX4 SITL build or archive: also measure SIH 1 vs 2 instances"
    )
    ap.add_argument("--px4-flights", type=int, default=4, help="PX4 flights per configuration")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    load0 = os.getloadavg()
    load1 = load0
    out: list[dict] = []
    if args.flights > 0:  # 0: only the PX4 rows
        tasks = _tasks(args.flights, "sim", None)
        configs = args.configs.split(",")
        if "pool1" in configs:
            out.append(_time("local pool, 1 worker", execute.run_local(tasks, 1)))
        if "pool2" in configs:
            out.append(_time("local pool, 2 workers", execute.run_local(tasks, 2)))
        if "dask" in configs and not args.no_dask:
            out.append(_time("dask LocalCluster, 2 workers", execute.run_dask(tasks, "local", 2)))
        load1 = os.getloadavg()
        print(
            "in-process flights: figure-8 (31 s simulated), ppc, paper_disturbance conditions; "
            f"cores {os.cpu_count()}"
        )
        print(
            f"load average before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, "
            f"after {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}"
        )
        _print(out, out[0])
    px4_out: list[dict] = []
    if args.px4:
        from offboard.px4sitl import find_sitl, instance_in_use

        root = str(find_sitl(args.px4))
        free = [i for i in range(9) if not instance_in_use(i)][:2]  # other users' PX4s keep theirs
        ptasks = _tasks(args.px4_flights, "px4", root)
        px4_out.append(_time("PX4 SIH, 1 instance", execute.run_local(ptasks, 1, free[:1])))
        px4_out.append(_time("PX4 SIH, 2 instances", execute.run_local(ptasks, 2, free)))
        load2 = os.getloadavg()
        print(
            "PX4 SITL SIH flights: figure-8, ppc, speed 1; "
            f"load average after {load2[0]:.2f} {load2[1]:.2f} {load2[2]:.2f}"
        )
        _print(px4_out, px4_out[0])
    if args.json:
        print(json.dumps({"sim": out, "px4": px4_out, "load_before": load0, "load_after": load1}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
