"""`offboard review / compare / export --mavlink` on what the vehicle said: a real MCAP log holding a
parameter read and raw MAVLink frames encoded by pymavlink, with every expected answer known by hand."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import development as mavlink

from offboard.cli import main
from offboard.recording import Recorder

T0 = 1_750_000_000_000_000_000
GPS_GLITCH = 1024
GOOD_FLAGS = 1 | 2 | 4 | 8 | 16 | 32  # attitude, velocities, positions


def _frames(critical: bool) -> list[tuple[int, Any]]:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out: list[tuple[int, Any]] = []
    for k in range(10):
        vib = 45.0 if k == 4 else 2.0 + k * 0.1  # one sample above PX4's 30 m/s^2
        out.append((k, mav.vibration_encode(k, vib, 1.0, 3.0, 0, k // 5, 7)))
        flags = GOOD_FLAGS | (GPS_GLITCH if k in (6, 7) else 0) | (64 if k >= 5 else 0)
        out.append(
            (k, mav.estimator_status_encode(k, flags, 0.2, 0.4, 1.5 if k == 8 else 0.3, 0.1, 0, 0, 0.5, 0.8))
        )
        status = 5 if critical and k == 7 else (4 if k >= 2 else 3)
        out.append((k, mav.heartbeat_encode(2, 12, 1, 0, status, 3)))
        gyro, gps = 1, 32  # MAV_SYS_STATUS_SENSOR_3D_GYRO, _GPS
        health = gyro | (0 if k == 3 else gps)
        out.append(
            (
                k,
                mav.sys_status_encode(
                    gyro | gps, gyro | gps, health, 250 + k, 16200 - 100 * k, -1, 90 - k, 0, 0, 0, 0, 0, 0
                ),
            )
        )
        cells = [4050 - 10 * k] * 4 + [65535] * 6
        out.append((k, mav.battery_status_encode(0, 1, 1, 2500, cells, 1200, -1, -1, 95 - k, 0, 1)))
    return out


def _log(
    path: Path, *, mpc_xy_p: float, extra: dict[str, float] | None = None, critical: bool = False
) -> Path:
    rec = Recorder(path, {"run": {"plan": "vehicle"}, "config": {"x": "1"}})
    values: dict[str, float | int] = {
        "MPC_XY_P": mpc_xy_p,
        "COM_OF_LOSS_T": 1.0,
        "COM_OBL_RC_ACT": 0,
        "SYS_AUTOSTART": 10040,
    }
    values.update(extra or {})
    for k in range(10):
        ns = T0 + k * 100_000_000
        rec.write(
            "/control/error", ns, {"t_s": k * 0.1, "position_m": [0.1, 0.0, 0.0], "velocity_mps": [0.0] * 3}
        )
    rec.write(
        "/vehicle/parameters",
        T0,
        {
            "t_s": 0.0,
            "values": values,
            "count": len(values),
            "complete": True,
            "missing_indices": [],
            "requests": 1,
            "duration_s": 0.1,
        },
    )
    for k, msg in _frames(critical):
        ns = T0 + k * 100_000_000 + 1000
        raw = msg.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
        rec.mavlink("in", ns, raw, msg.get_msgId(), 1, 1, k, name=msg.get_type(), t_s=k * 0.1)
    rec.finish({"outcome": "landed"})
    return path


def _json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, Any]:
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


def test_review_shows_parameters_and_vehicle_health(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _log(tmp_path / "a.mcap", mpc_xy_p=0.95, critical=True)
    r = _json(capsys, "review", str(log), "--json")
    p = r["parameters"]
    assert p["count"] == 4 and p["complete"] and p["values"]["SYS_AUTOSTART"] == 10040
    h = r["vehicle_health"]
    v = h["vibration"]
    assert v["samples"] == 10 and v["max_mps2"] == pytest.approx([45.0, 1.0, 3.0]) and v["marginal"]
    assert v["clipping"] == [0, 1, 7]
    e = h["estimator"]
    assert e["flags_always"] == [
        "ATTITUDE",
        "VELOCITY_HORIZ",
        "VELOCITY_VERT",
        "POS_HORIZ_REL",
        "POS_HORIZ_ABS",
        "POS_VERT_ABS",
    ]
    assert set(e["flags_sometimes"]) == {"POS_VERT_AGL", "GPS_GLITCH"}
    assert e["bad_samples"] == 2 and e["first_bad_t_s"] == pytest.approx(0.6)
    assert e["max_test_ratio"]["pos_vert_ratio"] == pytest.approx(1.5)
    s = h["system"]
    assert [x["state"] for x in s["states"]] == ["STANDBY", "ACTIVE", "CRITICAL", "ACTIVE"]
    assert s["failsafe"] and s["unhealthy_sensors"] == ["SENSOR_GPS"]
    assert s["max_load_percent"] == pytest.approx(25.9)
    b = h["battery"]
    assert b["source"] == "BATTERY_STATUS"
    assert b["voltage_v"]["first"] == pytest.approx(16.2) and b["voltage_v"]["min"] == pytest.approx(
        16.2 - 0.36
    )
    assert b["remaining_percent"]["min"] == 86

    assert main(["review", str(log)]) == 0
    text = capsys.readouterr().out
    assert "Vehicle parameters: 4 of 4 read (complete)" in text
    table = text[text.index("Vehicle parameters") :]
    assert "MPC_XY_P" in table and "COM_OF_LOSS_T" in table
    assert "SYS_AUTOSTART" not in table.split("Vehicle health")[0]  # only --json lists every parameter
    assert "failsafe state seen" in text and "STANDBY -> ACTIVE -> CRITICAL -> ACTIVE" in text
    assert "vibration above 30 m/s^2" in text


def test_compare_diffs_the_parameters(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = _log(tmp_path / "a.mcap", mpc_xy_p=0.95)
    b = _log(tmp_path / "b.mcap", mpc_xy_p=1.2, extra={"MPC_Z_P": 1.0})
    c = _json(capsys, "compare", str(a), str(b), "--json")
    assert c["parameter_diff"] == {"MPC_XY_P": {"a": 0.95, "b": 1.2}, "MPC_Z_P": {"a": None, "b": 1.0}}
    assert main(["compare", str(a), str(a)]) == 0
    assert "Vehicle parameter differences\n(none)" in capsys.readouterr().out
    assert main(["compare", str(a), str(b)]) == 0
    text = capsys.readouterr().out
    section = text[text.index("Vehicle parameter differences") :]
    assert "MPC_XY_P" in section and "1.200" in section and "MPC_Z_P" in section


def test_export_mavlink_decodes_one_csv_per_message_type(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _log(tmp_path / "a.mcap", mpc_xy_p=0.95)
    out = tmp_path / "mav"
    assert main(["export", str(log), "--mavlink", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "BATTERY_STATUS.csv",
        "ESTIMATOR_STATUS.csv",
        "HEARTBEAT.csv",
        "SYS_STATUS.csv",
        "VIBRATION.csv",
    ]
    with open(out / "VIBRATION.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 10
    assert float(rows[4]["vibration_x"]) == pytest.approx(45.0) and rows[4]["clipping_2"] == "7"
    assert rows[4]["sysid"] == "1" and float(rows[4]["t_s"]) == pytest.approx(0.4)
    with open(out / "BATTERY_STATUS.csv", newline="") as f:
        bat = list(csv.DictReader(f))
    assert bat[0]["voltages.0"] == "4050" and bat[0]["voltages.9"] == "65535"  # arrays flattened by index


def test_export_needs_a_destination_and_raw_frames(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _log(tmp_path / "a.mcap", mpc_xy_p=0.95)
    assert main(["export", str(log)]) != 0
    assert "--csv DIR, --mavlink DIR" in capsys.readouterr().err
    bare = tmp_path / "bare.mcap"
    rec = Recorder(bare, {"run": {"plan": "x"}})
    rec.write("/control/error", T0, {"t_s": 0.0, "position_m": [0.0] * 3, "velocity_mps": [0.0] * 3})
    rec.finish({})
    assert main(["export", str(bare), "--mavlink", str(tmp_path / "m")]) != 0
    err = capsys.readouterr().err
    assert "no raw MAVLink frames" in err and "bare.mcap" in err and "Traceback" not in err
