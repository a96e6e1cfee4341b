"""``offboard campaign SPEC``: build the run list, skip the runs already in --out, fly the rest on the
chosen backend with a progress bar on stderr, append each row as it lands, then write the CSV, the box
plots, the worst runs' logs and print the per-variant table (or the JSON object). docs/campaigns.md.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from types import FrameType, TracebackType
from typing import IO, TYPE_CHECKING, Any

from offboard.campaign.results import ResultsDir, run_key
from offboard.campaign.sampling import fault_tokens, sample_conditions
from offboard.campaign.spec import CampaignSpec, load_spec
from offboard.campaign.summary import render_table, to_json_obj, variant_stats, worst_runs
from offboard.errors import OffboardError

if TYPE_CHECKING:
    from offboard.campaign.execute import Outcome

LOGS = ("worst", "all", "none")
MANY_RUNS = 10_000  # a campaign this big says it is preparing its runs before it samples them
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


class CtrlC:
    """SIGINT during a campaign, counted instead of raised (docs/campaigns.md, "Interrupting"): the first
    stops new runs (the running ones finish and their rows are kept), the summary is skipped and the
    command exits 130; a second raises KeyboardInterrupt at once (the workers are terminated).

    Counting, not raising, is what makes a Ctrl-C at any instant end the same way: a KeyboardInterrupt
    raised where Python cannot pass it on (a ``__del__``, a weakref callback, interpreter exit) is printed
    as "Exception ignored" and lost, and the campaign then exits 0 as if never interrupted. A SIGINT that
    was ignored when the command started (``cmd &`` in a script) stays ignored. Main thread only (the
    only one signals reach); elsewhere it counts nothing."""

    def __init__(self) -> None:
        self.count = 0
        self._old: Any = None
        self._installed = False

    def __enter__(self) -> CtrlC:
        if threading.current_thread() is threading.main_thread():
            old = signal.getsignal(signal.SIGINT)
            if old is not signal.SIG_IGN:
                self._old = signal.signal(signal.SIGINT, self._on_sigint)
                self._installed = True
        return self

    def _on_sigint(self, signum: int, frame: FrameType | None) -> None:
        self.count += 1
        if self.count >= 2:
            raise KeyboardInterrupt

    def __exit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._old)
            self._installed = False

    def __call__(self) -> int:
        """How many Ctrl-Cs arrived (the backends' ``interrupts``)."""
        return self.count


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


def _px4_instances(px4: str | None, dask: str | None, n_workers: int) -> tuple[str, list[int]]:
    """--vehicle px4: the PX4 build and one free instance number per worker."""
    from offboard.px4sitl import find_sitl, instance_in_use

    src = px4 or os.environ.get("OFFBOARD_PX4_SITL")
    if not src:
        raise OffboardError("--vehicle px4: give --px4 DIR_OR_ARCHIVE or set OFFBOARD_PX4_SITL")
    root = str(find_sitl(src))
    if dask is not None:
        raise OffboardError("--vehicle px4 with --dask: not supported (PX4 runs use the local pool)")
    instances = [i for i in range(9) if not instance_in_use(i)][:n_workers]
    if len(instances) < n_workers:
        raise OffboardError(f"--workers {n_workers}: only {len(instances)} free PX4 instance numbers (0..8)")
    return root, instances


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
    """The whole command; its exit code (130 when Ctrl-C arrived at any point after the spec was read,
    even during the summary: the rows that finished are kept, the next invocation resumes)."""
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
    px4_root, instances = _px4_instances(px4, dask, n_workers) if veh == "px4" else (None, [])
    out_dir = Path(out) if out else DEFAULT_OUT / f"{spec.name}_{veh}"
    results = ResultsDir(out_dir)
    n_tasks = n_runs * len(spec.plans) * len(spec.variants)
    if n_tasks >= MANY_RUNS:  # sampling takes a while: not in silence
        print(f"offboard campaign: preparing {n_tasks} runs (sampling their conditions)", file=err)
        err.flush()
    tasks = make_tasks(spec, n_runs, veh, out=out_dir, logs=logs, px4=px4_root)
    _check_first(spec, tasks, veh)
    with CtrlC() as ctrl_c:
        done = results.open(
            {"spec": str(spec.path), "spec_digest": spec.digest, "vehicle": veh, "name": spec.name}
        )
        todo = [t for t in tasks if run_key(t) not in done]
        _say_resuming(len(tasks), len(todo), len(done), out_dir, err)
        stream: Iterator[Outcome] = iter(())
        if dask is not None and todo:
            stream = execute.run_dask(todo, dask, n_workers, interrupts=ctrl_c)
        elif todo:
            stream = execute.run_local(todo, n_workers, instances, interrupts=ctrl_c)
        errors = _fly(stream, results, ProgressBar(len(todo), err, spec.name))
        if not ctrl_c.count:
            summary = _Summary(spec, tasks, results, veh, logs, ctrl_c)
            summary.write(n_runs, errors, json_out, err)
            sys.stdout.flush()  # a Ctrl-C while the output is still being taken counts too
        if ctrl_c.count:
            wanted = {run_key(t) for t in tasks}
            kept = sum(run_key(r) in wanted for r in results.rows())
            print(
                f"offboard campaign: interrupted: {kept} of {len(tasks)} runs kept in {out_dir} "
                "(the same command resumes)",
                file=err,
            )
            return 130
    return 1 if errors else 0


def _say_resuming(n_tasks: int, n_todo: int, n_done: int, out_dir: Path, err: IO[str]) -> None:
    if n_done and n_todo:
        print(
            f"offboard campaign: resuming: {n_tasks - n_todo} of {n_tasks} runs already in {out_dir}",
            file=err,
        )
    elif n_done and not n_todo:
        print(f"offboard campaign: all {n_tasks} runs already in {out_dir}; nothing to fly", file=err)
        err.flush()


def _fly(stream: Iterator[Outcome], results: ResultsDir, bar: ProgressBar) -> list[str]:
    """Append each finished run's row as it lands (a failed run: its reason); the failures."""
    errors: list[str] = []
    try:
        for task, row, why in stream:
            if row is not None:
                results.append(row)
            else:
                errors.append(f"{task['plan_name']}/{task['variant']}/run {task['run']}: {why}")
            bar.update(failed=row is None)
    finally:
        bar.end()
    return errors


class _Summary:
    """After the runs: the worst runs' logs, the CSV, the box plots, the table (or JSON) on stdout. Each
    step first looks whether Ctrl-C arrived; if so the rest is left to the next invocation."""

    def __init__(
        self,
        spec: CampaignSpec,
        tasks: Sequence[Mapping[str, Any]],
        results: ResultsDir,
        veh: str,
        logs: str,
        ctrl_c: CtrlC,
    ) -> None:
        self.spec, self.tasks, self.results, self.veh, self.logs = spec, tasks, results, veh, logs
        self.ctrl_c = ctrl_c

    def write(self, n_runs: int, errors: Sequence[str], json_out: bool, err: IO[str]) -> None:
        spec, results = self.spec, self.results
        wanted = {run_key(t) for t in self.tasks}
        rows = [r for r in results.rows() if run_key(r) in wanted]
        if self.logs == "worst":
            rows = _worst_logs(spec, rows, self.tasks, results, self.veh, self.ctrl_c)
        if self.ctrl_c.count:
            return
        csv_path = results.write_csv(rows)
        from offboard.campaign.plots import write_box_plots

        plots = write_box_plots(rows, spec.variants, results.out / "plots", spec.name)
        if self.ctrl_c.count:
            return
        for e in errors[:5]:
            print(f"offboard campaign: run failed: {e}", file=err)
        if len(errors) > 5:
            print(f"offboard campaign: ... and {len(errors) - 5} more failed runs", file=err)
        stats = variant_stats(rows, spec.variants)
        if json_out:
            print(json.dumps(to_json_obj(n_runs, stats)))
            return
        print(
            f"campaign {spec.name}: {n_runs} runs x {len(spec.plans)} plan(s) on {self.veh}, "
            f"{len(rows)} flights in {results.out}"
        )
        print(render_table(stats))
        print(f"rows: {csv_path}")
        for p in plots:
            print(f"plot: {p}")
        if self.logs == "worst":
            for r in worst_runs(rows, spec.variants):
                print(f"worst {r['variant']}: run {r['run']} ({r['plan_name']}): {r.get('log') or '-'}")


def _worst_logs(
    spec: CampaignSpec,
    rows: list[dict[str, Any]],
    tasks: Sequence[Mapping[str, Any]],
    results: ResultsDir,
    veh: str,
    ctrl_c: CtrlC,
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
        elif ctrl_c.count:  # interrupted: the next invocation flies what is left
            pass
        elif veh == "sim" and k in worst and not (r.get("log") and Path(r["log"]).exists()):
            t = dict(by_key[k])
            t["log"] = str(results.out / "logs" / f"{t['plan_name']}_{t['variant']}_{t['run']:04d}.mcap")
            r = run_task(t)
            results.append(r)
        out.append(r)
    return out
