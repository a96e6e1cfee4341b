"""Where the runner's loop latency goes: relay -> our socket -> decoded -> setpoint at the relay.

The setup of benchmarks/loop_latency.py (sim_bridge, the timestamping relay in its own process, the whole
FlightRunner flying the hover plan with its MCAP log), plus two stamps on our side for every position: the
kernel's receive time at our socket (SIOCGSTAMPNS right after pymavlink's recv) and the time it was
decoded. So each position's latency splits into
- relay -> socket: loopback delivery;
- socket -> decoded: our reader thread's wake-up, recv and parse (what the machine's scheduler decides);
- decoded -> setpoint: machine, references, ppc step, encode, send (what our code costs).
Also prints the positions' inter-arrival times at the relay (the vehicle's stream jitter). Linux only.

    python benchmarks/latency_split.py [--rate 250] [--seconds 6] [--runs 2] [--no-log] [--no-realtime]
"""

from __future__ import annotations

import argparse
import fcntl
import struct
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.loop_latency import RelayProcess, fly_measured
from offboard.flight.runner import SWITCH_INTERVAL_S
from offboard.flight.session import CONTROL_PRIORITY, SimChild, sim_command
from offboard.transport.mavlink import MavlinkLink

SIOCGSTAMPNS = 0x8907  # linux/sockios.h: the receive time of the last datagram read from the socket


def _stamping(socket_ns: dict[int, int], decoded_ns: dict[int, int]) -> Any:
    """MavlinkLink._recv_msg that also notes each LOCAL_POSITION_NED's socket and decode times."""
    recv = MavlinkLink._recv_msg

    def recv_msg(conn: Any) -> Any:
        msg = recv(conn)
        if msg is not None and msg.get_msgId() == 32:
            now = time.time_ns()
            try:
                sec, nsec = struct.unpack("qq", fcntl.ioctl(conn.port.fileno(), SIOCGSTAMPNS, bytes(16)))
                socket_ns.setdefault(msg.time_boot_ms, sec * 1_000_000_000 + nsec)
            except OSError:
                pass
            decoded_ns.setdefault(msg.time_boot_ms, now)
        return msg

    return staticmethod(recv_msg)


def fly_once(
    relay: RelayProcess, rate_hz: float, seconds: float, log: bool, realtime: bool
) -> dict[str, Any]:
    socket_ns: dict[int, int] = {}
    decoded_ns: dict[int, int] = {}
    link = MavlinkLink("udpin://127.0.0.1:0", control_priority=CONTROL_PRIORITY if realtime else 0)
    link._recv_msg = _stamping(socket_ns, decoded_ns).__func__  # type: ignore[method-assign]
    with tempfile.TemporaryDirectory(prefix="latency_split_") as tmp:
        positions, setpoints = fly_measured(
            relay, link, rate_hz, seconds, Path(tmp) / "split.mcap" if log else None
        )
    first_sp: dict[int, int] = {}
    for t, boot, *_ in setpoints:
        first_sp.setdefault(boot, t)
    rows = [
        (socket_ns[b] - t, decoded_ns[b] - socket_ns[b], first_sp[b] - decoded_ns[b], first_sp[b] - t)
        for t, b, *_ in positions
        if b in socket_ns and b in decoded_ns and b in first_sp
    ]
    arrivals = np.diff(np.array(sorted(t for t, *_ in positions), dtype=float)) / 1e6
    split_us = np.array(rows, dtype=float) / 1e3
    return {"split_us": split_us, "arrival_ms": arrivals, "scheduling": link.scheduling}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=250.0, help="telemetry rate, Hz")
    ap.add_argument("--seconds", type=float, default=6.0, help="measurement time per run")
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--no-log", action="store_true", help="fly without the MCAP log")
    ap.add_argument("--no-realtime", action="store_true", help="control thread at normal priority")
    args = ap.parse_args()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    relay = RelayProcess()
    child = SimChild(sim_command(relay.sim_port, speed=1.0, disturbance="none", seed=0))
    try:
        child.wait_ready(60.0)
        for k in range(args.runs):
            r = fly_once(relay, args.rate, args.seconds, not args.no_log, not args.no_realtime)
            a = r["split_us"]
            q = np.percentile(r["arrival_ms"], [1, 10, 50, 90, 99])
            print(
                f"run {k}: {len(a)} positions, control thread {r['scheduling']}, "
                f"{'with' if not args.no_log else 'no'} log; inter-arrival ms p1 {q[0]:.2f} p10 {q[1]:.2f} "
                f"p50 {q[2]:.2f} p90 {q[3]:.2f} p99 {q[4]:.2f}"
            )
            parts = ("relay -> socket", "socket -> decoded", "decoded -> setpoint", "total")
            for i, name in enumerate(parts):
                p = np.percentile(a[:, i], [50, 90, 99])
                print(
                    f"  {name:20} p50 {p[0]:7.1f} p90 {p[1]:7.1f} p99 {p[2]:7.1f} max {a[:, i].max():7.1f} us"
                )
            share = np.percentile(a[:, 2], 99) / np.percentile(a[:, 3], 99)
            print(f"  our code's share of the p99 (decoded -> setpoint p99 / total p99): {share:.2f}")
    finally:
        child.stop()
        relay.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
