"""Recorder throughput, and what logging every topic does to a 250 Hz control loop (same run, side by side).

usage: python benchmarks/log_write.py [--seconds S] [--rate HZ] [--messages N] [--out DIR]

1. Throughput: N messages of flight-like size written as fast as the caller can, then finish(); prints
   the caller's cost per call and end-to-end messages/s (queue + JSON + chunking + zstd + file).
2. Control loop: a loop paced at RATE Hz doing a controller-sized amount of numpy work per step (envelope
   terms, a 12-weight critic update with lambda_min of a 12x12 matrix, limits), run in alternating blocks
   without and with logging every Contract 4 topic (docs/architecture.md; 13 messages + pose/tf + 3 raw
   MAVLink frames per step).
   Prints step compute time and loop dt (p50/p99/max) for both and their ratios. Target: logging adds
   under 5 % to loop time.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offboard.recording import Recorder
from offboard.recording.reader import read_log

N_WEIGHTS = 12


class FakeController:
    """About the numpy work of one PPC + USDE + critic step (not the real controller: a stand-in load)."""

    def __init__(self) -> None:
        rng = np.random.default_rng(1)
        self.W = rng.normal(size=N_WEIGHTS) * 0.1
        self.N = np.eye(N_WEIGHTS) * 1e-3
        self.delta = np.zeros(3)
        self.v_f = np.zeros(3)

    def step(
        self, t: float, p: np.ndarray, v: np.ndarray, p_d: np.ndarray, v_d: np.ndarray
    ) -> dict[str, object]:
        e_p, e_v = p - p_d, v - v_d
        th = (1.0 - 0.1) * np.exp(-0.5 * t) + 0.1
        lower, upper = -0.8 * th * np.ones(6), 1.0 * th * np.ones(6)
        e = np.concatenate([e_p, e_v])
        z = np.clip((e - lower) / (upper - lower), 1e-6, 1 - 1e-6)
        s = np.log(z / (1.0 - z))
        self.v_f += 0.02 * (v - self.v_f)
        self.delta += 0.05 * (-(self.v_f - v) - self.delta)
        phi = np.concatenate(
            [
                s,
                s**2,
            ]
        )
        grad = np.outer(phi, phi)
        self.N = 0.999 * self.N + 0.001 * grad
        lam = float(np.linalg.eigvalsh(self.N)[0])
        self.W -= 0.01 * (grad @ self.W) / (1.0 + phi @ phi)
        u_star = -0.5 * (self.W[:6].reshape(2, 3).sum(axis=0))
        u_d = -1.2 * e_p - 2.0 * e_v - self.delta
        a_raw = u_d + u_star
        norm = float(np.linalg.norm(a_raw[:2]))
        a = a_raw * (min(1.0, 6.0 / norm) if norm > 0 else 1.0)
        return {
            "e_p": e_p,
            "e_v": e_v,
            "lower": lower,
            "upper": upper,
            "a": a,
            "a_raw": a_raw,
            "u_d": u_d,
            "u_star": u_star,
            "W": self.W.copy(),
            "lam": lam,
            "delta": self.delta.copy(),
            "inside": bool(np.all((e > lower) & (e < upper))),
            "margin": float(np.min(z)),
        }


def log_step(
    rec: Recorder,
    k: int,
    ns: int,
    t: float,
    p: np.ndarray,
    v: np.ndarray,
    p_d: np.ndarray,
    v_d: np.ndarray,
    out: dict,
    dt: float,
    compute: float,
) -> None:
    rec.mavlink("in", ns, b"\xfd" + bytes(39), 32, 1, 1, k % 256, name="LOCAL_POSITION_NED")
    rec.mavlink("in", ns, b"\xfd" + bytes(43), 31, 1, 1, (k + 1) % 256, name="ATTITUDE_QUATERNION")
    rec.write(
        "/vehicle/local_position",
        ns,
        {"t_s": t, "time_boot_ms": int(t * 1000), "position_ned_m": p, "velocity_ned_mps": v},
    )
    rec.write("/vehicle/attitude", ns, {"t_s": t, "q_ned_frd": [1.0, 0.0, 0.0, 0.0]})
    rec.pose(ns, p, (1.0, 0.0, 0.0, 0.0), t_s=t)
    rec.write(
        "/reference",
        ns,
        {"t_s": t, "position_ned_m": p_d, "velocity_ned_mps": v_d, "acceleration_ned_mps2": np.zeros(3)},
    )
    rec.write("/control/error", ns, {"t_s": t, "position_m": out["e_p"], "velocity_mps": out["e_v"]})
    rec.write(
        "/control/envelope",
        ns,
        {
            "t_s": t,
            "lower": out["lower"],
            "upper": out["upper"],
            "margin": out["margin"],
            "inside": out["inside"],
        },
    )
    rec.write("/control/usde", ns, {"t_s": t, "delta_hat_mps2": out["delta"]})
    rec.write(
        "/control/critic",
        ns,
        {
            "t_s": t,
            "weights": out["W"],
            "lambda_min_N": out["lam"],
            "u_d_mps2": out["u_d"],
            "u_star_mps2": out["u_star"],
            "saturated": False,
            "clip_count": 0,
        },
    )
    rec.write("/setpoint", ns, {"t_s": t, "type_mask": 3135, "frame": 1, "acceleration_ned_mps2": out["a"]})
    rec.mavlink("out", ns, b"\xfd" + bytes(63), 84, 255, 190, k % 256, name="SET_POSITION_TARGET_LOCAL_NED")
    rec.write("/loop/timing", ns, {"t_s": t, "dt_s": dt, "compute_s": compute, "missed": 0})
    if k % 125 == 0:
        rec.write(
            "/vehicle/status",
            ns,
            {
                "t_s": t,
                "armed": True,
                "mode": "OFFBOARD",
                "landed_state": 2,
                "battery_v": 16.0,
                "battery_remaining": 0.9,
            },
        )


RECORDER_KW: dict = {}
MSGS_PER_STEP = 16  # 13 writes/frames + pose (2 messages: /pose and /tf); status every 125 steps aside


CPU: dict[str, list[tuple[float, float, int]]] = {"without logging": [], "with logging": []}


def run_loop(seconds: float, rate_hz: float, rec: Recorder | None) -> tuple[np.ndarray, np.ndarray]:
    ctl = FakeController()
    period = 1.0 / rate_hz
    n = int(seconds * rate_hz)
    dts, computes = np.zeros(n), np.zeros(n)
    cpu0_main, cpu0_proc = time.thread_time(), time.process_time()
    start = time.perf_counter()
    prev = start
    for k in range(n):
        target = start + k * period
        delay = target - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        now = time.perf_counter()
        dts[k] = now - prev
        prev = now
        t = k * period
        w = 2 * np.pi / 8
        p_d = np.array([2 * np.cos(w * t), 2 * np.sin(w * t), -5.0])
        v_d = np.array([-2 * w * np.sin(w * t), 2 * w * np.cos(w * t), 0.0])
        p = p_d + 0.05 * np.sin(np.array([t, 2 * t, 3 * t]))
        v = v_d + 0.02
        out = ctl.step(t, p, v, p_d, v_d)
        if rec is not None:
            log_step(rec, k, time.time_ns(), t, p, v, p_d, v_d, out, float(dts[k]), float(computes[k - 1]))
        computes[k] = time.perf_counter() - now
    CPU["with logging" if rec is not None else "without logging"].append(
        (time.thread_time() - cpu0_main, time.process_time() - cpu0_proc, n)
    )
    return dts[1:], computes[1:]


def pct(x: np.ndarray, q: float) -> float:
    return float(np.percentile(x, q)) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--seconds", type=float, default=20.0, help="loop seconds per mode (split in --pairs blocks)"
    )
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--messages", type=int, default=200_000)
    ap.add_argument(
        "--out", type=Path, default=None, help="where the logs go (default: a temporary directory)"
    )
    ap.add_argument(
        "--switch-interval",
        type=float,
        default=None,
        help="sys.setswitchinterval for this run, s (CPython default 0.005)",
    )
    ap.add_argument("--pairs", type=int, default=5, help="alternating without/with block pairs")
    ap.add_argument("--no-fsync", action="store_true", help="recorder without fsync after each flush")
    ap.add_argument("--flush-interval", type=float, default=None, help="recorder flush interval, s")
    args = ap.parse_args()
    if args.no_fsync:
        RECORDER_KW["fsync"] = False
    if args.flush_interval:
        RECORDER_KW["flush_interval_s"] = args.flush_interval
    if args.switch_interval:
        sys.setswitchinterval(args.switch_interval)
    print(f"GIL switch interval {sys.getswitchinterval() * 1e3:.2f} ms")
    tmp = tempfile.TemporaryDirectory()
    out = args.out or Path(tmp.name)
    out.mkdir(parents=True, exist_ok=True)

    # 1. throughput
    rec = Recorder(out / "throughput.mcap", {"run": {"plan": "bench"}}, None, queue_size=args.messages + 10)
    msg = {"t_s": 0.0, "position_m": [0.01, -0.02, 0.03], "velocity_mps": [0.1, 0.2, -0.3]}
    t0 = time.perf_counter()
    for k in range(args.messages):
        rec.write("/control/error", 1_700_000_000_000_000_000 + k * 4_000_000, msg)
    t_caller = time.perf_counter() - t0
    rec.finish({})
    t_total = time.perf_counter() - t0
    size = (out / "throughput.mcap").stat().st_size
    got = read_log(out / "throughput.mcap", topics=[]).count("/control/error")
    print(
        f"throughput: {args.messages} messages, caller {t_caller / args.messages * 1e6:.2f} us/write, "
        f"end to end {args.messages / t_total:,.0f} msg/s ({t_total:.2f} s incl. finish), "
        f"{size / args.messages:.1f} B/message on disk, dropped {rec.dropped}, read back {got}"
    )

    # 2. control loop, alternating blocks: off, on, off, on
    blocks = 2 * args.pairs
    per = args.seconds / args.pairs  # seconds per block
    results: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {"without logging": [], "with logging": []}
    rec = Recorder(out / "loop.mcap", {"run": {"plan": "bench-loop"}}, None, **RECORDER_KW)
    for b in range(blocks):
        mode = "with logging" if b % 2 else "without logging"
        results[mode].append(run_loop(per, args.rate, rec if b % 2 else None))
    rec.finish({})
    log = read_log(out / "loop.mcap", topics=[])
    print(
        f"\ncontrol loop at {args.rate:.0f} Hz, {blocks} alternating blocks of {per:.1f} s; logged "
        f"{log.message_count} messages ({MSGS_PER_STEP}+ per step), dropped {rec.dropped}"
    )
    print(f"{'':18} {'compute mean':>12} {'compute p99':>12} {'dt p50':>8} {'dt p99':>8} {'dt max':>8}  [ms]")
    stats = {}
    for mode, runs in results.items():
        dt = np.concatenate([r[0] for r in runs])
        comp = np.concatenate([r[1] for r in runs])
        stats[mode] = (
            float(np.mean(comp)) * 1e3,
            pct(comp, 99),
            pct(dt, 50),
            pct(dt, 99),
            float(dt.max()) * 1e3,
        )
        print(
            f"{mode:18} "
            + " ".join(f"{v:>12.3f}" if i < 2 else f"{v:>8.3f}" for i, v in enumerate(stats[mode]))
        )
    cpu = {}
    for mode, rows in CPU.items():
        main_s = sum(r[0] for r in rows)
        proc_s = sum(r[1] for r in rows)
        steps = sum(r[2] for r in rows)
        cpu[mode] = (main_s / steps * 1e6, (proc_s - main_s) / (steps / args.rate) * 100)
    print(
        "CPU time (immune to other processes): control thread "
        f"{cpu['without logging'][0]:.0f} -> {cpu['with logging'][0]:.0f} us per step "
        f"(+{cpu['with logging'][0] - cpu['without logging'][0]:.0f} us = "
        f"{(cpu['with logging'][0] - cpu['without logging'][0]) / (1e4 / args.rate):.2f} % of the period); "
        f"other threads (the writer) {cpu['with logging'][1]:.1f} % of one core while logging"
    )
    a, b_ = stats["without logging"], stats["with logging"]
    period_ms = 1e3 / args.rate
    print(
        f"\nratios with/without: compute mean {b_[0] / a[0]:.2f}x, compute p99 {b_[1] / a[1]:.2f}x, "
        f"dt p99 {b_[3] / a[3]:.3f}x"
    )
    print(
        f"logging adds {100 * (b_[0] - a[0]) / period_ms:.2f} % of the {period_ms:.0f} ms loop period on "
        f"average (caller side), and moves dt p99 by {100 * (b_[3] - a[3]) / a[3]:+.2f} %  (target: < 5 %)"
    )


if __name__ == "__main__":
    main()
