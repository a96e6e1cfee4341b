"""What MAVLink 2 signing costs per frame (docs/signing.md), signed against unsigned, side by side in one run.

    python benchmarks/signing_cost.py [--frames N] [--rounds R]

Packs our setpoint (SET_POSITION_TARGET_LOCAL_NED) and parses the vehicle's LOCAL_POSITION_NED with
pymavlink, once without a key and once with one (sign on pack, verify on parse, as the link does). Each
round times N frames of each kind alternately; the table gives the median microseconds per frame over the
rounds and the signed/unsigned ratio of the paired rounds' medians.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink.dialects.v20 import development as mavlink

from sim_bridge.signing import GuardedParser, signing_timestamp

KEY = hashlib.sha256(b"benchmark").digest()


def _sender(key: bytes | None) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=246, srcComponent=191)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = signing_timestamp(time.time())
    return mav


def _pack_us(key: bytes | None, n: int) -> float:
    mav = _sender(key)
    msg = mav.set_position_target_local_ned_encode(
        1, 1, 1, 1, 3135, 0, 0, 0, 0, 0, 0, 0.1, -0.2, 0.3, math.nan, math.nan
    )
    t0 = time.perf_counter()
    for _ in range(n):
        msg.pack(mav)
    return (time.perf_counter() - t0) / n * 1e6


def _frames(key: bytes | None, n: int) -> list[bytes]:
    mav = _sender(key)
    out = []
    for i in range(n):
        out.append(mav.local_position_ned_encode(i, 0.1, 0.2, -2.0, 0.01, 0.02, 0.0).pack(mav))
    return out


def _parse_us(key: bytes | None, frames: list[bytes]) -> float:
    parser = GuardedParser(None)  # what sim_bridge parses with; the client's wrapper does the same
    parser.robust_parsing = True
    parser.signing.secret_key = key
    t0 = time.perf_counter()
    for f in frames:
        m = parser.parse_char(f)
        assert m is not None and m.get_type() == "LOCAL_POSITION_NED"
    return (time.perf_counter() - t0) / len(frames) * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=5000)
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    rows: dict[str, list[tuple[float, float]]] = {"pack (our setpoint)": [], "parse (vehicle position)": []}
    for _ in range(args.rounds):
        rows["pack (our setpoint)"].append((_pack_us(None, args.frames), _pack_us(KEY, args.frames)))
        plain, signed = _frames(None, args.frames), _frames(KEY, args.frames)
        rows["parse (vehicle position)"].append((_parse_us(None, plain), _parse_us(KEY, signed)))
    print(f"{'per frame':26s} {'unsigned us':>12s} {'signed us':>10s} {'signed/unsigned':>16s}")
    for name, pairs in rows.items():
        u = statistics.median(p[0] for p in pairs)
        s = statistics.median(p[1] for p in pairs)
        ratio = statistics.median(p[1] / p[0] for p in pairs)
        print(f"{name:26s} {u:12.2f} {s:10.2f} {ratio:15.2f}x")
    print(f"({args.rounds} rounds of {args.frames} frames each, median)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
