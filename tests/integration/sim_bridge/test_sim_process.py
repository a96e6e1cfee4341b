"""sim-bridge as a process: a vehicle started with --exit-with-parent never outlives a killed parent."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie still answers kill(0); it has exited for our purpose.
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_vehicle_exits_when_its_parent_is_killed() -> None:
    # The parent is a shell that starts sim-bridge in the background, prints its pid and waits; SIGKILL
    # on the shell leaves the vehicle orphaned, which --exit-with-parent must notice.
    script = (
        f"{sys.executable} -m sim_bridge --bind 127.0.0.1 --api-port 0 --api-remote-port 9 --no-gcs "
        "--exit-with-parent >/dev/null 2>&1 & echo $!; wait"
    )
    parent = subprocess.Popen(["sh", "-c", script], stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None
    child_pid = int(parent.stdout.readline())
    try:
        time.sleep(1.5)
        assert _alive(child_pid), "sim-bridge should be running while its parent lives"
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(5)
        deadline = time.monotonic() + 10.0
        while _alive(child_pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(child_pid), "sim-bridge outlived its killed parent"
    finally:
        if _alive(child_pid):
            os.kill(child_pid, signal.SIGKILL)
