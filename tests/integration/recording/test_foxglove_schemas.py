"""Our Foxglove topics against Foxglove's own JSON Schemas (vendored in tests/data/foxglove_schemas/).

The embedded schemas must equal upstream's (so Foxglove and any validator see the real types, with their
``required`` lists), and the messages the recorder writes into a real MCAP file must validate against
upstream's files, not against our copy of them."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2

from offboard.recording import TOPICS, Recorder
from offboard.recording.reader import read_log
from offboard.recording.topics import Q_ENU_NED_XYZW, ROOT_FRAME, WORLD_FRAME, location_fix
from tests.helpers.paths import ROOT

UPSTREAM = ROOT / "tests" / "data" / "foxglove_schemas"
FOXGLOVE_TOPICS = {
    "/events": "Log",
    "/pose": "PoseInFrame",
    "/tf": "FrameTransforms",
    "/vehicle/location": "LocationFix",
}
T0 = 1_700_000_000_000_000_000


def _upstream(name: str) -> dict[str, Any]:
    return json.loads((UPSTREAM / f"{name}.json").read_text())


def _without_comments(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _without_comments(v) for k, v in value.items() if k != "$comment"}
    if isinstance(value, list):
        return [_without_comments(v) for v in value]
    return value


@pytest.mark.parametrize("topic", sorted(FOXGLOVE_TOPICS))
def test_embedded_schema_equals_upstreams(topic: str) -> None:
    spec = TOPICS[topic]
    upstream = _upstream(FOXGLOVE_TOPICS[topic])
    assert spec.schema_name == upstream["title"]
    assert json.loads(spec.schema_bytes()) == _without_comments(upstream)


def _gpi_frame(lat_e7: int, lon_e7: int, alt_mm: int, v_cm: tuple[int, int, int], hdg_cdeg: int) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = mavlink2.MAVLink_global_position_int_message(1234, lat_e7, lon_e7, alt_mm, 5000, *v_cm, hdg_cdeg)
    return bytes(msg.pack(mav))


def _flight(tmp_path: Path) -> Path:
    rec = Recorder(tmp_path / "f.mcap", {"run": {"plan": "t"}})
    frame = _gpi_frame(473977420, 85455940, 488_123, (150, -250, 30), 9000)
    for i in range(5):
        ns = T0 + i * 100_000_000
        rec.write("/control/error", ns, {"t_s": i * 0.1, "position_m": [0.0] * 3, "velocity_mps": [0.0] * 3})
        rec.pose(ns, [1.0, 2.0, -3.0], [1.0, 0.0, 0.0, 0.0])
        rec.event(ns, "info", f"event {i}")
        rec.mavlink("in", ns, frame, 33, 1, 1, i, name="GLOBAL_POSITION_INT")
    rec.finish({"outcome": "landed"})
    return tmp_path / "f.mcap"


def test_logged_foxglove_messages_validate_against_upstreams_schemas(tmp_path: Path) -> None:
    log = read_log(_flight(tmp_path))
    for topic, name in FOXGLOVE_TOPICS.items():
        validator = jsonschema.Draft7Validator(_upstream(name))
        msgs = log.messages(topic)
        assert len(msgs) == 5, topic
        for m in msgs:
            errors = [e.message for e in validator.iter_errors(m)]
            assert errors == [], (topic, errors)
    # a message missing a required field fails: the check has teeth
    bad = dict(log.messages("/vehicle/location")[0])
    del bad["position_covariance_type"]
    assert not jsonschema.Draft7Validator(_upstream("LocationFix")).is_valid(bad)


def test_location_fix_is_written_at_most_every_100_ms_of_log_time(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "f.mcap", {"run": {"plan": "t"}})
    frame = _gpi_frame(473977420, 85455940, 488_123, (0, 0, 0), 0)
    for i in range(50):  # 50 Hz for 1 s
        rec.mavlink("in", T0 + i * 20_000_000, frame, 33, 1, 1, i, name="GLOBAL_POSITION_INT")
    rec.finish({})
    log = read_log(tmp_path / "f.mcap")
    assert log.count("/mavlink/in") == 50  # every raw frame is kept
    ns = log.topics["/vehicle/location"].log_time_ns
    assert len(ns) == 10 and int(ns[0]) == T0 and set(np.diff(ns).tolist()) == {100_000_000}


def test_location_fix_carries_global_position_int(tmp_path: Path) -> None:
    fix = read_log(_flight(tmp_path)).messages("/vehicle/location")[0]
    assert fix["latitude"] == pytest.approx(47.3977420, abs=1e-9)
    assert fix["longitude"] == pytest.approx(8.5455940, abs=1e-9)
    assert fix["altitude"] == pytest.approx(488.123)
    # NED cm/s (north 1.5, east -2.5, down 0.3) -> ENU m/s
    assert [fix["velocity"][k] for k in "xyz"] == pytest.approx([-2.5, 1.5, -0.3])
    assert fix["heading"] == pytest.approx(math.pi / 2)
    assert fix["t_s"] == pytest.approx(0.0)


def test_location_fix_restores_truncated_payload_zeros_and_ignores_other_frames() -> None:
    # MAVLink 2 drops trailing zero bytes: hdg 0, vz 0 ... make the payload shorter on the wire
    frame = _gpi_frame(473977420, 85455940, 488_123, (0, 0, 0), 0)
    assert frame[1] < 28  # the payload really was truncated
    fix = location_fix(frame, {"sec": 0, "nsec": 0})
    assert fix is not None
    assert fix["heading"] == 0.0 and fix["velocity"] == {"x": 0.0, "y": 0.0, "z": -0.0}
    assert fix["latitude"] == pytest.approx(47.3977420)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = bytes(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav))
    assert location_fix(hb, {"sec": 0, "nsec": 0}) is None
    assert location_fix(b"\xfd\x01", {"sec": 0, "nsec": 0}) is None


def _rotate(q_xyzw: tuple[float, ...], v: list[float]) -> np.ndarray:
    x, y, z, w = q_xyzw
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    return r @ np.array(v)


def test_tf_roots_ned_in_a_z_up_enu_frame(tmp_path: Path) -> None:
    tf = read_log(_flight(tmp_path)).messages("/tf")[0]["transforms"]
    root = tf[0]
    assert (root["parent_frame_id"], root["child_frame_id"]) == (ROOT_FRAME, WORLD_FRAME)
    q = tuple(root["rotation"][k] for k in "xyzw")
    assert q == pytest.approx(Q_ENU_NED_XYZW)
    # north -> +y (ENU north), east -> +x, down -> -z: the 3D panel's z is up
    assert _rotate(q, [1, 0, 0]) == pytest.approx([0, 1, 0], abs=1e-12)
    assert _rotate(q, [0, 1, 0]) == pytest.approx([1, 0, 0], abs=1e-12)
    assert _rotate(q, [0, 0, 1]) == pytest.approx([0, 0, -1], abs=1e-12)
    assert tf[1]["parent_frame_id"] == WORLD_FRAME
