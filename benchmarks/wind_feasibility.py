"""Does ``offboard check`` tell keepable envelopes from the others? N paired sim_bridge runs per variant
(ppc, wppc, pid, px4) over wind 0-5 m/s from any direction, gusts (sigma 0-1 m/s), the paper's d_v(t) at a
scale 0-1.2, mass +-20 % and estimate noise, through the campaign machinery (in-process sim_bridge at full
speed, the paired design: every variant flies the same conditions per run index).

    python benchmarks/wind_feasibility.py [--runs 1000] [--out DIR] [--workers 1] [--report-only] [--json]

The plan is the figure-8 (flights/figure8.toml) with envelopes half as wide (+-0.25 m, +-0.5 m/s), so that
the conditions fall on both sides of the feasibility boundary; plan and campaign spec are written into
``--out`` (default /tmp/offboard-wind-feasibility). The campaign resumes: run it again (or with
``--report-only``) to add runs or to print the table of what is there.

For each run the verdict of ``offboard check`` for its sampled conditions (flight/check.py
``conditions_verdict``, recomputed here from the row's conditions so a sharper check needs no new flights)
splits the runs into keepable, marginal (within 5 % of the bound) and not keepable. Printed: among the
keepable runs, the share in which each variant kept its envelope while tracking (``steps_outside == 0``;
target for ppc >= 99.5 %); among the not keepable ones, the share in which each variant, and any variant,
kept it anyway (target <= 10 %); the same for the marginal ones; ``time_outside_share`` per variant; and
the runs nearest the boundary, their margin against ppc's steps outside.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

VARIANTS = ("ppc", "wppc", "pid", "px4")
SIDES = ("keepable", "marginal", "not_keepable")  # the check's verdicts
NARROW = {"px": 0.25, "py": 0.25, "pz": 0.25, "vx": 0.5, "vy": 0.5, "vz": 0.5}  # final half-widths

SPEC = """# written by benchmarks/wind_feasibility.py
[campaign]
name = "wind_feasibility"
description = "figure-8 with narrow envelopes: wind 0-5 m/s, gusts, paper d_v 0-1.2, mass +-20 %, noise"
plans = ["figure8_narrow.toml"]
variants = ["ppc", "wppc", "pid", "px4"]
runs = 1000
seed = 2026
profiles = { sim = "sim_bridge" }

[disturbance]
paper_scale = { uniform = [0.0, 1.2] }
wind_speed_mps = { uniform = [0.0, 5.0] }
gust_sigma_mps = { uniform = [0.0, 1.0] }

[sensor]
position_noise_m = { uniform = [0.005, 0.02] }
velocity_noise_mps = { uniform = [0.01, 0.04] }

[airframe]
mass_scale = { uniform = [0.8, 1.2] }
"""


def narrow_plan_text() -> str:
    """flights/figure8.toml with every envelope's thinf set to the NARROW half-widths (l = 1)."""
    text = (ROOT / "flights" / "figure8.toml").read_text()
    out, channel = [], ""
    for line in text.splitlines():
        if line.startswith("[envelope."):
            channel = line[len("[envelope.") : -1]
        elif line.startswith("["):
            channel = ""
        if channel and line.startswith("thinf"):
            line = f"thinf = {NARROW[channel]}"
        out.append(line)
    return "\n".join(out).replace('name = "figure8"', 'name = "figure8_narrow"') + "\n"


def write_inputs(out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    (out / "figure8_narrow.toml").write_text(narrow_plan_text())
    spec = out / "wind_feasibility.toml"
    spec.write_text(SPEC)
    return spec


def fly(spec: Path, out: Path, runs: int, workers: int) -> int:
    from offboard.campaign.session import campaign_session

    return campaign_session(
        str(spec),
        runs=runs,
        workers=workers,
        vehicle="sim",
        dask=None,
        out=str(out / "results"),
        logs="none",
        json_out=True,
        px4=None,
    )


# --- the analysis ----------------------------------------------------------------------------------------


def load_rows(out: Path) -> list[dict[str, Any]]:
    path = out / "results" / "runs.jsonl"
    rows: dict[tuple[str, int], dict[str, Any]] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip().startswith("{"):
                r = json.loads(line)
                if "run" in r and "variant" in r:
                    rows[(str(r["variant"]), int(r["run"]))] = r  # a re-flown run: the last row
    return list(rows.values())


class RunVerdict:
    """What the analysis needs of a run's verdict (cached in ``--out``/verdicts.json)."""

    def __init__(self, verdict: str, margin: float) -> None:
        self.verdict, self.margin = verdict, margin

    @property
    def keepable(self) -> bool:
        return self.verdict == "keepable"


def _check_version() -> str:
    """A digest of the code the verdict comes from: a changed check recomputes every run."""
    import hashlib

    h = hashlib.sha256()
    for rel in ("offboard/control/feasibility.py", "offboard/flight/check.py", "offboard/control/gain.py"):
        h.update((ROOT / rel).read_bytes())
    return h.hexdigest()[:16]


def verdicts(out: Path, rows: Sequence[Mapping[str, Any]]) -> dict[int, RunVerdict]:
    """The check's verdict per run index, from the run's conditions (the same for every variant)."""
    from offboard.campaign.flight import build_plan
    from offboard.flight.check import conditions_verdict

    cache_path, version = out / "verdicts.json", _check_version()
    cache: dict[str, Any] = {}
    if cache_path.exists():
        cache = json.loads(cache_path.read_text())
    runs = cache.get("runs", {}) if cache.get("version") == version else {}
    plan = build_plan(str((out / "figure8_narrow.toml").resolve()), "ppc", "sim_bridge")
    for r in rows:
        key = str(int(r["run"]))
        if key not in runs:
            c = {k[2:]: v for k, v in r.items() if k.startswith("c.")}
            v = conditions_verdict(plan, c, "quad_x_2kg")
            runs[key] = [v.verdict, v.margin]
    cache_path.write_text(json.dumps({"version": version, "runs": runs}))
    return {int(k): RunVerdict(v[0], float(v[1])) for k, v in runs.items()}


def kept(r: Mapping[str, Any]) -> bool:
    return not r.get("aborted") and int(r.get("steps_outside", 1)) == 0


def share(xs: Sequence[bool]) -> float | None:
    return sum(xs) / len(xs) if xs else None


def analyse(rows: Sequence[Mapping[str, Any]], verdict_of: Mapping[int, Any]) -> dict[str, Any]:
    by_run: dict[int, dict[str, Mapping[str, Any]]] = {}
    for r in rows:
        by_run.setdefault(int(r["run"]), {})[str(r["variant"])] = r
    complete = {k: v for k, v in by_run.items() if all(x in v for x in VARIANTS)}
    res: dict[str, Any] = {"paired_runs": len(complete)}
    for side in SIDES:
        runs = [k for k in complete if verdict_of[k].verdict == side]
        side_res: dict[str, Any] = {"runs": len(runs)}
        for v in VARIANTS:
            mine = [complete[k][v] for k in runs]
            tos = sorted(float(r.get("time_outside_share", math.nan)) for r in mine)
            side_res[v] = {
                "kept": share([kept(r) for r in mine]),
                "time_outside_share_mean": sum(tos) / len(tos) if tos else None,
                "aborted": sum(1 for r in mine if r.get("aborted")),
            }
        side_res["any_kept"] = share([any(kept(complete[k][v]) for v in VARIANTS) for k in runs])
        res[side] = side_res
    res["boundary"] = [  # the runs nearest the verdict's boundary: margin against what ppc did
        {
            "run": k,
            "margin": round(verdict_of[k].margin, 3),
            "ppc_steps_outside": complete[k]["ppc"].get("steps_outside"),
        }
        for k in sorted(complete, key=lambda k: abs(verdict_of[k].margin))[:12]
    ]
    res["ppc_missed_keepable"] = [
        {"run": k, "steps_outside": complete[k]["ppc"].get("steps_outside"), "margin": verdict_of[k].margin}
        for k in sorted(complete)
        if verdict_of[k].keepable and not kept(complete[k]["ppc"])
    ]
    return res


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def render(res: Mapping[str, Any]) -> str:
    lines = [f"paired runs (all four variants flown): {res['paired_runs']}"]
    head = f"{'':<14}{'runs':>6}" + "".join(f"{v:>16}" for v in VARIANTS) + f"{'any variant':>14}"
    lines += [head, "-" * len(head)]
    for side in SIDES:
        s = res[side]
        kept_cells = "".join(f"{_pct(s[v]['kept']):>16}" for v in VARIANTS)
        lines.append(f"{side.replace('_', ' '):<14}{s['runs']:>6}{kept_cells}{_pct(s['any_kept']):>14}")
        tos = "".join(f"{_pct(s[v]['time_outside_share_mean']):>16}" for v in VARIANTS)
        lines.append(f"{'  time outside':<14}{'':>6}{tos}")
    lines.append(
        "kept: share of runs with no step outside the envelope while tracking (steps_outside = 0); "
        "time outside: mean time_outside_share. Targets: ppc kept >= 99.5 % of keepable runs; "
        "any variant kept <= 10 % of not keepable runs."
    )
    lines.append(
        "nearest the boundary (margin: ppc steps outside): "
        + ", ".join(
            f"{b['margin']:+.3f}: {b['ppc_steps_outside']}"
            for b in sorted(res["boundary"], key=lambda b: b["margin"])
        )
    )
    if res["ppc_missed_keepable"]:
        lines.append(
            "ppc breached on keepable runs: "
            + ", ".join(
                f"run {m['run']} ({m['steps_outside']} steps, margin {m['margin']:.2f})"
                for m in res["ppc_missed_keepable"][:20]
            )
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--out", default="/tmp/offboard-wind-feasibility")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--report-only", action="store_true", help="print the table of the runs flown so far")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    out = Path(args.out)
    spec = write_inputs(out)
    if not args.report_only:
        t0 = time.perf_counter()
        fly(spec, out, args.runs, args.workers)
        print(f"flown in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    rows = load_rows(out)
    res = analyse(rows, verdicts(out, rows))
    flights = [float(r["wall_s"]) for r in rows if isinstance(r.get("wall_s"), int | float)]
    if flights:
        res["wall_s_per_flight_mean"] = sum(flights) / len(flights)
    print(json.dumps(res) if args.json else render(res))
    if flights and not args.json:
        print(f"wall time per flight (in-process, one process): {res['wall_s_per_flight_mean']:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
