"""Baseline on real PX4: a plan (default flights/figure8.toml, no disturbance) flown by each controller
variant on PX4 v1.16 SITL (SIH), tracking error against the estimate and against the ground truth.

    python benchmarks/px4_figure8.py [--px4 DIR_OR_ARCHIVE] [--runs 2] [--variants ppc,wppc,pid]
                                     [--plan flights/figure8.toml] [--profile px4_sih] [--instance N]
                                     [--logs DIR] [--json] [--vehicle sim [--airframe sihsim_quadx]]

Each run boots a fresh PX4 instance (factory parameters, same instance number every time), flies
``offboard fly PLAN --truth`` as a subprocess with the plan's ``[controller] variant`` replaced, stops PX4
and reads the log. Errors are over the track phase only (as ``offboard fly`` reports them): rms per axis
of estimate - reference ("est") and of truth - reference ("truth", the true position from SIH's
HIL_STATE_QUATERNION, see offboard/transport/truth.py); "est-truth" is the estimator's rms error; "drift"
that error less its value where the references were anchored (truth = est - drift, step by step); "viol"
the control steps outside the envelope (all phases, as ``offboard fly`` counts them).
PX4 is found from --px4, else $OFFBOARD_PX4_SITL, else ../shared/px4-sitl/px4-sitl-sih.tar.zst.
``--vehicle sim`` flies sim_bridge instead (``offboard demo``, its default airframe); with ``--airframe``
sim_bridge runs as its own child process with that airframe and is flown with ``offboard fly --truth``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from offboard.errors import OffboardError  # noqa: E402
from offboard.flight.session import SimChild, sim_command  # noqa: E402
from offboard.px4sitl import Px4Sitl, find_sitl, free_instance  # noqa: E402
from offboard.recording.reader import read_log  # noqa: E402
from offboard.review import metrics as M  # noqa: E402
from offboard.review.summary import times, truth_review, vec  # noqa: E402

DEFAULT_ARCHIVE = ROOT.parent / "shared" / "px4-sitl" / "px4-sitl-sih.tar.zst"


def plan_with_variant(plan: Path, variant: str, out_dir: Path, profile: str | None = None) -> Path:
    text = plan.read_text()
    new, n = re.subn(r'(?m)^(variant\s*=\s*)"[^"]*"', rf'\g<1>"{variant}"', text, count=1)
    if n != 1:
        raise SystemExit(f"{plan}: no [controller] variant line to replace")
    if profile is not None:
        if re.search(r"(?m)^\[vehicle\]", new):
            raise SystemExit(f"{plan}: has a [vehicle] table already; drop --profile")
        new += f'\n[vehicle]\nprofile = "{profile}"\n'  # a vehicle profile of flights/vehicles/
    out = out_dir / f"{plan.stem}_{variant}.toml"
    out.write_text(new)
    return out


def track_errors(log: Path) -> dict[str, Any]:
    """rms per axis over the track phase: estimate - reference, truth - reference, estimate - truth."""
    fl = read_log(log, topics=["/control/error", "/reference", "/vehicle/ground_truth", "/flight/phase"])
    phases = fl.messages("/flight/phase")
    t_track = next((m["t_s"] for m in phases if m["phase"] == "track"), np.inf)
    t_end = next((m["t_s"] for m in phases if m["t_s"] > t_track), np.inf)
    err = fl.messages("/control/error")
    t = times(err)
    e = vec(err, "position_m", 3)[(t >= t_track) & (t < t_end)]
    tr = truth_review(fl, t_track, t_end)
    nan3 = [float("nan")] * 3
    return {
        "est": M.axis_stats(e)["rms"],
        "truth": tr["position_error"]["rms"] if tr else nan3,
        "est_truth": tr["estimate_error"]["rms"] if tr else nan3,
        "drift": tr["estimate_drift"]["rms"] if tr else nan3,
        "truth_coverage": tr["coverage"] if tr else 0.0,
    }


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def fly_sim_airframe(
    airframe: str, plan: Path, log: Path, seed: int, env: dict[str, str], extra: list[str]
) -> Any:
    """sim_bridge with ``airframe`` (and the sim_bridge options ``extra``) as a child process, no
    disturbance, flown by ``offboard fly --truth``."""
    api, truth = _free_port(), _free_port()
    argv = [*sim_command(api, 1.0, "none", seed, truth), "--airframe", airframe, *extra]
    child = SimChild(argv)
    try:
        child.wait_ready(120.0)
        fly = [sys.executable, "-m", "offboard", "fly", str(plan), "--connect", f"udpin://127.0.0.1:{api}"]
        fly += ["--truth", f"udpin://127.0.0.1:{truth}", "--log", str(log), "--json"]
        return subprocess.run(fly, capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    finally:
        child.stop()


def fly_once(
    root: Path | None,
    instance: int,
    plan: Path,
    log: Path,
    seed: int = 0,
    airframe: str | None = None,
    sim_args: tuple[str, ...] = (),
) -> dict[str, Any]:
    """One flight: on a fresh PX4 SITL instance (``offboard fly --truth``), or with ``root`` None on the
    built-in sim_bridge (``offboard demo``, no disturbance, which records its ground truth too; with
    ``airframe``: sim_bridge with that airframe, see fly_sim_airframe)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    boot_s = 0.0
    t0 = time.monotonic()
    if root is None and airframe is not None:
        r = fly_sim_airframe(airframe, plan, log, seed, env, list(sim_args))
    elif root is None:
        argv = [sys.executable, "-m", "offboard", "demo", str(plan), "--disturbance", "none"]
        argv += ["--seed", str(seed), "--log", str(log), "--json"]
        r = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    else:
        with Px4Sitl(root, instance) as px4:
            argv = [sys.executable, "-m", "offboard", "fly", str(plan), "--connect", px4.offboard_url]
            argv += ["--truth", px4.truth_url, "--log", str(log), "--json"]
            r = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
            boot_s = px4.boot_s
    wall_s = time.monotonic() - t0
    lines = r.stdout.strip().splitlines()
    if not lines:
        raise SystemExit(f"offboard printed nothing (exit {r.returncode}): {r.stderr.strip()}")
    summary = json.loads(lines[-1])
    out = {"summary": summary, "wall_s": wall_s, "boot_s": boot_s}
    if summary.get("log"):
        out.update(track_errors(Path(summary["log"])))
    return out


def _f(x: Any) -> str:
    return "   -  " if x is None or not np.isfinite(x) else f"{x:6.3f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--px4", default=os.environ.get("OFFBOARD_PX4_SITL") or str(DEFAULT_ARCHIVE))
    ap.add_argument(
        "--vehicle", choices=("px4", "sim"), default="px4", help="PX4 SITL (SIH), or the built-in sim_bridge"
    )
    ap.add_argument(
        "--airframe", default=None, help="with --vehicle sim: sim_bridge's airframe (e.g. sihsim_quadx)"
    )
    ap.add_argument(
        "--sim-args",
        default="",
        help="with --airframe: more sim_bridge options, one string (e.g. '--position-noise 0.002')",
    )
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--variants", default="ppc,wppc,pid")
    ap.add_argument("--plan", type=Path, default=ROOT / "flights" / "figure8.toml")
    ap.add_argument("--profile", default=None, help="fly with this vehicle profile (e.g. px4_sih)")
    ap.add_argument("--instance", type=int, default=None, help="PX4 instance (default: the first free)")
    ap.add_argument("--logs", type=Path, default=None, help="keep the logs here (default: a temp dir)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    ap.add_argument(
        "--review-only", action="store_true", help="do not fly: tabulate the logs already in --logs"
    )
    args = ap.parse_args()
    try:
        return run(args)
    except OffboardError as exc:
        print(f"px4_figure8: error: {exc}", file=sys.stderr)
        return 2


def from_log(log: Path) -> dict[str, Any]:
    """A run's row from its log alone (--review-only)."""
    meta = read_log(log, topics=[]).metadata.get("summary", {})
    summary: dict[str, Any] = {}
    for k, v in meta.items():
        try:
            summary[k] = json.loads(v)
        except ValueError:
            summary[k] = v
    return {"summary": summary, "wall_s": float("nan"), "boot_s": float("nan"), **track_errors(log)}


def run(args: argparse.Namespace) -> int:
    if args.review_only and args.logs is None:
        raise SystemExit("--review-only needs --logs DIR")
    sim = args.vehicle == "sim"
    root = None if sim else Path(args.px4) if args.review_only else find_sitl(args.px4)
    instance = free_instance() if args.instance is None and not (args.review_only or sim) else args.instance
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    logs = args.logs or Path(tempfile.mkdtemp(prefix="px4_figure8-"))
    logs.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    for variant in variants:
        plan = plan_with_variant(args.plan, variant, logs, args.profile)
        for run in range(1, args.runs + 1):
            log = logs / f"{args.plan.stem}_{variant}_{run}.mcap"
            res = (
                from_log(log)
                if args.review_only
                else fly_once(
                    root,
                    instance,
                    plan,
                    log,
                    seed=run,
                    airframe=args.airframe if sim else None,
                    sim_args=tuple(shlex.split(args.sim_args)),
                )
            )
            rows.append({"variant": variant, "run": run, **res})
            if not args.json:
                s = res["summary"]
                print(
                    f"  {variant} run {run}: {s['outcome']} ({s['reason']}), {res['wall_s']:.0f} s",
                    file=sys.stderr,
                )
    if args.json:
        print(json.dumps({"plan": str(args.plan), "px4": str(root), "rows": rows}, default=float))
        return 0
    where = (
        f"sim_bridge ({args.airframe or 'its default airframe'})"
        if sim
        else f"PX4 SITL (SIH) {root}, instance {instance}"
    )
    print(f"plan {args.plan} on {where}, logs in {logs}")
    print("rms position error over the track phase [m]; viol = control steps outside the envelope")
    head = "variant  run  outcome    est x  est y  est z  truth x truth y truth z  est-truth x  y  z     viol"
    head += "   drift x  y  z"
    print(head)
    print("-" * len(head))
    for r in rows:
        s = r["summary"]
        est, tru, et = r.get("est", [None] * 3), r.get("truth", [None] * 3), r.get("est_truth", [None] * 3)
        dr = r.get("drift", [None] * 3)
        print(
            f"{r['variant']:<7}  {r['run']:>3}  {s['outcome']:<9}  {' '.join(_f(x) for x in est)} "
            f"{' '.join(_f(x) for x in tru)}  {' '.join(_f(x) for x in et)}  {s['envelope_violations']:>5}"
            f"  {' '.join(_f(x) for x in dr)}"
        )
    means: dict[str, dict[str, Any]] = {}
    for variant in variants:
        mine = [r for r in rows if r["variant"] == variant and "est" in r]
        if mine:
            est = np.mean([r["est"] for r in mine], axis=0)
            tru = np.mean([r["truth"] for r in mine], axis=0)
            means[variant] = {"est": est, "truth": tru}
            et = np.mean([r["est_truth"] for r in mine], axis=0)
            dr = np.mean([r["drift"] for r in mine], axis=0)
            viol = np.mean([r["summary"]["envelope_violations"] for r in mine])
            print(
                f"{variant:<7} mean  {'':<9}  {' '.join(_f(x) for x in est)} {' '.join(_f(x) for x in tru)}  "
                f"{' '.join(_f(x) for x in et)}  {viol:5.0f}  {' '.join(_f(x) for x in dr)}"
            )
    print_ratios(means)
    return 0


def print_ratios(means: dict[str, dict[str, Any]]) -> None:
    """Each variant's mean error (``means[variant]["est" | "truth"]``, per axis) against px4's, per axis and
    of the 3-D rms (the square root of the sum of the per-axis mean squares), against the estimate and
    against the truth: the ratios the README states."""
    if "px4" not in means or len(means) < 2:
        return
    print("ratio to px4 (means)   est x  est y  est z  est 3-D   truth x truth y truth z  truth 3-D")
    ref = means["px4"]
    for variant, m in means.items():
        if variant == "px4":
            continue
        cells = []
        for k in ("est", "truth"):
            per_axis = m[k] / ref[k]
            norm = float(np.sqrt(np.sum(m[k] ** 2)) / np.sqrt(np.sum(ref[k] ** 2)))
            cells.append(f"{' '.join(_f(x) for x in per_axis)}  {_f(norm)}")
        print(f"{variant:<7}/ px4              {cells[0]}     {cells[1]}")


if __name__ == "__main__":
    raise SystemExit(main())
