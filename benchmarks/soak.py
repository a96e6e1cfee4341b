"""Soak: one long simulated flight with link faults on, the client's memory and the log's completeness.

A 30-minute figure-8 (flights/figure8.toml, its lap repeated; the plan is built here) flown by the real
runner (MAVLink link over loopback UDP, ppc controller, flight machine, MCAP recorder with every raw frame)
against sim_bridge as a child process at a raised ``--speed``, with seeded faults (docs/faults.md): loss,
jitter and short outages in both directions (shorter than the plan's stale-telemetry limit, here 1 s, so
the flight goes on through them).

Measured in this process (the client), side by side in the one run:
- memory: RSS (/proc/self/statm) and the Python heap (tracemalloc, started when tracking starts: the
  bytes allocated since then and still alive) after a minute of simulated tracking and at the last sample
  before the landing; the growth ratio end/start;
- the log: the messages the recorder was given (counted per topic by a Recorder subclass that only counts
  and passes on) against the messages the finished MCAP holds (its summary statistics), and the
  recorder's own drop counter;
- the outcome and the flight's numbers.
Targets: memory growth < 10 %, nothing dropped.

    python benchmarks/soak.py [--minutes 30] [--speed 5] [--fault loss=0.02 ...] [--no-tracemalloc] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import socket
import sys
import tempfile
import threading
import time
import tracemalloc
from pathlib import Path
from typing import Any, ClassVar

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MAVLINK20", "1")

from offboard import recording  # noqa: E402
from offboard.config import load_plan  # noqa: E402
from offboard.flight.runner import FlightRunner  # noqa: E402
from offboard.flight.session import SimChild, sim_command  # noqa: E402
from offboard.transport.mavlink import MavlinkLink  # noqa: E402

DEFAULT_FAULTS = [
    "loss=0.02",
    "jitter=10",
    # short outages (0.3 s < stale_telemetry_s = 1 s, its upper bound), one every 5 simulated minutes
    *(f"outage={t}:0.3" for t in range(120, 1800, 300)),
]
PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE


class CountingRecorder(recording.Recorder):  # type: ignore[misc,name-defined]
    """The real MCAP recorder; it also counts what it was given, per topic."""

    given: ClassVar[dict[str, int]] = {}

    def _count(self, topic: str, n: int = 1) -> None:
        self.given[topic] = self.given.get(topic, 0) + n

    def write(self, topic: str, log_time_ns: int, msg: dict[str, Any]) -> None:
        self._count(topic)
        super().write(topic, log_time_ns, msg)

    def event(self, log_time_ns: int, level: str, text: str, *, t_s: float | None = None) -> None:
        self._count("/events")
        super().event(log_time_ns, level, text, t_s=t_s)

    def mavlink(self, direction: str, *args: Any, **kwargs: Any) -> None:
        self._count("/mavlink/in" if direction == "in" else "/mavlink/out")
        super().mavlink(direction, *args, **kwargs)

    def pose(self, *args: Any, **kwargs: Any) -> None:
        self._count("/pose")
        self._count("/tf")
        super().pose(*args, **kwargs)


def mcap_counts(path: Path) -> dict[str, int]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None
        topics = {cid: ch.topic for cid, ch in summary.channels.items()}
        out: dict[str, int] = {}
        for cid, n in summary.statistics.channel_message_counts.items():
            out[topics[cid]] = out.get(topics[cid], 0) + n
        return out


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="simulated minutes of tracking (default 30)")
    ap.add_argument("--speed", type=float, default=5.0, help="simulation speed (default 5)")
    ap.add_argument("--fault", action="append", default=None, help="sim-bridge --fault (default: see top)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-tracemalloc", action="store_true", help="RSS only (tracemalloc slows the loop)")
    ap.add_argument(
        "--top", type=int, default=0, help="print the N source lines whose traced memory grew most"
    )
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    faults = DEFAULT_FAULTS if args.fault is None else args.fault

    base = load_plan(ROOT / "flights" / "figure8.toml")
    period = float(base.trajectory.values["period_s"])
    laps = max(1, round(args.minutes * 60.0 / period))
    values = {**base.trajectory.values, "laps": laps}
    # a shared, loaded machine: the stale-telemetry limit and the command timeout a little wider than the
    # plan's (vehicle seconds), still longer than the outages
    failsafe = dataclasses.replace(base.failsafe, stale_telemetry_s=1.0, command_timeout_s=1.0)
    plan = dataclasses.replace(
        base, trajectory=dataclasses.replace(base.trajectory, values=values), failsafe=failsafe
    )
    recording.Recorder = CountingRecorder  # the runner imports it from here when it opens the log

    tmp = Path(tempfile.mkdtemp(prefix="soak-"))
    log_path = tmp / "soak.mcap"
    link = MavlinkLink("udpin://127.0.0.1:0")
    link.bind()
    child = SimChild(
        sim_command(link.local_port, args.speed, "none", args.seed)
        + [a for f in faults for a in ("--fault", f)]
    )
    child.wait_ready(120.0)
    runner = FlightRunner(plan, link, log_path=log_path, speed=args.speed, connection=link.url)
    samples: list[tuple[float, str, int, int]] = []  # (wall, phase, rss, traced)
    snaps: list[tracemalloc.Snapshot] = []  # --top: the first and the latest while tracking
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(2.0):
            m = runner._machine
            phase = str(m.state.phase) if m is not None else "connect"
            if phase == "track" and not args.no_tracemalloc and not tracemalloc.is_tracing():
                # from here on (tracing slows every allocation: not while connecting and taking off);
                # what it traces at the end minus at the start is what the flight kept
                tracemalloc.start()
            traced = tracemalloc.get_traced_memory()[0] if tracemalloc.is_tracing() else 0
            samples.append((time.monotonic(), phase, rss_bytes(), traced))
            if args.top and phase == "track" and tracemalloc.is_tracing():
                snap = tracemalloc.take_snapshot()
                if len(snaps) < 2:
                    snaps.append(snap)
                else:
                    snaps[1] = snap

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    t0 = time.monotonic()
    try:
        result = runner.run()
    finally:
        stop.set()
        child.stop()
        link.close()
    wall_s = time.monotonic() - t0
    track = [s for s in samples if s[1] == "track"]
    if len(track) < 4:
        print(
            f"soak: too short to measure: {result.outcome} ({result.reason}); log {log_path}", file=sys.stderr
        )
        print("sim-bridge said:\n  " + "\n  ".join(child._lines[-15:]), file=sys.stderr)
        return 1
    # "start": after a minute of simulated tracking (caches, the controller's arrays, the log's first
    # chunks are in place); "end": the last sample while tracking
    warm = track[0][0] + 60.0 / args.speed
    start = next((s for s in track if s[0] >= warm), track[1])
    end = track[-1]
    given = dict(CountingRecorder.given)
    held = mcap_counts(log_path)
    rows = []
    for topic in sorted(given):
        rows.append((topic, given[topic], held.get(topic, 0)))
    dropped = sum(max(0, g - h) for _, g, h in rows)
    out = {
        "plan": f"figure8 x {laps} laps ({laps * period / 60.0:.1f} simulated min of tracking)",
        "speed": args.speed,
        "faults": faults,
        "wall_s": round(wall_s, 1),
        "outcome": result.outcome,
        "reason": result.reason,
        "duration_s": round(result.duration_s, 1),
        "samples": result.samples,
        "envelope_violations": result.envelope_violations,
        "rss_start_mib": round(start[2] / 2**20, 1),
        "rss_end_mib": round(end[2] / 2**20, 1),
        "rss_growth": round(end[2] / start[2], 4),
        "heap_start_mib": round(start[3] / 2**20, 2) if start[3] else None,
        "heap_end_mib": round(end[3] / 2**20, 2) if end[3] else None,
        "heap_growth": round(end[3] / start[3], 4) if start[3] else None,
        "sampled_s": round(end[0] - start[0], 1),
        "log_given": sum(given.values()),
        "log_held": sum(h for _, _, h in rows),
        "log_dropped": dropped,
        "recorder_dropped": int(runner.recorder.dropped) if runner.recorder is not None else None,
        "log_mib": round(log_path.stat().st_size / 2**20, 1),
        "per_topic": {t: [g, h] for t, g, h in rows},
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f"soak: {out['plan']} at speed x{args.speed:g}, {wall_s:.0f} s wall; faults {' '.join(faults)}")
        print(f"outcome: {result.outcome} ({result.reason}); {result.samples} control steps, "
              f"{result.envelope_violations} envelope violations")  # fmt: skip
        print(f"{'':22}{'start':>12}{'end':>12}{'end/start':>12}")
        print(f"{'RSS MiB':22}{out['rss_start_mib']:>12}{out['rss_end_mib']:>12}{out['rss_growth']:>12}")
        if out["heap_growth"] is not None:
            print(f"{'tracemalloc MiB':22}{out['heap_start_mib']:>12}{out['heap_end_mib']:>12}"
                  f"{out['heap_growth']:>12}")  # fmt: skip
        print(f"(samples {out['sampled_s']} s of wall time apart, while tracking)")
        print(f"{'log topic':22}{'given':>12}{'in MCAP':>12}{'missing':>12}")
        for t, g, h in rows:
            print(f"{t:22}{g:>12}{h:>12}{g - h:>12}")
        print(f"log: {out['log_mib']} MiB, {out['log_dropped']} missing; recorder drop counter: "
              f"{out['recorder_dropped']}")  # fmt: skip
    if args.top and len(snaps) == 2:
        print(f"traced growth by source line (top {args.top}):")
        for st in snaps[1].compare_to(snaps[0], "lineno")[: args.top]:
            print(f"  {st.size_diff / 1024:+9.1f} KiB {st.count_diff:+8d} blocks  {st.traceback[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
