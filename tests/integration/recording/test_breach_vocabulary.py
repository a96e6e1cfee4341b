"""One breach vocabulary everywhere (flight/breach.py): a flight that leaves its envelope reports the same
numbers under the same keys in ``offboard fly --json``, its log's summary, ``offboard review --json`` and
a campaign row (with that run's own log, summary and review).

The plan is the figure-8 with its envelopes a quarter as wide (+-0.12 m, +-0.25 m/s) under the paper's
d_v(t), so every count is non-zero while tracking."""

from __future__ import annotations

import json
import socket
from pathlib import Path
from typing import Any

import pytest

from offboard.cli import main
from offboard.flight.breach import BREACH_KEYS
from offboard.flight.session import SimChild, sim_command
from offboard.recording.reader import read_log
from tests.helpers.cli import run_offboard
from tests.helpers.paths import FLIGHTS

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]
SPEED = 2.0  # (4 was seen to fall behind on a loaded 2-core machine)


def _narrow_plan(tmp_path: Path) -> Path:
    text = (FLIGHTS / "figure8.toml").read_text()
    text = text.replace("thinf = 0.5", "thinf = 0.12").replace("thinf = 1.0", "thinf = 0.25")
    path = tmp_path / "narrow.toml"
    path.write_text(text)
    return path


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _summary_numbers(log: Path) -> dict[str, Any]:
    """The log's "summary" metadata (a string map) as numbers, for the breach keys."""
    summary = read_log(log).metadata["summary"]
    return {k: json.loads(summary[k]) for k in (*BREACH_KEYS, "outside_by_channel_s")}


def _review(log: Path, capsys: pytest.CaptureFixture[str]) -> dict[str, Any]:
    capsys.readouterr()
    assert main(["review", str(log), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _breach(obj: Any) -> dict[str, Any]:
    return {k: obj[k] for k in (*BREACH_KEYS, "outside_by_channel_s")}


def test_fly_json_log_summary_and_review_agree(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan, log = _narrow_plan(tmp_path), tmp_path / "fly.mcap"
    port = _free_udp_port()
    child = SimChild(sim_command(port, SPEED, "paper", 1))
    try:
        child.wait_ready(60.0)
        url = f"udpin://127.0.0.1:{port}"
        res = run_offboard(
            "fly", str(plan), "--connect", url, "--speed", str(SPEED), "--json", "--log", str(log)
        )
    finally:
        child.stop()
    assert res.returncode == 3, (res.stdout, res.stderr)  # completed_with_breach
    assert "feasibility under" not in res.stdout + res.stderr  # --json: stdout holds the result only
    fly = json.loads(res.stdout.strip().splitlines()[-1])
    got = _breach(fly)
    assert (
        got["steps_outside"] > 0 and got["episodes_outside"] > 0 and 0.0 < got["time_outside_share"] < 1.0
    ), res.stderr
    assert fly["tracking_violations"] == got["steps_outside"]  # the alias
    assert set(got["outside_by_channel_s"]) <= {"px", "py", "pz", "vx", "vy", "vz"}
    assert max(got["outside_by_channel_s"].values()) <= got["time_outside_s"] + 1e-9
    assert "time outside" in res.stderr + res.stdout or "outside the envelope while tracking" in res.stderr
    assert _summary_numbers(log) == got
    review = _review(log, capsys)
    assert review["dropped"] == 0, "the recorder dropped messages: the log cannot show every step"
    assert _breach(review) == got, (review["breach"], got)


def test_campaign_row_its_log_summary_and_review_agree(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plan = _narrow_plan(tmp_path)
    spec = tmp_path / "one.toml"
    spec.write_text(
        f'[campaign]\nname = "one"\nplans = ["{plan}"]\nvariants = ["ppc"]\nruns = 1\nseed = 3\n'
        "[disturbance]\npaper_scale = 1.0\n"
    )
    out = tmp_path / "out"
    assert main(["campaign", str(spec), "--workers", "1", "--out", str(out), "--logs", "all", "--json"]) == 0
    capsys.readouterr()
    (row,) = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    got = _breach(row)
    assert got["steps_outside"] > 0 and row["feasibility"] == "not_keepable" and row["feasible"] is False
    log = Path(row["log"])
    assert _summary_numbers(log) == got
    assert _breach(_review(log, capsys)) == got
