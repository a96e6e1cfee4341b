"""In-process flight speed, this tree against a baseline tree, side by side in one run; and the check that
both give the same numbers.

The flights are benchmarks/campaign_scaling.py's (figure-8, 31 s simulated, ``ppc``, the
paper_disturbance conditions, no logs), flown one after the other in one process per tree. The two trees
take turns (baseline, this, baseline, this, ... for --rounds rounds) so that the machine's load falls on
both alike. Printed per tree: flights/s (wall), CPU seconds per flight, the ratio to the baseline, and
whether every flight's rms_truth_m, J_common and sample count are the same (they must be: the speed work
does not change results of a seeded flight).

Make the baseline tree from a commit without touching this worktree:

    mkdir -p /tmp/base && git archive <commit> | tar -x -C /tmp/base
    python benchmarks/inprocess_speed.py --baseline /tmp/base [--flights 20] [--rounds 3]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _worker(tree: Path, flights: int) -> None:
    sys.path.insert(0, str(tree))
    from offboard.campaign.flight import fly_sim
    from offboard.campaign.session import make_tasks
    from offboard.campaign.spec import load_spec

    spec = load_spec(tree / "flights" / "campaigns" / "paper_disturbance.toml")
    spec = type(spec)(
        **{**spec.__dict__, "plans": (tree / "flights" / "figure8.toml",), "variants": ("ppc",)}
    )
    tasks = make_tasks(spec, flights + 1, "sim", out=Path("/nonexistent"), logs="none", px4=None)
    fly_sim(tasks[-1])  # warm: numba's cache, the plan cache
    c0, w0 = time.process_time(), time.perf_counter()
    rows = [fly_sim(t) for t in tasks[:-1]]
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    results = [[repr(r["rms_truth_m"]), repr(r["J_common"]), r["samples"], r["outcome"]] for r in rows]
    print(json.dumps({"cpu_s": cpu, "wall_s": wall, "results": results}))


def _run(tree: Path, flights: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run(
        [sys.executable, __file__, "--worker", str(tree), "--flights", str(flights)],
        env=env,
        cwd=tree,
        capture_output=True,
        text=True,
        check=False,
    )
    if out.returncode != 0:
        sys.exit(f"inprocess_speed: the flights in {tree} failed: {out.stderr.strip().splitlines()[-1:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", type=Path, help="a source tree of the commit to compare with")
    ap.add_argument("--flights", type=int, default=20, help="flights per tree and round (default 20)")
    ap.add_argument("--rounds", type=int, default=3, help="rounds, the trees taking turns (default 3)")
    ap.add_argument("--worker", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker is not None:
        _worker(args.worker, args.flights)
        return
    if args.baseline is None or not (args.baseline / "offboard").is_dir():
        sys.exit(f"inprocess_speed: --baseline {args.baseline}: not a source tree (no offboard/ in it)")
    trees = {"baseline": args.baseline.resolve(), "this tree": ROOT}
    acc: dict[str, dict] = {k: {"cpu_s": 0.0, "wall_s": 0.0, "n": 0, "results": []} for k in trees}
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    for _ in range(args.rounds):
        for name, tree in trees.items():
            r = _run(tree, args.flights)
            a = acc[name]
            a["cpu_s"] += r["cpu_s"]
            a["wall_s"] += r["wall_s"]
            a["n"] += len(r["results"])
            a["results"] = r["results"]  # the same flights every round
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    base = acc["baseline"]
    print(f"{'tree':<10} {'flights':>7} {'flights/s':>9} {'CPU s/flight':>12} {'x baseline':>10}")
    for name, a in acc.items():
        per_s = a["n"] / a["wall_s"]
        print(
            f"{name:<10} {a['n']:>7} {per_s:>9.2f} {a['cpu_s'] / a['n']:>12.3f} "
            f"{per_s / (base['n'] / base['wall_s']):>10.2f}"
        )
    same = acc["this tree"]["results"] == base["results"]
    n = len(base["results"])
    print(f"results identical (rms_truth_m, J_common, samples, outcome of {n} flights): {same}")
    if not same:
        sys.exit(1)


if __name__ == "__main__":
    main()
