"""``offboard demo --fault``: the faults reach the sim_bridge child (one short demo with loss=0.05 over real
UDP on loopback: about 5 % of the vehicle's frames never arrive, as their MAVLink sequence numbers show),
and a bad fault is a one-line error before anything starts."""

from __future__ import annotations

import itertools
import json
import subprocess
from pathlib import Path

import pytest

from offboard.recording.reader import read_log
from tests.helpers.cli import run_offboard
from tests.helpers.paths import FLIGHTS

pytestmark = pytest.mark.slow


def _offboard(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return run_offboard(*args, timeout=timeout)


def _short_hover(tmp_path: Path) -> Path:
    plan = (FLIGHTS / "hover.toml").read_text()
    plan = plan.replace("takeoff_duration_s = 4.0", "takeoff_duration_s = 2.5")
    plan = plan.replace("duration_s = 10.0", "duration_s = 2.0").replace("settle_s = 1.0", "settle_s = 0.5")
    path = tmp_path / "short_hover.toml"
    path.write_text(plan)
    return path


def _lost_fraction(seqs: list[int]) -> float:
    """Frames missing from one sender's MAVLink sequence (mod 256) / frames it sent."""
    lost = sum((b - a - 1) % 256 for a, b in itertools.pairwise(seqs))
    return lost / (len(seqs) + lost)


def test_demo_passes_its_faults_to_the_sim_bridge_child(tmp_path: Path) -> None:
    log = tmp_path / "demo.mcap"
    r = _offboard(
        "demo",
        str(_short_hover(tmp_path)),
        "--speed",
        "3",
        "--fault",
        "loss=0.05",
        "--disturbance",
        "none",  # the faults alone (with the paper's d_v, this short hover can leave its envelope)
        "--json",
        "--log",
        str(log),
    )
    assert r.returncode == 0, (r.stdout[-500:], r.stderr[-2000:])
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["outcome"] == "completed", summary
    flight = read_log(log)
    assert "faults loss=0.05" in flight.metadata["run"]["connection"]
    assert flight.metadata["summary"]["dropped"] == "0"  # the recorder kept every frame that arrived
    seqs = [m["seq"] for m in flight.messages("/mavlink/in") if m["sysid"] == 1 and m["compid"] == 1]
    assert len(seqs) > 2000
    assert 0.025 < _lost_fraction(seqs) < 0.08, _lost_fraction(seqs)


def test_a_bad_fault_is_one_line_naming_it(tmp_path: Path) -> None:
    plan = str(_short_hover(tmp_path))
    for argv, message in (
        (["--fault", "loss=2"], "--fault loss=2: fault 'loss=2': the probability must be in 0..1"),
        (["--fault", "smoke=1"], "--fault smoke=1: unknown fault 'smoke=1'"),
        (["--fault", "loss=0.1", "--px4", str(tmp_path)], "--fault loss=0.1: not with --px4"),
    ):
        r = _offboard("demo", plan, *argv, "--no-log", timeout=30.0)
        err = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2 and len(err) == 1 and message in err[0], r.stderr
