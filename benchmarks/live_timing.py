"""What the live view costs the control loop, and where the log writer should run (issue 14).

usage: python benchmarks/live_timing.py [--part flights|writers|both] [--pairs N] [--speed S] [--plan PLAN]
                                        [--messages N] [--out DIR]

1. flights: the same `offboard demo` flight (sim_bridge as a child over loopback UDP, session.demo_session,
   the code `offboard demo` runs) flown in alternating order without and with ``--live``; with it, a
   Foxglove WebSocket client in a separate process (as the Foxglove app would be) subscribes to every
   topic. From each flight's log: the wall-clock period of the control steps (the log time of
   ``/loop/timing``) against the nominal one, its jitter and the late steps (> 1.5 periods), and the step's
   receive-to-send time (``compute_s``). Prints both sides and their ratio (live / off).
2. writers: N flight-like messages written next to a CPU-bound Python thread (the stand-in for a busy
   control thread), three ways, in one run:
   (a) today's Recorder (mcap's Python writer on a thread of this process);
   (b) foxglove-sdk writing the MCAP (``foxglove.open_mcap``, the same JSON bytes and JSON Schemas) from
       the same kind of writer thread;
   (c) a Recorder in a separate process (multiprocessing), fed by a thread that pickles batches into a pipe.
   Prints msgs/s (until every message is written) and the CPU-bound thread's rate during it against its rate
   alone (its slowdown), plus the caller's cost per message.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import io
import multiprocessing as mp
import os
import pickle
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offboard.config import load_plan
from offboard.flight.session import demo_session, live_view
from offboard.recording import TOPICS, Recorder
from offboard.recording.encoding import encode_json
from offboard.recording.reader import read_log

ROOT = Path(__file__).resolve().parents[1]


# --- 1. flights with and without --live ------------------------------------------------------------------


def _watch(url: str, stop: Any, out: Any) -> None:
    """The Foxglove app's part, in its own process: subscribe to every topic and count what arrives."""
    from websockets.exceptions import ConnectionClosed

    from tests.helpers.foxglove_ws import LiveClient

    n = 0
    try:
        with LiveClient(url) as client:
            client.wait_advertised(list(TOPICS))
            client.subscribe(list(TOPICS))
            while not stop.is_set():
                with contextlib.suppress(TimeoutError):
                    if client._recv_one(0.2) is not None:
                        n += 1
    except ConnectionClosed:
        pass
    finally:
        out.put(n)


def fly_once(plan_path: Path, log: Path, speed: float, live: bool) -> dict[str, Any]:
    plan = load_plan(plan_path)
    ctx = mp.get_context("spawn")
    stop, counts = ctx.Event(), ctx.Queue()
    watcher = None
    received = 0
    with live_view("127.0.0.1:0" if live else None, False, "demo") as server:
        if server is not None:
            watcher = ctx.Process(target=_watch, args=(server.url, stop, counts), daemon=True)
            watcher.start()
            time.sleep(1.0)  # the client subscribes before the flight starts
        with contextlib.redirect_stdout(io.StringIO()):
            code = demo_session(
                plan,
                speed=speed,
                disturbance="none",
                seed=1,
                log=str(log),
                no_log=False,
                json_out=True,
                live=server,
            )
        published = server.published if server is not None else 0
        if watcher is not None:  # (before the server stops)
            stop.set()
            received = counts.get(timeout=10)
            watcher.join(timeout=5)
    fl = read_log(log)
    timing = fl.messages("/loop/timing")
    wall_s = np.diff(fl.topics["/loop/timing"].log_time_ns.astype(float)) * 1e-9
    period_s = 1.0 / (plan.controller.rate_hz * speed)
    compute = np.array([m["compute_s"] for m in timing], dtype=float)
    return {
        "code": code,
        "steps": len(timing),
        "period_s": period_s,
        "wall_dt": wall_s,
        "compute": compute,
        "missed": int(fl.metadata.get("summary", {}).get("missed_steps", -1)),
        "published": published,
        "received": received,
        "messages": fl.message_count,
    }


P99 = "|wall dt - period| p99, ms"
LATE = "late steps (wall dt > 1.5 periods), %"


def stats(rs: list[dict[str, Any]]) -> dict[str, float]:
    """Pooled over flights: the wall-clock step period against the nominal one, and the step time."""
    dt = np.concatenate([r["wall_dt"] for r in rs])
    period = rs[0]["period_s"]
    comp = np.concatenate([r["compute"] for r in rs])
    dev = np.abs(dt - period)
    return {
        "|wall dt - period| p50, ms": float(np.percentile(dev, 50)) * 1e3,
        "|wall dt - period| p90, ms": float(np.percentile(dev, 90)) * 1e3,
        P99: float(np.percentile(dev, 99)) * 1e3,
        "period jitter (std of wall dt), ms": float(np.std(dt)) * 1e3,
        LATE: 100.0 * float(np.mean(dt > 1.5 * period)),
        "missed steps (runner, vehicle clock)": float(sum(r["missed"] for r in rs)),
        "step receive-to-send p50, us": float(np.percentile(comp, 50)) * 1e6,
        "step receive-to-send p99, us": float(np.percentile(comp, 99)) * 1e6,
    }


def flights(args: argparse.Namespace, out: Path) -> None:
    runs: dict[str, list[dict[str, Any]]] = {"off": [], "live": []}
    for k in range(2 * args.pairs):
        mode = "live" if k % 2 else "off"
        r = fly_once(args.plan, out / f"flight_{k}_{mode}.mcap", args.speed, mode == "live")
        runs[mode].append(r)
        one = stats([r])
        print(
            f"  flight {k + 1} ({mode}): exit {r['code']}, {r['steps']} steps, "
            f"|dt - period| p99 {one[P99]:.2f} ms, late {one[LATE]:.1f} %, {r['messages']} messages logged"
            + (
                f", {r['published']} published live, {r['received']} received by the client"
                if r["published"]
                else ""
            ),
            flush=True,
        )

    off, live = stats(runs["off"]), stats(runs["live"])
    print(
        f"\nflights: {args.plan.name} at --speed {args.speed:g}, {args.pairs} pairs alternating off/live "
        f"(nominal wall period {runs['off'][0]['period_s'] * 1e3:.1f} ms)"
    )
    print(f"{'':44s} {'off':>10s} {'live':>10s} {'live/off':>9s}")
    for key in off:
        a, b = off[key], live[key]
        ratio = f"{b / a:9.2f}" if a > 0 else "      -  "
        print(f"{key:44s} {a:10.3f} {b:10.3f} {ratio}")


# --- 2. writers next to a CPU-bound thread ---------------------------------------------------------------


def step_messages(k: int) -> list[tuple[str, dict[str, Any]]]:
    """About one control step's own messages (docs/architecture.md Contract 4 topics)."""
    t = k * 0.02
    p = [0.1 * np.sin(t), 0.1 * np.cos(t), -2.0]
    return [
        (
            "/vehicle/local_position",
            {"t_s": t, "time_boot_ms": k * 20, "position_ned_m": p, "velocity_ned_mps": p},
        ),
        ("/vehicle/attitude", {"t_s": t, "q_ned_frd": [1.0, 0.0, 0.0, 0.0]}),
        ("/reference", {"t_s": t, "position_ned_m": p, "velocity_ned_mps": p, "acceleration_ned_mps2": p}),
        ("/control/error", {"t_s": t, "position_m": p, "velocity_mps": p}),
        ("/control/envelope", {"t_s": t, "lower": p + p, "upper": p + p, "margin": 0.5, "inside": True}),
        ("/control/usde", {"t_s": t, "delta_hat_mps2": p}),
        (
            "/control/critic",
            {
                "t_s": t,
                "weights": [0.1] * 12,
                "lambda_min_N": 1e-3,
                "u_d_mps2": p,
                "u_star_mps2": p,
                "saturated": False,
                "clip_count": 0,
            },
        ),
        ("/setpoint", {"t_s": t, "type_mask": 3135, "frame": 1, "acceleration_ned_mps2": p}),
        ("/loop/timing", {"t_s": t, "dt_s": 0.02, "compute_s": 1e-4, "missed": False}),
    ]


class Spinner:
    """A CPU-bound pure-Python thread: the number of work units it gets done per second."""

    def __init__(self) -> None:
        self.count = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            sum(range(200))
            self.count += 1

    def __enter__(self) -> Spinner:
        self.t0 = time.perf_counter()
        self._t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._t.join()
        self.rate = self.count / (time.perf_counter() - self.t0)


class FoxgloveMcap:
    """(b): foxglove-sdk's MCAP writer behind the Recorder's kind of queue and writer thread, with the
    Recorder's file handling: our own file object (never overwritten), 256 KiB zstd chunks, the chunk
    closed (flush) and the file fsynced every 0.5 s."""

    def __init__(self, path: Path) -> None:
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        self.ctx = foxglove.Context()
        self.file = open(path, "xb")  # noqa: SIM115  (closed by finish)
        options = MCAPWriteOptions(compression=MCAPCompression.Zstd, chunk_size=256 * 1024)
        self.writer = foxglove.open_mcap(self.file, context=self.ctx, writer_options=options)
        self.channels = {
            s.topic: foxglove.Channel(
                s.topic,
                schema=foxglove.Schema(name=s.schema_name, encoding="jsonschema", data=s.schema_bytes()),
                message_encoding="json",
                context=self.ctx,
            ).base
            for s in TOPICS.values()
        }
        self.queue: collections.deque[tuple[str, int, dict[str, Any]]] = collections.deque()
        self.written = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def write(self, topic: str, log_time_ns: int, msg: dict[str, Any]) -> None:
        self.queue.append((topic, log_time_ns, msg))

    def _run(self) -> None:
        q = self.queue
        last_flush = time.monotonic()
        while not self._stop.is_set() or q:
            if time.monotonic() - last_flush >= 0.5:
                self.writer.flush()
                os.fsync(self.file.fileno())
                last_flush = time.monotonic()
            if not q:
                time.sleep(0.002)
                continue
            end = time.perf_counter() + 1e-4  # the Recorder's slices: 100 us of work, then a 50 us sleep
            while q and time.perf_counter() < end:
                topic, ns, msg = q.popleft()
                self.channels[topic].log(encode_json(msg), ns)
                self.written += 1
            time.sleep(5e-5)

    def finish(self) -> None:
        self._stop.set()
        self._t.join()
        self.writer.close()
        self.file.close()


def _child_recorder(conn: Any, path: str) -> None:
    """(c): the writer process: a Recorder fed from the pipe; says how many it wrote once all are in."""
    rec = Recorder(path, {"run": {"plan": "bench"}}, None, queue_size=10_000_000)
    total = None
    while True:
        data = conn.recv_bytes()
        if data == b"END":
            total = pickle.loads(conn.recv_bytes())
            break
        for topic, ns, msg in pickle.loads(data):
            rec.write(topic, ns, msg)
    while rec.written < total:
        time.sleep(0.001)
    conn.send(rec.written)
    rec.finish({})
    conn.send("finished")


class ChildRecorder:
    def __init__(self, path: Path) -> None:
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_child_recorder, args=(child, str(path)), daemon=True)
        self.proc.start()
        self.queue: collections.deque[tuple[str, int, dict[str, Any]]] = collections.deque()
        self.sent = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def write(self, topic: str, log_time_ns: int, msg: dict[str, Any]) -> None:
        self.queue.append((topic, log_time_ns, msg))

    def _run(self) -> None:
        q = self.queue
        while not self._stop.is_set() or q:
            if not q:
                time.sleep(0.002)
                continue
            batch = [q.popleft() for _ in range(min(len(q), 500))]
            self.conn.send_bytes(pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL))
            self.sent += len(batch)
            time.sleep(5e-5)

    def wait_written(self, n: int) -> None:
        self._stop.set()
        self._t.join()
        self.conn.send_bytes(b"END")
        self.conn.send_bytes(pickle.dumps(n))
        self.written = self.conn.recv()

    def finish(self) -> None:
        self.conn.recv()
        self.proc.join(timeout=30)


def writers(args: argparse.Namespace, out: Path) -> None:
    steps = args.messages // len(step_messages(0))
    msgs = [m for k in range(steps) for m in step_messages(k)]
    for _, m in msgs:  # as the runner hands them over: arrays already lists
        for key, v in list(m.items()):
            if isinstance(v, np.ndarray):
                m[key] = v.tolist()
    n = len(msgs)
    t_ns = 1_700_000_000_000_000_000
    names = (
        "(a) Recorder, mcap Python writer, thread",
        "(b) foxglove-sdk open_mcap, thread",
        "(c) Recorder in a separate process",
    )
    print(
        f"\nwriters: {n} messages ({steps} steps of {len(step_messages(0))}) next to a CPU-bound Python "
        f"thread, GIL switch interval {sys.getswitchinterval() * 1e3:.2f} ms, {args.rounds} rounds (order "
        f"rotated; the CPU-bound thread's rate alone measured for {args.alone_s:g} s just before each)"
    )
    rows: dict[str, list[tuple[float, float, float, int]]] = {name: [] for name in names}
    for r in range(args.rounds):
        for name in names[r % 3 :] + names[: r % 3]:
            path = out / f"writer_{name[1]}_{r}.mcap"
            w: Any
            if name.startswith("(a)"):
                w = Recorder(path, {"run": {"plan": "bench"}}, None, queue_size=n + 10)
            elif name.startswith("(b)"):
                w = FoxgloveMcap(path)
            else:
                w = ChildRecorder(path)
            with Spinner() as alone:  # (meanwhile the child process of (c) starts up)
                time.sleep(args.alone_s)
            with Spinner() as spin:
                t0 = time.perf_counter()
                c0 = time.thread_time()
                for i, (topic, msg) in enumerate(msgs):
                    w.write(topic, t_ns + i * 1_000_000, msg)
                caller_us = (time.thread_time() - c0) / n * 1e6
                if isinstance(w, ChildRecorder):
                    w.wait_written(n)
                else:
                    while w.written < n:
                        time.sleep(0.001)
                elapsed = time.perf_counter() - t0
            w.finish({}) if isinstance(w, Recorder) else w.finish()
            rows[name].append((n / elapsed, alone.rate / spin.rate, caller_us, _count(path)))
    print(
        f"  {'':42s} {'msgs/s median (range)':>24s} {'CPU thread slowdown':>22s} {'caller us/msg':>13s} "
        f"{'read back':>9s}"
    )
    for name, rs in rows.items():
        rate, slow, caller, got = (np.array([x[i] for x in rs]) for i in range(4))
        print(
            f"  {name:42s} {np.median(rate):8,.0f} ({rate.min():,.0f}-{rate.max():,.0f}) "
            f"{np.median(slow):7.2f}x ({slow.min():.2f}-{slow.max():.2f}) {np.median(caller):13.2f} "
            f"{int(got.min()):9d}"
        )


def _count(path: Path) -> int:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return 0 if summary is None or summary.statistics is None else int(summary.statistics.message_count)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", choices=("flights", "writers", "both"), default="both")
    ap.add_argument("--pairs", type=int, default=3, help="flight pairs (off, live), alternating")
    ap.add_argument("--speed", type=float, default=2.0, help="sim_bridge speed factor for the flights")
    ap.add_argument("--plan", type=Path, default=ROOT / "flights" / "hover.toml")
    ap.add_argument("--messages", type=int, default=60_000, help="messages per writer")
    ap.add_argument("--alone-s", type=float, default=1.0, help="seconds the CPU-bound thread runs alone")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of the three writers (order rotated)")
    ap.add_argument("--out", type=Path, default=None, help="where the logs go (default: a temporary dir)")
    ap.add_argument(
        "--switch-interval",
        type=float,
        default=None,
        help="sys.setswitchinterval for the writers part, s (CPython's default 0.005; the runner flies at "
        "0.0002)",
    )
    args = ap.parse_args()
    if args.switch_interval:
        sys.setswitchinterval(args.switch_interval)
    tmp = tempfile.TemporaryDirectory()
    out = args.out or Path(tmp.name)
    out.mkdir(parents=True, exist_ok=True)
    print(f"GIL switch interval {sys.getswitchinterval() * 1e3:.2f} ms (the runner sets its own in flight)")
    if args.part in ("writers", "both"):
        writers(args, out)
    if args.part in ("flights", "both"):
        flights(args, out)


if __name__ == "__main__":
    main()
