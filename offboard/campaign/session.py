"""``offboard campaign SPEC``: build the run list, skip the runs already in --out, fly the rest on the
chosen backend with a progress bar on stderr, append each row as it lands, then write the CSV, the box
plots, the worst runs' logs and print the per-variant table (or the JSON object). docs/campaigns.md.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from offboard.campaign.results import ResultsDir, run_key
from offboard.campaign.sampling import fault_tokens, sample_conditions
from offboard.campaign.spec import CampaignSpec, load_spec
from offboard.campaign.summary import render_table, to_json_obj, variant_stats, worst_runs
from offboard.errors import OffboardError

LOGS = ("worst", "all", "none")
DEFAULT_OUT = Path("flights") / "logs" / "campaigns"  # relative to the working directory, as flight logs


class ProgressBar:
    """Runs done, rate and time left on stderr: one line rewritten at most 4 times a second on a terminal;
    elsewhere a line every 10 % of the runs."""

    def __init__(self, total: int, stream: IO[str], label: str) -> None:
        self.total, self.stream, self.label = total, stream, label
        self.done = 0
        self.failed = 0
        self.t0 = time.monotonic()
        self._next = 0.0
        self._tty = stream.isatty() if hasattr(stream, "isatty") else False
        self._step = max(1, total // 10)

    def text(self) -> str:
        el = time.monotonic() - self.t0
        rate = self.done / el if el > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        width = 24
        fill = int(width * self.done / self.total) if self.total else width
        eta = "-" if not math.isfinite(left) else f"{int(left // 60)}m{int(left % 60):02d}s"
        fail = f", {self.failed} failed" if self.failed else ""
        return (
            f"{self.label} [{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} runs{fail}, "
            f"{rate:.2f} runs/s, ETA {eta}"
        )

    def update(self, failed: bool = False) -> None:
        self.done += 1
        self.failed += int(failed)
        now = time.monotonic()
        if self._tty:
            if now >= self._next or self.done == self.total:
                self._next = now + 0.25
                self.stream.write("\r" + self.text() + "  ")
                self.stream.flush()
        elif self.done % self._step == 0 or self.done == self.total:
            self.stream.write(self.text() + "\n")
            self.stream.flush()

    def end(self) -> None:
        if self._tty and self.done:
            self.stream.write("\n")
            self.stream.flush()


def make_tasks(
    spec: CampaignSpec,
    runs: int,
    vehicle: str,
    *,
    out: Path,
    logs: str,
    px4: str | None,
) -> list[dict[str, Any]]:
    """Every (plan, variant, run) of the campaign, run-major (the paired runs of one index fly together,
    so an interrupted campaign leaves complete pairs)."""
    profile = spec.profiles.get(vehicle)
    tasks = []
    for run in range(runs):
        cond = sample_conditions(spec, run)
        for plan in spec.plans:
            for variant in spec.variants:
                name = plan.stem
                log = out / "logs" / f"{name}_{variant}_{run:04d}.mcap"
                keep = logs == "all" or (vehicle == "px4" and logs == "worst")
                tasks.append(
                    {
                        "plan_name": name,
                        "plan": str(plan),
                        "variant": variant,
                        "run": run,
                        "vehicle": vehicle,
                        "profile": profile,
                        "conditions": cond,
                        "airframe": spec.airframe,
                        "faults": fault_tokens(spec.link_faults, cond),
                        "log": str(log) if keep else None,
                        "px4": px4,
                        "px4_speed": spec.px4_speed,
                    }
                )
    return tasks


def _check_first(spec: CampaignSpec, tasks: Sequence[Mapping[str, Any]], vehicle: str) -> None:
    """What would fail every run fails once, here: the plans with each variant and the profile, the
    link-fault hook, the conditions' airframe."""
    from offboard.campaign.flight import build_plan, link_fault_spec, sim_config
    from offboard.flight.setup import controller_config

    for t in tasks[: len(spec.plans) * len(spec.variants)]:
        controller_config(build_plan(t["plan"], t["variant"], t["profile"]))
    if vehicle == "sim" and tasks:
        from sim_bridge.simulation import Simulation

        Simulation(sim_config(tasks[0]["conditions"], spec.airframe))
        for t in tasks[:: len(spec.plans) * len(spec.variants)]:
            link_fault_spec(t["faults"], f"{spec.path}: ")
    elif spec.link_faults:
        raise OffboardError(
            f"{spec.path}: [link.faults]: not available with --vehicle px4 (remove the table)"
        )


def campaign_session(
    spec_path: str,
    *,
    runs: int | None,
    workers: int | None,
    vehicle: str | None,
    dask: str | None,
    out: str | None,
    logs: str,
    json_out: bool,
    px4: str | None,
    stderr: IO[str] | None = None,
) -> int:
    from offboard.campaign import execute

    err = stderr if stderr is not None else sys.stderr
    spec = load_spec(spec_path)
    n_runs = spec.runs if runs is None else runs
    if not 1 <= n_runs <= 1_000_000:
        raise OffboardError(f"--runs {n_runs}: must be in [1, 1000000]")
    n_workers = execute.default_workers() if workers is None else workers
    if not 1 <= n_workers <= 256:
        raise OffboardError(f"--workers {n_workers}: must be in [1, 256]")
    veh = vehicle or spec.vehicle
    if logs not in LOGS:
        raise OffboardError(f"--logs {logs}: must be one of {', '.join(LOGS)}")
    px4_root = None
    instances: list[int] = []
    if veh == "px4":
        from offboard.px4sitl import find_sitl, instance_in_use

        src = px4 or os.environ.get("OFFBOARD_PX4_SITL")
        if not src:
            raise OffboardError("--vehicle px4: give --px4 DIR_OR_ARCHIVE or set OFFBOARD_PX4_SITL")
        px4_root = str(find_sitl(src))
        if dask is not None:
            raise OffboardError("--vehicle px4 with --dask: not supported (PX4 runs use the local pool)")
        instances = [i for i in range(9) if not instance_in_use(i)][:n_workers]
        if len(instances) < n_workers:
            raise OffboardError(
                f"--workers {n_workers}: only {len(instances)} free PX4 instance numbers (0..8)"
            )
    out_dir = Path(out) if out else DEFAULT_OUT / f"{spec.name}_{veh}"
    results = ResultsDir(out_dir)
    tasks = make_tasks(spec, n_runs, veh, out=out_dir, logs=logs, px4=px4_root)
    _check_first(spec, tasks, veh)
    done = results.open(
        {"spec": str(spec.path), "spec_digest": spec.digest, "vehicle": veh, "name": spec.name}
    )
    todo = [t for t in tasks if run_key(t) not in done]
    if done and todo:
        print(
            f"offboard campaign: resuming: {len(tasks) - len(todo)} of {len(tasks)} runs "
            f"already in {out_dir}",
            file=err,
        )
    elif done and not todo:
        print(f"offboard campaign: all {len(tasks)} runs already in {out_dir}; nothing to fly", file=err)
    bar = ProgressBar(len(todo), err, spec.name)
    errors: list[str] = []
    if todo:
        if dask is not None:
            stream = execute.run_dask(todo, dask, n_workers)
        else:
            stream = execute.run_local(todo, n_workers, instances)
        try:
            for task, row, why in stream:
                if row is not None:
                    results.append(row)
                else:
                    errors.append(f"{task['plan_name']}/{task['variant']}/run {task['run']}: {why}")
                bar.update(failed=row is None)
        finally:
            bar.end()
    wanted = {run_key(t) for t in tasks}
    rows = [r for r in results.rows() if run_key(r) in wanted]
    if logs == "worst":
        rows = _worst_logs(spec, rows, tasks, results, veh)
    csv_path = results.write_csv(rows)
    from offboard.campaign.plots import write_box_plots

    plots = write_box_plots(rows, spec.variants, out_dir / "plots", spec.name)
    stats = variant_stats(rows, spec.variants)
    for e in errors[:5]:
        print(f"offboard campaign: run failed: {e}", file=err)
    if len(errors) > 5:
        print(f"offboard campaign: ... and {len(errors) - 5} more failed runs", file=err)
    if json_out:
        print(json.dumps(to_json_obj(n_runs, stats)))
    else:
        print(
            f"campaign {spec.name}: {n_runs} runs x {len(spec.plans)} plan(s) on {veh}, "
            f"{len(rows)} flights in {out_dir}"
        )
        print(render_table(stats))
        print(f"rows: {csv_path}")
        for p in plots:
            print(f"plot: {p}")
        if logs == "worst":
            for r in worst_runs(rows, spec.variants):
                print(f"worst {r['variant']}: run {r['run']} ({r['plan_name']}): {r.get('log') or '-'}")
    return 1 if errors else 0


def _worst_logs(
    spec: CampaignSpec,
    rows: list[dict[str, Any]],
    tasks: Sequence[Mapping[str, Any]],
    results: ResultsDir,
    veh: str,
) -> list[dict[str, Any]]:
    """--logs worst: on sim_bridge, fly each variant's worst run again with a log (a seeded in-process run
    is deterministic: the same flight); on PX4 every run is logged. Every other run's log is deleted
    (a resumed campaign's worst run may be another one)."""
    from offboard.campaign.execute import run_task

    worst = {run_key(r) for r in worst_runs(rows, spec.variants)}
    by_key = {run_key(t): t for t in tasks}
    out = []
    for r in rows:
        k = run_key(r)
        if k not in worst and r.get("log"):  # a PX4 run's log, or an earlier worst run's
            Path(r["log"]).unlink(missing_ok=True)
            r = {**r, "log": None}
            results.append(r)
        elif veh == "sim" and k in worst and not (r.get("log") and Path(r["log"]).exists()):
            t = dict(by_key[k])
            t["log"] = str(results.out / "logs" / f"{t['plan_name']}_{t['variant']}_{t['run']:04d}.mcap")
            r = run_task(t)
            results.append(r)
        out.append(r)
    return out
