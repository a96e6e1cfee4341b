"""The log's topics and their JSON Schemas (the file format: Contract 4 in docs/architecture.md).

Every message is one JSON object. Our own topics carry ``t_s`` (flight time in seconds on the vehicle
clock) besides the fields below. The Foxglove topics use Foxglove's published JSON Schemas
(``foxglove.Log``, ``foxglove.PoseInFrame``, ``foxglove.FrameTransforms``, ``foxglove.LocationFix``) so
its Log, 3D, Map and Plot panels read them with no setup; they carry ``t_s`` as an extra property, which
those schemas allow. ``/tf`` roots the frames in a z-up ``enu`` frame above ``ned`` (docs/vehicle.md).

Non-finite floats (NaN, inf) are not JSON: the recorder writes them as ``null``.
"""

from __future__ import annotations

import json
import math
import struct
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


# --- Foxglove's published schemas (github.com/foxglove/foxglove-sdk, schemas/jsonschema/) ----------------
# Equal to upstream's files apart from their generator's "$comment": tests/data/foxglove_schemas/ holds
# the copies (with their commit and licence); tests/integration/recording/test_foxglove_schemas.py
# compares them.


def _time(description: str) -> dict[str, Any]:
    return {
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
        },
        "description": description,
    }


def _object(title: str, description: str, fields: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """A Foxglove object type: every field required (as upstream generates them)."""
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": fields,
        "required": list(fields),
    }


def _vector3(description: str) -> dict[str, Any]:
    return _object(
        "foxglove.Vector3",
        description,
        {axis: _described(NUMBER, f"{axis} component") for axis in "xyz"},
    )


def _quaternion(description: str) -> dict[str, Any]:
    return _object("foxglove.Quaternion", description, {c: _described(NUMBER, f"{c} value") for c in "xyzw"})


def _enum(title: str, description: str, values: list[tuple[str, str]]) -> dict[str, Any]:
    return {
        "title": title,
        "description": description,
        "oneOf": [{"title": name, "const": i, "description": text} for i, (name, text) in enumerate(values)],
    }


FOXGLOVE_LOG: dict[str, Any] = _object(
    "foxglove.Log",
    "A log message",
    {
        "timestamp": _time("Timestamp of log message"),
        "level": _enum(
            "foxglove.LogLevel",
            "Log level",
            [
                (n, f"{n.capitalize()} log level")
                for n in ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL")
            ],
        ),
        "message": _described(STRING, "Log message"),
        "name": _described(STRING, "Process or node name"),
        "file": _described(STRING, "Filename"),
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
)

FOXGLOVE_POSE_IN_FRAME: dict[str, Any] = _object(
    "foxglove.PoseInFrame",
    "A timestamped pose for an object or reference frame in 3D space",
    {
        "timestamp": _time("Timestamp of pose"),
        "frame_id": _described(STRING, "Frame of reference for pose position and orientation"),
        "pose": _object(
            "foxglove.Pose",
            "Pose in 3D space",
            {
                "position": _vector3("Point denoting position in 3D space"),
                "orientation": _quaternion("Quaternion denoting orientation in 3D space"),
            },
        ),
    },
)

_FRAME_TRANSFORM_TEXT = (
    "A transform between two reference frames in 3D space. The transform defines the position and "
    "orientation of a child frame within a parent frame. Translation moves the origin of the child frame "
    "relative to the parent origin. The rotation changes the orientation of the child frame around its "
    "origin.\n\nExamples:\n\n- With translation (x=1, y=0, z=0) and identity rotation (x=0, y=0, z=0, "
    "w=1), a point at (x=0, y=0, z=0) in the child frame maps to (x=1, y=0, z=0) in the parent frame.\n\n"
    "- With translation (x=1, y=2, z=0) and a 90-degree rotation around the z-axis (x=0, y=0, z=0.707, "
    "w=0.707), a point at (x=1, y=0, z=0) in the child frame maps to (x=-1, y=3, z=0) in the parent frame."
)

FOXGLOVE_FRAME_TRANSFORMS: dict[str, Any] = _object(
    "foxglove.FrameTransforms",
    "An array of FrameTransform messages",
    {
        "transforms": {
            "type": "array",
            "items": _object(
                "foxglove.FrameTransform",
                _FRAME_TRANSFORM_TEXT,
                {
                    "timestamp": _time("Timestamp of transform"),
                    "parent_frame_id": _described(STRING, "Name of the parent frame"),
                    "child_frame_id": _described(STRING, "Name of the child frame"),
                    "translation": _vector3(
                        "Translation component of the transform, representing the position of the child "
                        "frame's origin in the parent frame."
                    ),
                    "rotation": _quaternion(
                        "Rotation component of the transform, representing the orientation of the child "
                        "frame in the parent frame"
                    ),
                },
            ),
            "description": "Array of transforms",
        }
    },
)

_LOCATION_FIX = _object(
    "foxglove.LocationFix",
    "A navigation satellite fix for any Global Navigation Satellite System",
    {
        "timestamp": _time("Timestamp of the message"),
        "frame_id": _described(
            STRING, "Frame for the sensor. Latitude and longitude readings are at the origin of the frame."
        ),
        "latitude": _described(NUMBER, "Latitude in degrees"),
        "longitude": _described(NUMBER, "Longitude in degrees"),
        "altitude": _described(NUMBER, "Altitude in meters"),
        "position_covariance": {
            "type": "array",
            "items": NUMBER,
            "minItems": 9,
            "maxItems": 9,
            "description": "Position covariance (m^2) defined relative to a tangential plane through the "
            "reported position. The components are East, North, and Up (ENU), in row-major order.",
        },
        "position_covariance_type": _enum(
            "foxglove.PositionCovarianceType",
            "If `position_covariance` is available, `position_covariance_type` must be set to indicate the "
            "type of covariance.",
            [
                ("UNKNOWN", "Unknown position covariance type"),
                ("APPROXIMATED", "Position covariance is approximated"),
                ("DIAGONAL_KNOWN", "Position covariance is per-axis, so put it along the diagonal"),
                ("KNOWN", "Position covariance of the fix is known"),
            ],
        ),
        "heading": _described(NUMBER, "Heading (yaw angle), in radians, measured clockwise from north"),
        "velocity": _vector3("Velocity in local East-North-Up (ENU) frame in m/s"),
        "color": _object(
            "foxglove.Color",
            "Color used to visualize the location",
            {
                c: _described(NUMBER, f"{name} value between 0 and 1")
                for c, name in zip("rgba", ("Red", "Green", "Blue", "Alpha"), strict=True)
            },
        ),
        "metadata": {
            "type": "array",
            "items": _object(
                "foxglove.KeyValuePair",
                "A key with its associated value",
                {"key": _described(STRING, "Key"), "value": _described(STRING, "Value")},
            ),
            "description": "Additional user-provided metadata associated with the location fix. Keys must "
            "be unique.",
        },
    },
)
# Only the first seven are required upstream.
FOXGLOVE_LOCATION_FIX: dict[str, Any] = {**_LOCATION_FIX, "required": _LOCATION_FIX["required"][:7]}

# Log levels as the recorder API names them -> foxglove.LogLevel values.
LOG_LEVELS: dict[str, int] = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
LEVEL_NAMES: dict[int, str] = {v: k for k, v in LOG_LEVELS.items()} | {0: "unknown"}

WORLD_FRAME = "ned"
BODY_FRAME = "base_link_frd"
# A z-up root above "ned", so that Foxglove's 3D panel (which draws z up) does not show the flight upside
# down: "enu" (x east, y north, z up) -> "ned" is the fixed rotation by 180 deg about (x + y)/sqrt(2),
# which maps north to y, east to x and down to -z. Every /tf message carries it beside the body's pose.
ROOT_FRAME = "enu"
_SQRT_HALF = math.sqrt(0.5)
Q_ENU_NED_XYZW = (_SQRT_HALF, _SQRT_HALF, 0.0, 0.0)


def root_transform(stamp: dict[str, int]) -> dict[str, Any]:
    """The fixed ``enu -> ned`` entry of a foxglove.FrameTransforms message."""
    x, y, z, w = Q_ENU_NED_XYZW
    return {
        "timestamp": stamp,
        "parent_frame_id": ROOT_FRAME,
        "child_frame_id": WORLD_FRAME,
        "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
        "rotation": {"x": x, "y": y, "z": z, "w": w},
    }


GLOBAL_POSITION_INT_ID = 33
# /vehicle/location at most this often (log time): a map needs no 50 Hz (PX4's GLOBAL_POSITION_INT rate),
# and every message costs the writer thread ~15 us next to the control loop
LOCATION_FIX_INTERVAL_NS = 100_000_000
_GPI = struct.Struct("<IiiiihhhH")  # time_boot_ms, lat, lon, alt, relative_alt, vx, vy, vz, hdg (wire order)


def mavlink_payload(frame: bytes) -> tuple[int, bytes] | None:
    """(msgid, payload) of one whole MAVLink 1 or 2 frame; None when it is not one. MAVLink 2 drops a
    payload's trailing zero bytes on the wire; they are restored by the caller's fixed-size unpack."""
    if len(frame) >= 8 and frame[0] == 0xFE:
        n = frame[1]
        return frame[5], frame[6 : 6 + n]
    if len(frame) >= 12 and frame[0] == 0xFD:
        n = frame[1]
        return frame[7] | frame[8] << 8 | frame[9] << 16, frame[10 : 10 + n]
    return None


def location_fix(frame: bytes, stamp: dict[str, int]) -> dict[str, Any] | None:
    """A foxglove.LocationFix (Foxglove's Map panel) from one GLOBAL_POSITION_INT frame; None for any
    other frame. Altitude is AMSL as PX4 sends it; velocity goes NED -> ENU; no covariance is known."""
    parsed = mavlink_payload(frame)
    if parsed is None or parsed[0] != GLOBAL_POSITION_INT_ID:
        return None
    payload = parsed[1][: _GPI.size].ljust(_GPI.size, b"\0")
    _, lat, lon, alt_mm, _, vn, ve, vd, hdg_cdeg = _GPI.unpack(payload)
    msg: dict[str, Any] = {
        "timestamp": stamp,
        "frame_id": BODY_FRAME,
        "latitude": lat * 1e-7,
        "longitude": lon * 1e-7,
        "altitude": alt_mm * 1e-3,
        "position_covariance": [0.0] * 9,
        "position_covariance_type": 0,
        "velocity": {"x": ve * 0.01, "y": vn * 0.01, "z": -vd * 0.01},
    }
    if hdg_cdeg != 0xFFFF:
        msg["heading"] = math.radians(hdg_cdeg * 0.01)
    return msg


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
        "/wind",
        "offboard.Wind",
        _own(
            "offboard.Wind",
            "the wind played on PX4 SIH (offboard/px4wind.py), at the player's rate: commanded, echoed "
            "by PX4, and felt (from the ground truth's motion: valid in the air only). *_from_ne_mps: "
            "SIH_WIND_N/E, the direction the wind blows FROM",
            {
                "schedule_t_s": _described(NUMBER, "time on the wind schedule (0 = the player's start), s"),
                "commanded_from_ne_mps": vec(2, "SIH_WIND_N, SIH_WIND_E commanded now, m/s"),
                "air_ned_mps": vec(3, "the commanded air velocity over ground (the opposite), m/s"),
                "echoed_from_ne_mps": vec(
                    2, "the last values PX4 echoed (PARAM_VALUE), m/s; null until both"
                ),
                "felt_from_ne_mps": vec(2, "the wind the vehicle felt (FROM), m/s; null until known"),
                "felt_force_ne_n": vec(2, "the external horizontal force on the vehicle (drag), N"),
                "sets": _described(INTEGER, "PARAM_SETs sent so far"),
                "echoes": _described(INTEGER, "PARAM_VALUE echoes of them so far"),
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
    TopicSpec(
        "/vehicle/parameters",
        "offboard.VehicleParameters",
        _own(
            "offboard.VehicleParameters",
            "the vehicle's parameters, read once at connect (PARAM_REQUEST_LIST, then PARAM_REQUEST_READ "
            "for the indices that did not come)",
            {
                "values": {
                    "type": "object",
                    "additionalProperties": NUMBER,
                    "description": "name -> value (integer parameters as integers)",
                },
                "count": _described(INTEGER, "how many parameters the vehicle said it has (param_count)"),
                "complete": _described(BOOLEAN, "every index 0..count-1 arrived"),
                "missing_indices": {"type": "array", "items": INTEGER},
                "requests": _described(INTEGER, "requests sent (the list, then reads of missing indices)"),
                "duration_s": _described(NUMBER, "wall time the read took, s"),
            },
        ),
    ),
    TopicSpec("/vehicle/location", "foxglove.LocationFix", FOXGLOVE_LOCATION_FIX),
    TopicSpec("/events", "foxglove.Log", FOXGLOVE_LOG),
    TopicSpec("/pose", "foxglove.PoseInFrame", FOXGLOVE_POSE_IN_FRAME),
    TopicSpec("/tf", "foxglove.FrameTransforms", FOXGLOVE_FRAME_TRANSFORMS),
)

TOPICS: dict[str, TopicSpec] = {spec.topic: spec for spec in SPECS}


def generic_spec(topic: str) -> TopicSpec:
    """Schema for a topic not in the list: any JSON object (still self-describing for Foxglove)."""
    return TopicSpec(topic, "offboard.Any", {"title": "offboard.Any", "type": "object"})
