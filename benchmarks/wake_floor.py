"""The machine's floor under the loop latency: how late a Python thread wakes for a UDP datagram.

A sender process sends a datagram every 1/RATE s on loopback; a thread in this process blocks in recvmsg
and notes the kernel's receive stamp (SO_TIMESTAMPNS) and the time it got control back. "kernel -> thread"
is the wake-up (scheduler, a halted vCPU, the GIL when nothing else wants it): no MAVLink, no controller.
Measured at normal priority and at SCHED_FIFO 10 (what `offboard fly` asks for), alternating, in one run;
with `--sim` a sim_bridge child runs meanwhile, as in benchmarks/loop_latency.py. Linux only.

    python benchmarks/wake_floor.py [--rate 250] [--seconds 6] [--rounds 2] [--sim]
"""

from __future__ import annotations

import argparse
import os
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)


def send_periodic(port: int, n: int, rate_hz: float) -> None:
    """The sender's side (run in its own process): n datagrams at rate_hz, each carrying its send time."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t = time.monotonic()
    for _ in range(n):
        t += 1.0 / rate_hz
        while (d := t - time.monotonic()) > 0:
            time.sleep(d)
        s.sendto(struct.pack("q", time.time_ns()), ("127.0.0.1", port))


def measure(n: int, rate_hz: float, fifo: bool) -> np.ndarray:
    """(send -> kernel, kernel -> thread) in us for n datagrams."""
    r = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    r.bind(("127.0.0.1", 0))
    r.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    r.settimeout(5.0)
    port = r.getsockname()[1]
    rows: list[tuple[float, float]] = []

    def receive() -> None:
        if fifo:
            os.sched_setscheduler(threading.get_native_id(), os.SCHED_FIFO, os.sched_param(10))
        for _ in range(n):
            data, anc, _flags, _addr = r.recvmsg(64, socket.CMSG_SPACE(16))
            now = time.time_ns()
            sec, nsec = struct.unpack("qq", anc[0][2][:16])
            k = sec * 1_000_000_000 + nsec
            rows.append(((k - struct.unpack("q", data)[0]) / 1e3, (now - k) / 1e3))

    th = threading.Thread(target=receive)
    th.start()
    code = f"import sys; sys.path.insert(0, {str(ROOT)!r}); from benchmarks.wake_floor import send_periodic; "
    code += f"send_periodic({port}, {n}, {rate_hz})"
    sender = subprocess.Popen([sys.executable, "-c", code])
    th.join()
    sender.wait()
    r.close()
    return np.array(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=250.0, help="datagrams per second")
    ap.add_argument("--seconds", type=float, default=6.0, help="per measurement")
    ap.add_argument("--rounds", type=int, default=2, help="normal/FIFO pairs, alternating")
    ap.add_argument("--sim", action="store_true", help="run a sim_bridge child meanwhile")
    args = ap.parse_args()
    if not hasattr(os, "sched_setscheduler"):
        print("wake_floor: needs Linux's scheduling API", file=sys.stderr)
        return 2
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except PermissionError:
        print("wake_floor: SCHED_FIFO not permitted (root, CAP_SYS_NICE or an rtprio limit)", file=sys.stderr)
        return 2
    sim = None
    if args.sim:
        sys.path.insert(0, str(ROOT))
        from offboard.flight.session import SimChild, sim_command

        sim = SimChild(sim_command(9, speed=1.0, disturbance="none", seed=0))  # sends to the discard port
        sim.wait_ready(60.0)
    n = int(args.rate * args.seconds)
    p99: dict[str, list[float]] = {"normal": [], "fifo": []}
    try:
        for k in range(args.rounds):
            for arm in ("normal", "fifo") if k % 2 == 0 else ("fifo", "normal"):
                a = measure(n, args.rate, arm == "fifo")
                for i, name in enumerate(("send -> kernel", "kernel -> thread")):
                    v = a[:, i]
                    q = np.percentile(v, [50, 90, 99])
                    print(
                        f"{arm:6} {name:17} p50 {q[0]:7.1f} p90 {q[1]:7.1f} p99 {q[2]:7.1f} "
                        f"max {v.max():7.1f} us"
                    )
                p99[arm].append(float(np.percentile(a[:, 1], 99)))
    finally:
        if sim is not None:
            sim.stop()
    ratio = np.median(p99["normal"]) / np.median(p99["fifo"])
    print(f"wake-up p99, normal / SCHED_FIFO: {ratio:.2f} (medians over {args.rounds} rounds)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
