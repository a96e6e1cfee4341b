"""Telemetry-in to setpoint-out latency of the offboard loop, ours next to MAVSDK's, in one run.

Setup (all on loopback, real UDP): sim_bridge (child process) <-> a timestamping UDP relay (its own
process) <-> the client (this process). The relay is the "vehicle side" clock: it stamps each
LOCAL_POSITION_NED just before it forwards it to the client, and each SET_POSITION_TARGET_LOCAL_NED with
the kernel's receive time of its datagram (SO_TIMESTAMPNS; both stamps CLOCK_REALTIME). So neither the
relay's own scheduling (a second process, its own GIL) nor its wake-up on the setpoint is part of any
loop's latency; it is the same neutral clock for both loops. Latency = setpoint received - position sent
for the first setpoint that answers that position. Matching:
- ours: the setpoint's time_boot_ms echoes the position's (what the runner sends), exact;
- MAVSDK: the loop sends the position back as the acceleration (a = p), so the relay matches the float32
  values exactly; MAVSDK's own 20 Hz re-sends of an old setpoint never match a newer position.

Loops:
- offboard link: MavlinkLink.set_position_handler -> send_accel_ned, on the link's reader thread (the
  runner's path: it steps its loop in that handler);
- offboard link + ppc: the same with the real controller step (the hover plan's ppc) in between;
- offboard runner: the product's whole loop, FlightRunner flying the hover plan at that rate (ppc, machine,
  references, MCAP log with every raw frame), measured while it tracks; each rate is one short flight. Its
  link is built as `offboard fly` builds it: the control thread at SCHED_FIFO 10 where permitted;
- runner, normal prio: the same as `offboard fly --no-realtime`;
- MAVSDK: mavsdk 4.x (cmavsdk): Telemetry.subscribe_position_velocity_ned callback ->
  Offboard.set_acceleration_ned;
- MAVSDK + ppc: the same with the same controller step in the callback (its output computed, the echo
  sent, for the matching above): the loop we compare against, written with MAVSDK;
- MAVSDK + ppc, FIFO: the same with every thread MAVSDK starts at SCHED_FIFO 10, as our control thread.
Ratios pair like with like: link with MAVSDK, link + ppc and the normal-priority runner with MAVSDK + ppc,
the runner with MAVSDK + ppc at the same real-time priority. Each row says what scheduling it got.
The process runs every loop with the runner's interpreter settings (switch interval 0.2 ms, the start-up
heap frozen out of the garbage collector). Rates 50, 100, 250 Hz via SET_MESSAGE_INTERVAL (MAVSDK:
set_rate_position_velocity_ned). "Missed" = positions with a new time_boot_ms that got no answer within
50 ms (setpoints are recorded 50 ms past the window's last position, so its edge is never a miss).

    python benchmarks/loop_latency.py [--seconds 8] [--rates 50,100,250] [--no-runner] [--json]
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import socket
import statistics
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MAVLINK20", "1")

import contextlib

import numpy as np
from pymavlink.dialects.v20 import common as mav2

from offboard.flight.runner import SWITCH_INTERVAL_S
from offboard.flight.session import CONTROL_PRIORITY, SimChild, sim_command
from offboard.transport.mavlink import MavlinkLink

ANSWER_WINDOW_NS = 50_000_000


SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux; SCM_TIMESTAMPNS has the same value
_ANC_SIZE = socket.CMSG_SPACE(16)  # struct timespec


def _kernel_stamp_ns(anc: list[tuple[int, int, bytes]]) -> int:
    """The kernel's receive time (CLOCK_REALTIME) of a datagram; now, when the kernel gave none."""
    for level, kind, payload in anc:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(payload) >= 16:
            sec, nsec = struct.unpack("qq", payload[:16])
            return sec * 1_000_000_000 + nsec
    return time.time_ns()


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


class Relay:
    """Forwards datagrams sim <-> client and stamps positions out and setpoints in."""

    def __init__(self) -> None:
        self.sim_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sim_sock.bind(("127.0.0.1", 0))
        self.cli_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.cli_sock.bind(("127.0.0.1", 0))
        # The kernel stamps each datagram from the client as it arrives: the setpoint's time never
        # includes the relay's own wake-up and scheduling.
        self.cli_sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        self.sim_addr: tuple[str, int] | None = None
        self.client_port = 0
        self._parse_in = mav2.MAVLink(None)
        self._parse_in.robust_parsing = True
        self._parse_out = mav2.MAVLink(None)
        self._parse_out.robust_parsing = True
        self.positions: list[tuple[int, int, float, float, float]] = []  # (t_ns, boot_ms, x, y, z)
        self.setpoints: list[tuple[int, int, float, float, float]] = []
        self.recording = False  # positions
        self.recording_sp = False  # setpoints: until the answer window after the last position has passed
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._from_sim, daemon=True),
            threading.Thread(target=self._from_client, daemon=True),
        ]
        for t in self._threads:
            t.start()

    @property
    def sim_port(self) -> int:
        return int(self.sim_sock.getsockname()[1])

    def _from_sim(self) -> None:
        self.sim_sock.settimeout(0.2)
        while not self._stop.is_set():
            try:
                data, addr = self.sim_sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            self.sim_addr = addr
            if not self.client_port:
                continue
            msgs = self._parse_in.parse_buffer(data) or []
            t = time.time_ns()  # CLOCK_REALTIME, the clock of the kernel's receive stamps below
            self.cli_sock.sendto(data, ("127.0.0.1", self.client_port))
            if self.recording:
                for m in msgs:
                    if m.get_msgId() == 32:
                        self.positions.append((t, m.time_boot_ms, _f32(m.x), _f32(m.y), _f32(m.z)))

    def _from_client(self) -> None:
        self.cli_sock.settimeout(0.2)
        while not self._stop.is_set():
            try:
                data, anc, _flags, _addr = self.cli_sock.recvmsg(65535, _ANC_SIZE)
            except TimeoutError:
                continue
            except OSError:
                return
            t = _kernel_stamp_ns(anc)
            if self.sim_addr is not None:
                self.sim_sock.sendto(data, self.sim_addr)
            if self.recording_sp:
                for m in self._parse_out.parse_buffer(data) or []:
                    if m.get_msgId() == 84:
                        self.setpoints.append((t, m.time_boot_ms, m.afx, m.afy, m.afz))

    def start(self, client_port: int) -> None:
        self.client_port = client_port

    def measure(self, seconds: float) -> tuple[list[Any], list[Any]]:
        self.positions, self.setpoints = [], []
        self.recording_sp = True
        self.recording = True
        time.sleep(seconds)
        self.recording = False
        time.sleep(ANSWER_WINDOW_NS * 1e-9 + 0.05)  # the last positions' answers still count
        self.recording_sp = False
        time.sleep(0.05)
        return list(self.positions), list(self.setpoints)

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=1.0)
        self.sim_sock.close()
        self.cli_sock.close()


def _relay_main(conn: Any) -> None:
    relay = Relay()
    conn.send(relay.sim_port)
    while True:
        cmd, arg = conn.recv()
        if cmd == "start":
            relay.start(int(arg))
            conn.send(True)
        elif cmd == "measure":
            conn.send(relay.measure(float(arg)))
        else:
            relay.close()
            conn.send(True)
            return


class RelayProcess:
    """The relay in its own process, so its stamping never competes with the client for a GIL."""

    def __init__(self) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_relay_main, args=(child,), daemon=True)
        self._proc.start()
        self.sim_port = int(self._conn.recv())

    def start(self, client_port: int) -> None:
        self._conn.send(("start", client_port))
        self._conn.recv()

    def measure(self, seconds: float) -> tuple[list[Any], list[Any]]:
        self._conn.send(("measure", seconds))
        pos, sps = self._conn.recv()
        return pos, sps

    def close(self) -> None:
        try:
            self._conn.send(("close", None))
            self._conn.recv()
        except (OSError, EOFError):
            pass
        self._proc.join(timeout=2.0)
        if self._proc.is_alive():
            self._proc.terminate()


def analyse(positions: list[Any], setpoints: list[Any], by: str, seconds: float) -> dict[str, Any]:
    firsts: dict[int, int] = {}
    seen_boot: set[int] = set()
    distinct = []
    for t, boot, x, y, z in positions:
        if boot in seen_boot:
            continue
        seen_boot.add(boot)
        distinct.append((t, boot, x, y, z))
    if by == "boot":
        index = {boot: i for i, (_, boot, *_r) in enumerate(distinct)}
        for ts, boot, *_ in setpoints:
            i = index.get(boot)
            if i is not None and i not in firsts:
                firsts[i] = ts
    else:
        index_v = {(x, y, z): i for i, (_, _b, x, y, z) in enumerate(distinct)}
        for ts, _b, ax, ay, az in setpoints:
            i = index_v.get((ax, ay, az))
            if i is not None and i not in firsts:
                firsts[i] = ts
    lat = []
    missed = 0
    for i, (t, *_r) in enumerate(distinct):
        ts = firsts.get(i)
        if ts is None or ts < t or ts - t > ANSWER_WINDOW_NS:
            missed += 1
        else:
            lat.append((ts - t) / 1e6)
    lat.sort()

    def pct(q: float) -> float:
        return lat[min(len(lat) - 1, int(q * len(lat)))] if lat else math.nan

    return {
        "positions": len(distinct),
        "answered": len(lat),
        "missed": missed,
        "loop_hz": len(lat) / seconds,
        "p50_ms": pct(0.50),
        "p99_ms": pct(0.99),
        "max_ms": lat[-1] if lat else math.nan,
        "mean_ms": statistics.fmean(lat) if lat else math.nan,
    }


def run_ours(relay: RelayProcess, rate_hz: float, seconds: float, with_controller: bool) -> dict[str, Any]:
    link = MavlinkLink("udpin://127.0.0.1:0")
    link.bind()
    relay.start(link.local_port)
    link.open(10.0)
    link.set_message_interval(32, rate_hz)
    ctrl = None
    if with_controller:
        from offboard.config import load_plan
        from offboard.flight.setup import make_controller
        from offboard.trajectory import Hover

        plan = load_plan(Path(__file__).resolve().parents[1] / "flights" / "hover.toml")
        ctrl = make_controller(plan)
        hover = Hover(np.zeros(3))
    first = [True]

    def on_position(tel: Any) -> None:  # on the link's reader thread, as the runner's control step
        p = tel.position_ned_m
        if ctrl is not None:
            t_s = tel.time_boot_ms * 1e-3
            ref = hover.sample(0.0)
            if first[0]:
                ctrl.reset(t_s, p, tel.velocity_ned_mps, ref)
                first[0] = False
            a = ctrl.step(t_s, p, tel.velocity_ned_mps, ref).accel_sp_ned_mps2
        else:
            a = p
        link.send_accel_ned(a, tel.time_boot_ms)

    link.set_position_handler(on_position)
    time.sleep(1.0)
    gc.freeze()  # as FlightRunner.run
    pos, sps = relay.measure(seconds)
    link.set_position_handler(None)
    link.close()
    result = analyse(pos, sps, "boot", seconds)
    return result


def fly_measured(
    relay: RelayProcess, link: MavlinkLink, rate_hz: float, seconds: float, log_path: Path | None
) -> tuple[list[Any], list[Any]]:
    """FlightRunner flies the hover plan at ``rate_hz`` over ``link`` (bound here, behind the relay); the
    relay's positions and setpoints over ``seconds`` while it tracks. Raises if the flight does not
    complete."""
    import dataclasses

    from offboard.config import load_plan
    from offboard.flight.machine import Phase
    from offboard.flight.runner import FlightResult, FlightRunner

    plan = load_plan(Path(__file__).resolve().parents[1] / "flights" / "hover.toml")
    plan = dataclasses.replace(
        plan,
        plan=dataclasses.replace(plan.plan, takeoff_duration_s=3.0, settle_s=0.5, duration_s=seconds + 2.0),
        controller=dataclasses.replace(plan.controller, rate_hz=rate_hz),
    )
    link.bind()
    relay.start(link.local_port)
    runner = FlightRunner(plan, link, log_path=log_path, speed=1.0)
    done: list[FlightResult] = []
    th = threading.Thread(target=lambda: done.append(runner.run()), name="runner", daemon=True)
    th.start()
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and th.is_alive():
        if runner.phase is Phase.TRACK:
            break
        time.sleep(0.02)
    else:
        raise RuntimeError(f"the runner never reached track: {done[0].reason if done else 'timeout'}")
    time.sleep(0.5)
    pos, sps = relay.measure(seconds)
    th.join(timeout=60.0)
    if not done or not done[0].flown:
        raise RuntimeError(f"the runner's flight did not complete: {done[0].reason if done else 'timeout'}")
    return pos, sps


def run_runner(
    relay: RelayProcess, rate_hz: float, seconds: float, log_dir: Path, realtime: bool = True
) -> dict[str, Any]:
    """The product's loop itself: FlightRunner flying the hover plan (ppc, MCAP log with raw frames), measured
    while it tracks (machine decision, reference, controller step, setpoint, recording: everything). Its link
    is built as ``offboard fly`` builds it: the control thread at SCHED_FIFO where permitted, unless
    ``realtime`` is False (``--no-realtime``)."""
    link = MavlinkLink("udpin://127.0.0.1:0", control_priority=CONTROL_PRIORITY if realtime else 0)
    log_path = log_dir / f"runner_{rate_hz:g}hz_{'rt' if realtime else 'normal'}.mcap"
    pos, sps = fly_measured(relay, link, rate_hz, seconds, log_path)
    result = analyse(pos, sps, "boot", seconds)
    result["scheduling"] = link.scheduling
    return result


@contextlib.contextmanager
def _fifo_for_new_threads(priority: int) -> Any:
    """Threads created inside run at SCHED_FIFO ``priority`` (Linux threads inherit their creator's policy);
    the calling thread returns to normal after. Yields what it got."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        yield [f"normal ({exc})"]
        return
    try:
        yield [f"SCHED_FIFO {priority}"]
    finally:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def _fifo_threads(exclude: set[int]) -> str:
    """How many of this process's threads (but ``exclude``) run at SCHED_FIFO now."""
    tids = [int(t) for t in os.listdir("/proc/self/task") if int(t) not in exclude]
    return f"{sum(1 for t in tids if _policy(t) == os.SCHED_FIFO)} of {len(tids)} threads at SCHED_FIFO"


def _policy(tid: int) -> int:
    try:
        return os.sched_getscheduler(tid)
    except OSError:  # gone
        return -1


def run_mavsdk(
    relay: RelayProcess, rate_hz: float, seconds: float, with_controller: bool = False, realtime: bool = False
) -> dict[str, Any]:
    """MAVSDK's loop; ``realtime``: every thread MAVSDK starts (its receiver and callback threads among them)
    at the same SCHED_FIFO priority as our control thread, for a like-with-like pairing."""
    before = {int(t) for t in os.listdir("/proc/self/task")}
    with _fifo_for_new_threads(CONTROL_PRIORITY) if realtime else contextlib.nullcontext(["normal"]) as sched:
        result = _run_mavsdk(relay, rate_hz, seconds, with_controller, lambda: _fifo_threads(before))
    result["scheduling"] = f"{sched[0]}: {result.pop('threads')}" if realtime else sched[0]
    return result


def _run_mavsdk(
    relay: RelayProcess, rate_hz: float, seconds: float, with_controller: bool, threads: Any
) -> dict[str, Any]:
    import mavsdk
    from mavsdk.plugins.offboard.offboard import AccelerationNed, Offboard
    from mavsdk.plugins.telemetry.telemetry import Telemetry

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    m = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    m.add_any_connection(f"udpin://127.0.0.1:{port}")
    relay.start(port)
    system = m.first_autopilot(10.0)
    if system is None:
        raise RuntimeError("MAVSDK found no autopilot")
    tel = Telemetry(system)
    off = Offboard(system)
    tel.set_rate_position_velocity_ned(rate_hz)

    ctrl = None
    if with_controller:  # the same controller step as "offboard link + ppc", on MAVSDK's callback thread
        from offboard.config import load_plan
        from offboard.flight.setup import make_controller
        from offboard.trajectory import Hover

        plan = load_plan(Path(__file__).resolve().parents[1] / "flights" / "hover.toml")
        ctrl = make_controller(plan)
        ref = Hover(np.zeros(3)).sample(0.0)
    first = [True]

    def on_pv(pv: Any, _ud: Any = None) -> None:
        p = pv.position
        if ctrl is not None:
            # MAVSDK's PositionVelocityNed carries no timestamp: controller time is our clock. The step's
            # output is computed (its whole cost is in the loop) but the echo a = p is sent, which is what
            # lets the relay match the setpoint to its position exactly.
            t_s = time.monotonic()
            pv_ned = np.array([p.north_m, p.east_m, p.down_m])
            v = pv.velocity
            v_ned = np.array([v.north_m_s, v.east_m_s, v.down_m_s])
            if first[0]:
                ctrl.reset(t_s, pv_ned, v_ned, ref)
                first[0] = False
            ctrl.step(t_s, pv_ned, v_ned, ref)
        off.set_acceleration_ned(AccelerationNed(p.north_m, p.east_m, p.down_m))

    handle = tel.subscribe_position_velocity_ned(on_pv)
    time.sleep(1.0)
    gc.freeze()  # as FlightRunner.run
    started = threads()  # MAVSDK's own threads, alive now
    pos, sps = relay.measure(seconds)
    with contextlib.suppress(Exception):
        tel.unsubscribe_position_velocity_ned(handle)
    for obj in (off, tel):
        with contextlib.suppress(Exception):
            obj.destroy()
    with contextlib.suppress(Exception):
        m.destroy()
    result = analyse(pos, sps, "value", seconds)
    result["threads"] = started
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="measurement time per loop and rate")
    ap.add_argument("--rates", default="50,100,250", help="telemetry rates to measure, Hz")
    ap.add_argument("--no-mavsdk", action="store_true")
    ap.add_argument("--no-runner", action="store_true", help="skip the rows that fly the whole runner")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    sys.setswitchinterval(SWITCH_INTERVAL_S)  # as FlightRunner.run, for every loop
    relay = RelayProcess()
    child = SimChild(sim_command(relay.sim_port, speed=1.0, disturbance="none", seed=0))
    rows: list[dict[str, Any]] = []
    tmp = tempfile.TemporaryDirectory(prefix="loop_latency_")
    log_dir = Path(tmp.name)
    try:
        child.wait_ready(60.0)
        for rate in rates:
            loops = [
                ("offboard link", lambda r=rate: run_ours(relay, r, args.seconds, False)),
                ("offboard link + ppc", lambda r=rate: run_ours(relay, r, args.seconds, True)),
            ]
            if not args.no_runner:
                loops.append(("offboard runner", lambda r=rate: run_runner(relay, r, args.seconds, log_dir)))
                loops.append(
                    ("runner, normal prio", lambda r=rate: run_runner(relay, r, args.seconds, log_dir, False))
                )
            if not args.no_mavsdk:
                loops.append(("mavsdk 4.x", lambda r=rate: run_mavsdk(relay, r, args.seconds)))
                loops.append(("mavsdk 4.x + ppc", lambda r=rate: run_mavsdk(relay, r, args.seconds, True)))
                if not args.no_runner:
                    loops.append(
                        ("mavsdk + ppc, FIFO", lambda r=rate: run_mavsdk(relay, r, args.seconds, True, True))
                    )
            for name, fn in loops:
                res = fn()
                res.update(loop=name, rate_hz=rate)
                rows.append(res)
                print(
                    f"{name:<20} {rate:5.0f} Hz  p50 {res['p50_ms']:6.3f} ms  p99 {res['p99_ms']:6.3f} ms  "
                    f"max {res['max_ms']:7.3f} ms  loop {res['loop_hz']:6.1f} Hz  missed {res['missed']}"
                    f"/{res['positions']}" + (f"  ({res['scheduling']})" if "scheduling" in res else ""),
                    file=sys.stderr,
                    flush=True,
                )
    finally:
        child.stop()
        relay.close()
        tmp.cleanup()
    print()
    print(f"{'loop':<20} {'rate':>6} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} {'loop Hz':>8} {'missed':>8}")
    for r in rows:
        print(
            f"{r['loop']:<20} {r['rate_hz']:6.0f} {r['p50_ms']:8.3f} {r['p99_ms']:8.3f} {r['max_ms']:8.3f} "
            f"{r['loop_hz']:8.1f} {r['missed']:>4}/{r['positions']:<4}"
        )
    print()
    # like with like: the bare loops, and the loops that run the controller step
    pairs = (
        ("offboard link", "mavsdk 4.x"),
        ("offboard link + ppc", "mavsdk 4.x + ppc"),
        ("runner, normal prio", "mavsdk 4.x + ppc"),
        ("offboard runner", "mavsdk + ppc, FIFO"),
    )
    for rate in rates:
        at = {r["loop"]: r for r in rows if r["rate_hz"] == rate}
        for name, other in pairs:
            ours, theirs = at.get(name), at.get(other)
            if ours and theirs and ours["p50_ms"] > 0:
                r50 = theirs["p50_ms"] / ours["p50_ms"]
                r99 = theirs["p99_ms"] / ours["p99_ms"]
                print(f"{rate:5.0f} Hz: {other} / {name:<20} latency ratio p50 {r50:.2f}, p99 {r99:.2f}")
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
