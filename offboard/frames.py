"""Frame conversions on the controller side: the only place offboard converts frames (pure).

World frame = PX4 local NED (x north, y east, z down), as LOCAL_POSITION_NED reports it. Attitudes are
passed through (normalised only) (scalar-first [w, x, y, z], NED <- FRD, as MAVLink sends them); the one
conversion the client needs is from the globe to that local frame, for the ground truth PX4 SIH sends as
latitude, longitude and altitude (transport/truth.py).
"""

from __future__ import annotations

import math

import numpy as np

Array = np.ndarray


def quat_normalize(q_wxyz: Array) -> Array:
    """A unit quaternion (scalar first, w >= 0); the identity for a zero or non-finite one."""
    q = np.asarray(q_wxyz, dtype=float)
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    q = q / n
    return q if q[0] >= 0.0 else -q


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
