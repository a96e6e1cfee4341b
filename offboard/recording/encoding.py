"""What the flight recorder writes, as bytes and dicts: compact JSON with non-finite numbers as null, the
metadata string maps, and the messages built from the writer's queued tuples (events, raw MAVLink frames,
pose and tf), in the schemas of topics.py (Contract 4, docs/architecture.md). No files, no threads.
"""

from __future__ import annotations

import base64
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from offboard.recording.topics import BODY_FRAME, LOG_LEVELS, WORLD_FRAME, root_transform


def sanitize(value: Any) -> Any:
    """Replace non-finite floats by None, recursively (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: sanitize(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [sanitize(v) for v in value]
    return value


def _json_default(value: Any) -> Any:
    # numpy arrays and scalars without importing numpy: anything with tolist()/item().
    tolist = getattr(value, "tolist", None)
    if tolist is not None:
        return tolist()
    item = getattr(value, "item", None)
    if item is not None:
        return item()
    if isinstance(value, bytes):
        return base64.b64encode(value).decode()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot log a {type(value).__name__}")


_ENCODER = json.JSONEncoder(separators=(",", ":"), default=_json_default)


def encode_json(msg: Any) -> bytes:
    """Compact JSON; NaN/inf become null."""
    text = _ENCODER.encode(msg)
    if "NaN" in text or "Infinity" in text:
        text = json.dumps(sanitize(json.loads(text)), separators=(",", ":"), allow_nan=False)
    return text.encode()


def as_str_map(values: Mapping[str, Any]) -> dict[str, str]:
    """A metadata record: MCAP metadata maps strings to strings; non-strings become JSON."""
    out: dict[str, str] = {}
    for key, value in values.items():
        if isinstance(value, str):
            out[str(key)] = value
        elif isinstance(value, bool | int | float) or value is None:
            out[str(key)] = json.dumps(sanitize(value))
        else:
            out[str(key)] = encode_json(value).decode()
    return out


def stamp(log_time_ns: int) -> dict[str, int]:
    """A Foxglove ``Time`` (sec, nsec) of a log time in ns; before the epoch is the epoch."""
    return {"sec": max(log_time_ns, 0) // 1_000_000_000, "nsec": max(log_time_ns, 0) % 1_000_000_000}


def event_message(log_time_ns: int, level: str, text: str, t_s: float) -> dict[str, Any]:
    """An ``/events`` message: Foxglove's ``foxglove.Log`` plus our flight time ``t_s``."""
    return {
        "timestamp": stamp(log_time_ns),
        "level": LOG_LEVELS.get(str(level).lower(), 0),
        "message": text,
        "name": "offboard",
        "file": "",
        "line": 0,
        "t_s": t_s,
    }


def mavlink_message(
    raw: bytes, msgid: int, sysid: int, compid: int, seq: int, name: str, t_s: float
) -> dict[str, Any]:
    """A ``/mavlink/in`` or ``/mavlink/out`` message: one raw frame, base64, with its header fields."""
    return {
        "t_s": t_s,
        "msgid": int(msgid),
        "name": str(name),
        "sysid": int(sysid),
        "compid": int(compid),
        "seq": int(seq),
        "data_b64": base64.b64encode(raw).decode(),
    }


def pose_messages(
    p_ned_m: Sequence[float], q_ned_frd: Sequence[float], time: dict[str, int], t_s: float
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The ``/pose`` and ``/tf`` messages of one vehicle pose (Foxglove's PoseInFrame and FrameTransforms);
    ``q_ned_frd`` is ours, scalar first, ``time`` a Foxglove ``Time``."""
    position = {"x": p_ned_m[0], "y": p_ned_m[1], "z": p_ned_m[2]}
    orientation = {"x": q_ned_frd[1], "y": q_ned_frd[2], "z": q_ned_frd[3], "w": q_ned_frd[0]}
    pose = {
        "timestamp": time,
        "frame_id": WORLD_FRAME,
        "pose": {"position": position, "orientation": orientation},
        "t_s": t_s,
    }
    tf = {
        "transforms": [
            root_transform(time),  # the z-up root above "ned" (topics.py)
            {
                "timestamp": time,
                "parent_frame_id": WORLD_FRAME,
                "child_frame_id": BODY_FRAME,
                "translation": position,
                "rotation": orientation,
            },
        ],
        "t_s": t_s,
    }
    return pose, tf
