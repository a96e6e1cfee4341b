"""Ctrl-C in the middle of a flight: an ``offboard`` command run as a child, sent SIGINT once its log shows
the tracking phase (what a user pressing Ctrl-C during the plan does)."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

from offboard.recording.reader import read_log
from tests.helpers.paths import ROOT


def interrupt_while_tracking(argv: list[str], log: Path, timeout_s: float = 60.0) -> tuple[int, str, str]:
    """Run ``argv`` (whose flight writes ``log``), SIGINT it once ``/flight/phase`` reached ``track``, and
    return (exit code, stdout, stderr); the child is killed if anything goes wrong."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT
    )
    try:
        deadline = time.monotonic() + timeout_s
        phases: list[str] = []
        while time.monotonic() < deadline and "track" not in phases:
            time.sleep(0.3)
            if log.exists():
                try:
                    msgs = read_log(log, topics=["/flight/phase"]).messages("/flight/phase")
                    phases = [m["phase"] for m in msgs]
                except Exception:  # the log is being written: try again
                    phases = []
        assert "track" in phases, phases
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, out, err
