"""`offboard review / compare / export / recover` on real generated logs; review numbers on a log with
known answers."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from offboard.cli import main
from offboard.recording import Recorder
from tests.helpers.paths import ROOT
from tests.helpers.synthetic import SyntheticFlight

T0 = 1_750_000_000_000_000_000
N = 100  # 10 Hz for 10 s


def known_log(path: Path, variant: str = "ppc", gain: str = "1.5") -> Path:
    """Messages built so every review number is known by hand."""
    rec = Recorder(
        path, {"run": {"plan": "known", "variant": variant}, "config": {"gain": gain, "same": "x"}}, None
    )
    seq = [(240 + k) % 256 for k in range(N)]
    for k in range(N):
        ns, t = T0 + k * 100_000_000, k * 0.1
        x = 0.3 if 20 <= k < 30 else (-0.5 if k == 50 else 0.1)
        rec.write(
            "/control/error", ns, {"t_s": t, "position_m": [x, 0.0, 0.0], "velocity_mps": [0.0, 0.2, 0.0]}
        )
        rec.write(
            "/control/envelope",
            ns,
            {"t_s": t, "lower": [-0.25] * 6, "upper": [0.25] * 6, "margin": 0.1, "inside": abs(x) < 0.25},
        )
        rec.write(
            "/loop/timing",
            ns,
            {"t_s": t, "dt_s": 0.35 if k == 60 else 0.1, "compute_s": 0.002, "missed": 1 if k == 60 else 0},
        )
        rec.write(
            "/setpoint",
            ns,
            {"t_s": t, "type_mask": 3135, "frame": 1, "acceleration_ned_mps2": [1.0, 2.0, 2.0]},
        )
        rec.write("/control/usde", ns, {"t_s": t, "delta_hat_mps2": [0.5, 0.0, -1.0]})
        rec.write(
            "/control/critic",
            ns,
            {
                "t_s": t,
                "weights": [3.0, 4.0],
                "lambda_min_N": 0.25,
                "u_d_mps2": [0, 0, 0],
                "u_star_mps2": [0, 0, 0],
                "saturated": k < 5,
                "clip_count": 0,
            },
        )
        armed, mode = (k >= 10), ("OFFBOARD" if k >= 30 else "POSCTL")
        rec.write(
            "/vehicle/status",
            ns,
            {
                "t_s": t,
                "armed": armed,
                "mode": mode,
                "landed_state": 1,
                "battery_v": 16.2,
                "battery_remaining": 0.8,
            },
        )
        if k not in (10, 11, 60):
            rec.mavlink("in", ns, b"\xfd" + bytes(11), 32, 1, 1, seq[k], name="LOCAL_POSITION_NED", t_s=t)
    rec.event(T0 + 30 * 100_000_000, "info", "entered OFFBOARD", t_s=3.0)
    rec.event(T0 + 50 * 100_000_000, "warning", "envelope breach x", t_s=5.0)
    rec.finish({"outcome": "landed"})
    return path


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    capsys.readouterr()
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_review_json_numbers_on_a_log_with_known_answers(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    r = run_json(capsys, "review", str(known_log(tmp_path / "known.mcap")))
    assert r["status"] == "finished"
    assert r["duration_s"] == pytest.approx(9.9)
    assert r["rms_position_m"] == pytest.approx(
        [math.sqrt((10 * 0.09 + 0.25 + 89 * 0.01) / N), 0.0, 0.0], rel=1e-12
    )
    assert r["max_position_m"] == pytest.approx([0.5, 0.0, 0.0])
    assert r["p95_position_m"][0] == pytest.approx(0.3)
    assert r["rms_velocity_mps"] == pytest.approx([0.0, 0.2, 0.0])
    assert r["time_inside_envelope"] == pytest.approx(0.89)
    assert r["envelope_violations"] == 2
    assert r["longest_violation_s"] == pytest.approx(1.0)
    assert r["loop_dt_ms"]["p50"] == pytest.approx(100.0)
    assert r["loop_dt_ms"]["p99"] == pytest.approx(100.0 + 0.01 * 250.0)
    assert r["loop_dt_ms"]["max"] == pytest.approx(350.0)
    assert r["loop_misses"] == 1
    assert r["effort"]["rms_norm_mps2"] == pytest.approx(3.0)
    assert r["saturation_fraction"] == pytest.approx(0.05)
    assert r["usde"]["mean"] == pytest.approx([0.5, 0.0, -1.0])
    assert r["critic"]["weight_norm_final"] == pytest.approx(5.0)
    assert r["critic"]["lambda_min_N_min"] == pytest.approx(0.25)
    assert r["timeline"] == [
        {"t_s": 0.0, "armed": False, "mode": "POSCTL"},
        {"t_s": pytest.approx(1.0), "armed": True, "mode": "POSCTL"},
        {"t_s": pytest.approx(3.0), "armed": True, "mode": "OFFBOARD"},
    ]
    assert r["mavlink_loss"]["received"] == 97 and r["mavlink_loss"]["lost"] == 3
    assert r["mavlink_loss"]["by_msgid"]["32"]["lost_estimate"] == pytest.approx(3.0)
    assert r["topics"]["/control/error"]["count"] == N
    assert r["topics"]["/control/error"]["rate_hz"] == pytest.approx(10.0)
    assert (
        r["topics"]["/mavlink/in"]["count"] == 97 and r["topics"]["/mavlink/in"]["gaps"] == 1
    )  # 0.3 s; the 0.2 s one is under 2.5x
    assert r["events"] == [
        {"t_s": 3.0, "level": "info", "text": "entered OFFBOARD"},
        {"t_s": 5.0, "level": "warning", "text": "envelope breach x"},
    ]
    assert r["summary"]["outcome"] == "landed" and r["dropped"] == 0


def test_review_text_plots_and_html(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = Recorder(tmp_path / "flight.mcap", {"run": {"plan": "circle"}}, None)
    SyntheticFlight(rate_hz=50, duration_s=2.0).run(rec, t0_ns=T0)
    rec.finish({})
    plots, report = tmp_path / "plots", tmp_path / "report.html"
    assert main(["review", str(tmp_path / "flight.mcap"), "--plots", str(plots), "--html", str(report)]) == 0
    out = capsys.readouterr().out
    assert "FINISHED" in out.splitlines()[0] and "Tracking error" in out and "/control/error" in out
    pngs = sorted(p.name for p in plots.glob("*.png"))
    assert pngs == sorted(
        [
            "trajectory.png",
            "axes.png",
            "error_envelope.png",
            "usde.png",
            "critic.png",
            "accel.png",
            "loop_dt.png",
        ]
    )
    for p in plots.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
    page = report.read_text()
    assert page.count("data:image/png;base64,") == 7
    assert "http://" not in page and "https://" not in page  # self-contained
    assert "entered OFFBOARD" in page and "Tracking error" in page


def test_review_of_a_truncated_log_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = known_log(tmp_path / "k.mcap")
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    assert main(["review", str(cut)]) == 0
    assert "TRUNCATED" in capsys.readouterr().out.splitlines()[0]
    r = run_json(capsys, "review", str(cut))
    assert r["status"] == "truncated" and r["truncation"]
    assert main(["recover", str(cut)]) == 0
    out = capsys.readouterr().out
    assert "cut.recovered.mcap" in out and "was truncated" in out
    assert run_json(capsys, "review", str(tmp_path / "cut.recovered.mcap"))["status"] == "finished"
    assert cut.read_bytes() == data[: len(data) * 2 // 3]


def test_compare_deltas_config_diff_events_and_overlays(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a = known_log(tmp_path / "a.mcap", variant="ppc", gain="1.5")
    b = known_log(tmp_path / "b.mcap", variant="pid", gain="2.0")
    c = run_json(capsys, "compare", str(a), str(b), "--plots", str(tmp_path / "cmp"))
    assert c["metrics"]["rms_position_m.x"]["delta"] == pytest.approx(0.0)
    assert c["metrics"]["envelope_violations"] == {"a": 2, "b": 2, "delta": 0}
    assert c["config_diff"] == {"gain": {"a": "1.5", "b": "2.0"}, "run.variant": {"a": "ppc", "b": "pid"}}
    assert len(c["events"]["a"]) == 2 and c["events"]["b"][1]["level"] == "warning"
    assert len(list((tmp_path / "cmp").glob("compare_*.png"))) == 3
    assert main(["compare", str(a), str(b)]) == 0
    text = capsys.readouterr().out
    assert "Configuration differences" in text and "run.variant" in text and "Events B" in text


def test_export_csv_flattened_columns_and_topic_filter(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = known_log(tmp_path / "k.mcap")
    assert main(["export", str(path), "--csv", str(tmp_path / "all")]) == 0
    names = {p.name for p in (tmp_path / "all").glob("*.csv")}
    assert {"control_error.csv", "vehicle_status.csv", "mavlink_in.csv", "events.csv"} <= names
    with open(tmp_path / "all" / "control_error.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == N
    assert list(rows[0]) == [
        "log_time_ns",
        "t_s",
        "position_m.0",
        "position_m.1",
        "position_m.2",
        "velocity_mps.0",
        "velocity_mps.1",
        "velocity_mps.2",
    ]
    assert rows[20]["position_m.0"] == "0.3" and int(rows[1]["log_time_ns"]) == T0 + 100_000_000
    with open(tmp_path / "all" / "events.csv") as f:
        ev = list(csv.DictReader(f))
    assert ev[1]["message"] == "envelope breach x" and ev[1]["timestamp.sec"] == str(
        (T0 + 5 * 10**9) // 10**9
    )
    capsys.readouterr()
    assert (
        main(["export", str(path), "--csv", str(tmp_path / "some"), "--topics", "/setpoint", "control/usde"])
        == 0
    )
    assert {p.name for p in (tmp_path / "some").glob("*.csv")} == {"setpoint.csv", "control_usde.csv"}
    with open(tmp_path / "some" / "setpoint.csv") as f:
        assert next(csv.DictReader(f))["acceleration_ned_mps2.2"] == "2.0"


@pytest.mark.parametrize("content", [None, b"", b"not an mcap file at all\n"])
def test_bad_log_is_a_one_line_error_naming_the_path(tmp_path: Path, content: bytes | None) -> None:
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    for argv in (
        ["review", str(path)],
        ["recover", str(path)],
        ["export", str(path), "--csv", str(tmp_path / "c")],
        ["compare", str(path), str(path)],
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "offboard", *argv], cwd=ROOT, capture_output=True, text=True, timeout=60
        )
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and str(path) in lines[0] and "Traceback" not in proc.stderr


def test_export_unknown_topic_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = known_log(tmp_path / "k.mcap")
    assert main(["export", str(path), "--csv", str(tmp_path / "x"), "--topics", "/nope"]) == 2
    err = capsys.readouterr().err
    assert "/nope" in err and str(path) in err


def _drain(fd: int) -> str:
    import select

    out = b""
    while select.select([fd], [], [], 0.2)[0]:
        out += os.read(fd, 65536)
    return out.decode()


def test_progress_line_on_a_terminal_only_erased_when_done(tmp_path: Path) -> None:
    from offboard.recording.reader import read_log
    from offboard.recording.salvage import salvage
    from offboard.review.progress import TerminalProgress

    log = known_log(tmp_path / "p.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log.read_bytes()[:-100])
    master, slave = os.openpty()  # a real terminal
    with os.fdopen(slave, "w") as tty, open(tmp_path / "not_a_tty.txt", "w") as plain:
        for path, read in ((log, read_log), (cut, read_log), (cut, salvage)):
            with TerminalProgress(path, stream=tty, interval_s=0.0) as progress:
                read(path, progress=progress)  # type: ignore[operator]
            shown = _drain(master)
            assert f"\rreading {path}: 100 % of the file" in shown, shown
            assert shown.endswith("\r" + " " * len(f"reading {path}: 100 % of the file") + "\r")
        with TerminalProgress(log, stream=plain, interval_s=0.0) as progress:
            assert not progress.active
            read_log(log, progress=progress)
    assert (tmp_path / "not_a_tty.txt").read_text() == ""
    os.close(master)
