"""SIGKILL-test child: records a synthetic flight in real time with the real Recorder until killed.

usage: python tests/helpers/record_child.py LOG.mcap SIDE.txt [RATE_HZ]

After each control step's messages have been handed to the recorder, it appends that step's log time
(ns) to SIDE.txt and flushes it (the page cache outlives a SIGKILL), so the parent knows exactly what the
child had written when it died.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from offboard.recording import Recorder
from tests.helpers.synthetic import SyntheticFlight


def main() -> None:
    log_path, side_path = Path(sys.argv[1]), Path(sys.argv[2])
    rate = float(sys.argv[3]) if len(sys.argv) > 3 else 250.0
    rec = Recorder(log_path, {"run": {"plan": "sigkill-child", "variant": "synthetic"}}, None)
    with open(side_path, "w") as side:

        def on_step(k: int, log_ns: int) -> None:
            side.write(f"{log_ns}\n")
            side.flush()

        SyntheticFlight(rate_hz=rate, duration_s=math.inf).run(rec, realtime=True, on_step=on_step)


if __name__ == "__main__":
    main()
