"""The ``offboard`` CLI as a user runs it: a child ``python -m offboard ARGS`` from the repository's root."""

from __future__ import annotations

import os
import subprocess
import sys

from tests.helpers.paths import ROOT


def run_offboard(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    """Runs ``offboard ARGS`` to its end (``timeout`` s at most) and returns its exit code and output."""
    return subprocess.run(
        [sys.executable, "-m", "offboard", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        cwd=ROOT,
    )
