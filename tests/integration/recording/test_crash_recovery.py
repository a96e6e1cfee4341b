"""A recording process killed with SIGKILL loses at most the last second; recover salvages the rest.

Two children, both real processes with the real Recorder:
- ``synthetic``: records in real time at flight-like rates (250 Hz on every Contract 4 topic, raw MAVLink
  in and out) and appends each step's log time to a side file, so the test knows exactly what was handed
  to the recorder before the kill;
- ``demo``: ``offboard demo --log PATH`` flying the figure-8 against sim_bridge (50 Hz), killed in flight.
  Without a side file the checks are: the last recovered message is within a second of the kill, and the
  recovered flight has no hole.
To add another recorder process, add an entry to ``CHILDREN``: it returns the argv, the log path it writes,
an optional side file, and how long to let it run before the kill.
"""

from __future__ import annotations

import contextlib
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
from tests.helpers.paths import ROOT

MAX_LOSS_S = 1.0
RATE_HZ = 250


def synthetic_child(tmp_path: Path) -> tuple[list[str], Path, Path | None]:
    log, side = tmp_path / "killed.mcap", tmp_path / "steps.txt"
    helper = str(ROOT / "tests" / "helpers" / "record_child.py")
    return [sys.executable, helper, str(log), str(side), str(RATE_HZ)], log, side


def demo_child(tmp_path: Path) -> tuple[list[str], Path, Path | None]:
    log = tmp_path / "demo.mcap"
    return [sys.executable, "-m", "offboard", "demo", "--log", str(log)], log, None


def _descendants(pid: int) -> list[int]:
    """Processes started by ``pid`` (and theirs), read from /proc, so they can be cleaned up by id."""
    parents: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _wait_for_log_messages(log_path: Path, proc: subprocess.Popen[bytes], deadline_s: float) -> None:
    deadline = time.monotonic() + deadline_s
    while not (log_path.exists() and log_path.stat().st_size > 20_000):
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else "child died"
        assert time.monotonic() < deadline, "child never started recording"
        time.sleep(0.05)


def _side_times(side: Path) -> list[int]:
    lines = side.read_text().splitlines() if side.exists() else []
    return [int(x) for x in lines if x.strip().isdigit()]


CHILDREN = {
    "synthetic-2.6s": (synthetic_child, 2.6),
    "synthetic-3.37s": (synthetic_child, 3.37),
    # connect + prestream + OFFBOARD (seen at the next 1 Hz heartbeat, as on PX4) + arm + take-off: airborne
    # by then even on a loaded machine (7 s was not always enough once the mode shows with PX4's delay)
    "demo-in-flight": (demo_child, 10.0),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CHILDREN))
def test_sigkill_loses_at_most_the_last_second(tmp_path: Path, name: str) -> None:
    make, run_s = CHILDREN[name]
    argv, log_path, side = make(tmp_path)
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    grandchildren: list[int] = []
    try:
        _wait_for_log_messages(log_path, proc, 60)
        time.sleep(run_s)
        grandchildren = _descendants(proc.pid)
        kill_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
        for pid in grandchildren:  # e.g. the demo's sim_bridge, orphaned by the kill
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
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
        f"\n{name}: SIGKILL after {run_s} s: {log.message_count} messages recovered, "
        f"last message {loss_at_kill_s:.3f} s before the kill",
        end="",
    )
    assert 0.0 <= loss_at_kill_s <= MAX_LOSS_S
    if side is None:
        # no side file: the flight up to the end of the file is whole (no hole in the vehicle's telemetry)
        lp = log.topics["/vehicle/local_position"].log_time_ns
        assert len(lp) > 50
        assert float(np.max(np.diff(lp))) * 1e-9 < 0.5
        assert log.count("/control/error") > 0 and log.count("/mavlink/in") > 0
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
