"""The PX4 options' user errors: one line, exit 2, before anything starts (no PX4 needed)."""

from __future__ import annotations

import subprocess
from pathlib import Path

from tests.helpers.cli import run_offboard
from tests.helpers.paths import ROOT

HOVER = str(ROOT / "flights" / "hover.toml")


def _offboard(*args: str) -> subprocess.CompletedProcess[str]:
    return run_offboard(*args, timeout=60)


def _one_line_error(r: subprocess.CompletedProcess[str], *words: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in r.stderr, r.stderr


def test_truth_url_errors(tmp_path: Path, free_udp_port: int) -> None:
    url = f"udpin://127.0.0.1:{free_udp_port}"
    _one_line_error(_offboard("fly", HOVER, "--truth", "udpout://127.0.0.1:19410"), "--truth", "udpin://")
    _one_line_error(_offboard("fly", HOVER, "--truth", url, "--no-log"), "--truth", "drop --no-log")
    _one_line_error(_offboard("fly", HOVER, "--truth", "udpin://192.0.2.1:19410"), "--truth", "cannot bind")


def test_demo_px4_errors(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere"
    _one_line_error(_offboard("demo", HOVER, "--px4", str(missing), "--no-log"), str(missing), "not found")
    # the wind PX4 SIH flies: checked before PX4 is looked for
    for bad, why in (("storm", "unknown disturbance part"), ("wind", "expected wind=N,E")):
        _one_line_error(
            _offboard("demo", HOVER, "--px4", str(missing), "--disturbance", bad), f"--disturbance {bad}", why
        )
    _one_line_error(_offboard("demo", HOVER, "--px4-instance", "3"), "--px4-instance: only with --px4")
