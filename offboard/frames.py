"""NED/FRD conventions and quaternion helpers: the only place frames are converted.

World frame = PX4 local NED (x north, y east, z down); body = FRD. Quaternions are scalar-first
[w, x, y, z] and rotate FRD vectors into NED (``q_ned_frd``), exactly as MAVLink's ATTITUDE_QUATERNION
and PX4 send them. ``R_ned_frd @ v_frd = v_ned``.
"""

from __future__ import annotations

import math

import numpy as np

Array = np.ndarray


def quat_normalize(q_wxyz: Array) -> Array:
    q = np.asarray(q_wxyz, dtype=float)
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    q = q / n
    return q if q[0] >= 0.0 else -q


def quat_mul(a_wxyz: Array, b_wxyz: Array) -> Array:
    """Hamilton product a * b (apply b first, then a)."""
    aw, ax, ay, az = (float(c) for c in a_wxyz)
    bw, bx, by, bz = (float(c) for c in b_wxyz)
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_conj(q_wxyz: Array) -> Array:
    q = np.asarray(q_wxyz, dtype=float)
    return np.array([q[0], -q[1], -q[2], -q[3]])


def R_ned_frd_from_quat(q_ned_frd: Array) -> Array:
    w, x, y, z = (float(c) for c in quat_normalize(q_ned_frd))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_from_R(R_ned_frd: Array) -> Array:
    R = np.asarray(R_ned_frd, dtype=float)
    tr = float(R[0, 0] + R[1, 1] + R[2, 2])
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    return quat_normalize(np.array(q))


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Array:
    """ZYX (yaw, then pitch, then roll) Tait-Bryan angles -> q_ned_frd."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return quat_normalize(
        np.array(
            [
                cr * cp * cy + sr * sp * sy,
                sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy,
            ]
        )
    )


def euler_from_quat(q_ned_frd: Array) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians, ZYX convention, yaw 0 = north, positive towards east."""
    w, x, y, z = (float(c) for c in quat_normalize(q_ned_frd))
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def tilt_rad(q_ned_frd: Array) -> float:
    """Angle between body z (down) and NED z (down)."""
    R = R_ned_frd_from_quat(q_ned_frd)
    return math.acos(max(-1.0, min(1.0, float(R[2, 2]))))


def frd_to_ned(q_ned_frd: Array, v_frd: Array) -> Array:
    return R_ned_frd_from_quat(q_ned_frd) @ np.asarray(v_frd, dtype=float)


def ned_to_frd(q_ned_frd: Array, v_ned: Array) -> Array:
    return R_ned_frd_from_quat(q_ned_frd).T @ np.asarray(v_ned, dtype=float)


# --- geodetic -> local NED ----------------------------------------------------------------------------------

EARTH_RADIUS_M = 6_371_000.0  # PX4's CONSTANTS_RADIUS_OF_EARTH (its map projection's sphere)


def geodetic_to_ned(
    lat_deg: float, lon_deg: float, alt_m: float, lat0_deg: float, lon0_deg: float, alt0_m: float
) -> Array:
    """A point's NED position (m) relative to an origin, as PX4 maps its local frame onto the globe:
    the azimuthal equidistant projection on a sphere of radius 6371 km about the origin (PX4's
    ``MapProjection::project``, which EKF2 uses between LOCAL_POSITION_NED and GLOBAL_POSITION_INT), and
    down = origin altitude - altitude (both AMSL). The angular distance is taken with the haversine
    form, which keeps millimetres near the origin where ``acos`` of a cosine close to 1 does not."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    lat0, lon0 = math.radians(lat0_deg), math.radians(lon0_deg)
    d_lon = lon - lon0
    h = math.sin(0.5 * (lat - lat0)) ** 2 + math.cos(lat0) * math.cos(lat) * math.sin(0.5 * d_lon) ** 2
    c = 2.0 * math.asin(min(1.0, math.sqrt(h)))  # angular distance from the origin, rad
    k = c / math.sin(c) if c > 1e-12 else 1.0
    north = k * (math.cos(lat0) * math.sin(lat) - math.sin(lat0) * math.cos(lat) * math.cos(d_lon))
    east = k * math.cos(lat) * math.sin(d_lon)
    return np.array([north * EARTH_RADIUS_M, east * EARTH_RADIUS_M, alt0_m - alt_m])
