"""The log's topics and their JSON Schemas (the file format: Contract 4 in docs/architecture.md).

Every message is one JSON object. Our own topics carry ``t_s`` (flight time in seconds on the vehicle
clock) besides the fields below. The three Foxglove topics use Foxglove's published JSON Schemas
(``foxglove.Log``, ``foxglove.PoseInFrame``, ``foxglove.FrameTransforms``) so its Log, 3D and
Plot panels read them with no setup; they carry ``t_s`` as an extra property, which those schemas allow.

Non-finite floats (NaN, inf) are not JSON: the recorder writes them as ``null``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

# --- field type shorthands ------------------------------------------------------------------------------

NUMBER: dict[str, Any] = {"type": "number"}
NULLABLE_NUMBER: dict[str, Any] = {"type": ["number", "null"]}
INTEGER: dict[str, Any] = {"type": "integer"}
BOOLEAN: dict[str, Any] = {"type": "boolean"}
STRING: dict[str, Any] = {"type": "string"}


def vec(n: int | None, description: str = "") -> dict[str, Any]:
    """An array of numbers (``null`` for non-finite), of fixed length ``n`` when given."""
    out: dict[str, Any] = {"type": "array", "items": NULLABLE_NUMBER}
    if n is not None:
        out["minItems"] = n
        out["maxItems"] = n
    if description:
        out["description"] = description
    return out


def _described(base: dict[str, Any], description: str) -> dict[str, Any]:
    return {**base, "description": description}


@dataclass(frozen=True)
class TopicSpec:
    topic: str
    schema_name: str
    schema: dict[str, Any]

    def schema_bytes(self) -> bytes:
        return json.dumps(self.schema, separators=(",", ":")).encode()


def _own(
    name: str, description: str, fields: dict[str, dict[str, Any]], optional: tuple[str, ...] = ()
) -> dict[str, Any]:
    """An own JSON Schema: every field required except those named in ``optional``."""
    props = {"t_s": _described(NUMBER, "flight time on the vehicle clock, s"), **fields}
    return {
        "title": name,
        "description": description,
        "type": "object",
        "properties": props,
        "required": [k for k in props if k not in optional],
    }


# --- Foxglove's published schemas (github.com/foxglove/schemas, jsonschema/) ---------------------------

_TIME: dict[str, Any] = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
_VECTOR3: dict[str, Any] = {
    "title": "foxglove.Vector3",
    "type": "object",
    "properties": {"x": NUMBER, "y": NUMBER, "z": NUMBER},
}
_QUATERNION: dict[str, Any] = {
    "title": "foxglove.Quaternion",
    "type": "object",
    "properties": {"x": NUMBER, "y": NUMBER, "z": NUMBER, "w": NUMBER},
}

FOXGLOVE_LOG: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME, "description": "Timestamp of log message"},
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [
                {"title": "UNKNOWN", "const": 0},
                {"title": "DEBUG", "const": 1},
                {"title": "INFO", "const": 2},
                {"title": "WARNING", "const": 3},
                {"title": "ERROR", "const": 4},
                {"title": "FATAL", "const": 5},
            ],
        },
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
}

FOXGLOVE_POSE_IN_FRAME: dict[str, Any] = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME, "description": "Timestamp of pose"},
        "frame_id": {"type": "string", "description": "Frame of reference for pose position and orientation"},
        "pose": {
            "title": "foxglove.Pose",
            "description": "Pose in 3D space",
            "type": "object",
            "properties": {"position": _VECTOR3, "orientation": _QUATERNION},
        },
    },
}

FOXGLOVE_FRAME_TRANSFORMS: dict[str, Any] = {
    "title": "foxglove.FrameTransforms",
    "description": "An array of FrameTransform messages",
    "type": "object",
    "properties": {
        "transforms": {
            "type": "array",
            "description": "Array of transforms",
            "items": {
                "title": "foxglove.FrameTransform",
                "description": "A transform between two reference frames in 3D space",
                "type": "object",
                "properties": {
                    "timestamp": {**_TIME, "description": "Timestamp of transform"},
                    "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
                    "child_frame_id": {"type": "string", "description": "Name of the child frame"},
                    "translation": _VECTOR3,
                    "rotation": _QUATERNION,
                },
            },
        }
    },
}

# Log levels as the recorder API names them -> foxglove.LogLevel values.
LOG_LEVELS: dict[str, int] = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
LEVEL_NAMES: dict[int, str] = {v: k for k, v in LOG_LEVELS.items()} | {0: "unknown"}

WORLD_FRAME = "ned"
BODY_FRAME = "base_link_frd"

_MAVLINK_FIELDS = {
    "msgid": INTEGER,
    "name": _described(STRING, "message name, empty when the sender did not give it"),
    "sysid": INTEGER,
    "compid": INTEGER,
    "seq": _described(INTEGER, "MAVLink packet sequence number (0-255, per sysid/compid)"),
    "data_b64": _described(STRING, "the whole frame as it went over the wire, base64"),
}

SPECS: tuple[TopicSpec, ...] = (
    TopicSpec(
        "/vehicle/local_position",
        "offboard.LocalPosition",
        _own(
            "offboard.LocalPosition",
            "LOCAL_POSITION_NED as received",
            {
                "time_boot_ms": INTEGER,
                "position_ned_m": vec(3, "NED position, m"),
                "velocity_ned_mps": vec(3, "NED velocity, m/s"),
            },
        ),
    ),
    TopicSpec(
        "/vehicle/attitude",
        "offboard.Attitude",
        _own("offboard.Attitude", "attitude, NED <- FRD", {"q_ned_frd": vec(4, "[w, x, y, z]")}),
    ),
    TopicSpec(
        "/vehicle/status",
        "offboard.VehicleStatus",
        _own(
            "offboard.VehicleStatus",
            "heartbeat / extended state / battery",
            {
                "armed": BOOLEAN,
                "mode": _described(STRING, "PX4 mode name, e.g. OFFBOARD"),
                "landed_state": INTEGER,
                "battery_v": NULLABLE_NUMBER,
                "battery_remaining": NULLABLE_NUMBER,
            },
        ),
    ),
    TopicSpec(
        "/vehicle/ground_truth",
        "offboard.GroundTruth",
        _own(
            "offboard.GroundTruth",
            "the simulator's true state (PX4 SIH HIL_STATE_QUATERNION), stamped on arrival",
            {
                "position_ned_m": vec(
                    3,
                    "NED position, m, about EKF2's local origin (GPS_GLOBAL_ORIGIN); null until it is known",
                ),
                "velocity_ned_mps": vec(3, "NED velocity, m/s"),
                "q_ned_frd": vec(4, "[w, x, y, z]"),
                "lat_deg": NUMBER,
                "lon_deg": NUMBER,
                "alt_m": _described(NUMBER, "altitude AMSL, m"),
            },
        ),
    ),
    TopicSpec(
        "/reference",
        "offboard.Reference",
        _own(
            "offboard.Reference",
            "reference trajectory sample",
            {
                "position_ned_m": vec(3),
                "velocity_ned_mps": vec(3),
                "acceleration_ned_mps2": vec(3),
            },
        ),
    ),
    TopicSpec(
        "/setpoint",
        "offboard.Setpoint",
        _own(
            "offboard.Setpoint",
            "SET_POSITION_TARGET_LOCAL_NED exactly as sent",
            {
                "type_mask": INTEGER,
                "frame": INTEGER,
                "acceleration_ned_mps2": vec(3, "gravity excluded"),
                "position_ned_m": vec(3, "only when sent (type_mask 3072: PX4's position controller)"),
                "velocity_ned_mps": vec(3, "only when sent (type_mask 3072)"),
            },
            optional=("position_ned_m", "velocity_ned_mps"),
        ),
    ),
    TopicSpec(
        "/control/error",
        "offboard.TrackingError",
        _own(
            "offboard.TrackingError",
            "p - p_d and v - v_d",
            {"position_m": vec(3), "velocity_mps": vec(3)},
        ),
    ),
    TopicSpec(
        "/control/envelope",
        "offboard.Envelope",
        _own(
            "offboard.Envelope",
            "prescribed-performance bounds on [e_p, e_v]",
            {"lower": vec(6), "upper": vec(6), "margin": NULLABLE_NUMBER, "inside": BOOLEAN},
        ),
    ),
    TopicSpec(
        "/control/usde",
        "offboard.Usde",
        _own("offboard.Usde", "unknown-dynamics estimate", {"delta_hat_mps2": vec(3)}),
    ),
    TopicSpec(
        "/control/critic",
        "offboard.Critic",
        _own(
            "offboard.Critic",
            "critic weights and the optimal term",
            {
                "weights": vec(None),
                "lambda_min_N": NULLABLE_NUMBER,
                "u_d_mps2": vec(3),
                "u_star_mps2": vec(3),
                "saturated": BOOLEAN,
                "clip_count": INTEGER,
            },
        ),
    ),
    TopicSpec(
        "/loop/timing",
        "offboard.LoopTiming",
        _own(
            "offboard.LoopTiming",
            "control loop timing",
            {"dt_s": NUMBER, "compute_s": NUMBER, "missed": INTEGER},
        ),
    ),
    TopicSpec(
        "/flight/phase",
        "offboard.FlightPhase",
        _own("offboard.FlightPhase", "flight machine phase", {"phase": STRING}),
    ),
    TopicSpec(
        "/mavlink/in",
        "offboard.MavlinkFrame",
        _own("offboard.MavlinkFrame", "a raw MAVLink frame", _MAVLINK_FIELDS),
    ),
    TopicSpec(
        "/mavlink/out",
        "offboard.MavlinkFrame",
        _own("offboard.MavlinkFrame", "a raw MAVLink frame", _MAVLINK_FIELDS),
    ),
    TopicSpec("/events", "foxglove.Log", FOXGLOVE_LOG),
    TopicSpec("/pose", "foxglove.PoseInFrame", FOXGLOVE_POSE_IN_FRAME),
    TopicSpec("/tf", "foxglove.FrameTransforms", FOXGLOVE_FRAME_TRANSFORMS),
)

TOPICS: dict[str, TopicSpec] = {spec.topic: spec for spec in SPECS}


def generic_spec(topic: str) -> TopicSpec:
    """Schema for a topic not in the list: any JSON object (still self-describing for Foxglove)."""
    return TopicSpec(topic, "offboard.Any", {"title": "offboard.Any", "type": "object"})
