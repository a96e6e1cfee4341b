"""How long `offboard review` takes on a long log: writes a flight of MINUTES at RATE Hz with every topic and
raw MAVLink (through the real Recorder, synthetic timestamps), then times review, review --plots, export
of one topic, and recover.

usage: python benchmarks/review_speed.py [--minutes 10] [--rate 250] [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.log_write import FakeController, log_step
from offboard.cli import main as cli
from offboard.recording import Recorder
from offboard.recording.reader import read_log


def write_long_log(path: Path, minutes: float, rate_hz: float) -> tuple[int, float]:
    rec = Recorder(path, {"run": {"plan": "long", "variant": "bench"}}, None, queue_size=10_000_000)
    ctl = FakeController()
    n = int(minutes * 60 * rate_hz)
    t0_ns = 1_700_000_000_000_000_000
    start = time.perf_counter()
    for k in range(n):
        t = k / rate_hz
        p_d = np.array([2 * np.cos(t / 4), 2 * np.sin(t / 4), -5.0])
        v_d = np.array([-0.5 * np.sin(t / 4), 0.5 * np.cos(t / 4), 0.0])
        p, v = p_d + 0.02, v_d - 0.01
        out = ctl.step(t, p, v, p_d, v_d)
        log_step(rec, k, t0_ns + int(t * 1e9), t, p, v, p_d, v_d, out, 1 / rate_hz, 3e-4)
        while rec.queued > 200_000:  # do not hold the whole flight in memory
            time.sleep(0.01)
    rec.finish({})
    return rec.written, time.perf_counter() - start


def timed(argv: list[str]) -> tuple[float, float]:
    """(wall s, CPU s of this process): on a shared machine the CPU time is the steadier number."""
    t, c = time.perf_counter(), time.process_time()
    assert cli(argv) == 0
    return time.perf_counter() - t, time.process_time() - c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--log", type=Path, default=None, help="time this existing log instead of writing one")
    args = ap.parse_args()
    tmp = tempfile.TemporaryDirectory()
    out = args.out or Path(tmp.name)
    out.mkdir(parents=True, exist_ok=True)
    if args.log:
        log = args.log
        n = read_log(log, topics=[], attachments=False).message_count
    else:
        log = out / "long.mcap"
        n, t_write = write_long_log(log, args.minutes, args.rate)
        print(
            f"wrote {n:,} messages ({args.minutes:g} min at {args.rate:g} Hz) in {t_write:.1f} s",
            file=sys.stderr,
        )
    size = log.stat().st_size
    cut = out / "truncated.mcap"  # the same flight cut at 90 %: no summary, so the streaming path
    with open(log, "rb") as src, open(cut, "wb") as dst:
        dst.write(src.read(int(size * 0.9)))
    rows = [
        ("review --json", timed(["review", str(log), "--json"])),
        ("review --plots", timed(["review", str(log), "--plots", str(out / "plots")])),
        (
            "export --topics /control/error",
            timed(["export", str(log), "--csv", str(out / "csv"), "--topics", "/control/error"]),
        ),
        ("recover", timed(["recover", str(log)])),
        ("review of the recovered copy", timed(["review", str(log.with_name(log.stem + ".recovered.mcap"))])),
        ("review of a copy cut at 90 %", timed(["review", str(cut), "--json"])),
        ("recover of that cut copy", timed(["recover", str(cut)])),
    ]
    print(f"\n{log.name}: {n:,} messages, {size / 1e6:.1f} MB:", file=sys.stderr)
    print(f"  {'':34} {'wall':>8} {'CPU':>8}", file=sys.stderr)
    for name, (wall, cpu) in rows:
        print(f"  {name:34} {wall:6.1f} s {cpu:6.1f} s", file=sys.stderr)


if __name__ == "__main__":
    main()
