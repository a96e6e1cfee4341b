"""A recording process killed with SIGKILL loses at most the last second; recover salvages the rest.

The child is a real process recording in real time with the real Recorder at flight-like rates (250 Hz on
every Contract-4 topic, raw MAVLink in and out). To point this test at another recorder process (e.g.
``offboard demo --log PATH``), change ``child_command``: it returns the argv, the log path it writes and
optionally a side file of step log times (one ns integer per line, flushed per step). Without a side file
only the "how much is missing at the end" check runs, against the moment of the kill.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from offboard.recording.reader import TRUNCATED, read_log
from offboard.recording.salvage import salvage

ROOT = Path(__file__).resolve().parents[2]
MAX_LOSS_S = 1.0
RATE_HZ = 250


def child_command(tmp_path: Path) -> tuple[list[str], Path, Path | None]:
    log, side = tmp_path / "killed.mcap", tmp_path / "steps.txt"
    argv = [
        sys.executable,
        str(ROOT / "tests" / "helpers" / "record_child.py"),
        str(log),
        str(side),
        str(RATE_HZ),
    ]
    return argv, log, side


def _side_times(side: Path) -> list[int]:
    lines = side.read_text().splitlines() if side.exists() else []
    return [int(x) for x in lines if x.strip().isdigit()]


@pytest.mark.parametrize("run_s", [2.6, 3.37])
def test_sigkill_loses_at_most_the_last_second(tmp_path: Path, run_s: float) -> None:
    argv, log_path, side = child_command(tmp_path)
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while not log_path.exists() or (side is not None and len(_side_times(side)) < 10):
            assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else "child died"
            assert time.monotonic() < deadline, "child never started recording"
            time.sleep(0.05)
        time.sleep(run_s)
        kill_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL

    killed = read_log(log_path)
    assert killed.status == TRUNCATED
    before = log_path.read_bytes()
    result = salvage(log_path)
    assert log_path.read_bytes() == before
    log = read_log(result.output)
    assert log.finished and log.metadata["run"]["plan"]

    last_ns = max(int(t.log_time_ns[-1]) for t in log.topics.values() if t.count)
    loss_at_kill_s = (kill_ns - last_ns) * 1e-9
    print(
        f"\nSIGKILL after {run_s} s: {log.message_count} messages recovered, "
        f"last message {loss_at_kill_s:.3f} s before the kill",
        end="",
    )
    assert 0.0 <= loss_at_kill_s <= MAX_LOSS_S
    if side is None:
        return
    steps = np.array(_side_times(side), dtype=np.int64)
    assert len(steps) > RATE_HZ  # it flew for more than a second
    loss_s = (int(steps[-1]) - last_ns) * 1e-9
    print(f"; last step handed over {loss_s:.3f} s after the last recovered message", end="")
    assert loss_s <= MAX_LOSS_S
    # Everything handed over before the last second is there, on every step topic, and nothing else.
    must = steps[steps <= int(steps[-1]) - int(MAX_LOSS_S * 1e9)]
    for topic in (
        "/vehicle/local_position",
        "/control/error",
        "/setpoint",
        "/loop/timing",
        "/pose",
        "/tf",
        "/mavlink/out",
    ):
        times = log.topics[topic].log_time_ns
        assert np.isin(must, times).all(), topic
        assert np.isin(times, steps).all(), topic
    assert log.count("/mavlink/in") >= 2 * len(must)
