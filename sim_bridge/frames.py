"""PURE frame conventions of sim_bridge: world = local NED (z down), body = FRD, quaternions [w, x, y, z]
rotating FRD vectors into NED (docs/px4.md). The only place sim_bridge converts frames (the compiled
kernels in kernels.py spell the same formulas out scalar by scalar)."""

from __future__ import annotations

import math

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]


def rotate_frd_to_ned(q: Quat, v: Vec3) -> Vec3:
    """R(q) v for a unit quaternion q = [w, x, y, z]."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 q_vec x v ; v' = v + w t + q_vec x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx))


def rotate_ned_to_frd(q: Quat, v: Vec3) -> Vec3:
    """R(q)^T v: a NED vector in the body frame."""
    return rotate_frd_to_ned(qconj(q), v)


def qconj(q: Quat) -> Quat:
    return q[0], -q[1], -q[2], -q[3]


def yaw_of(q: Quat) -> float:
    """Heading [rad] of the FRD body in NED (ZYX Euler yaw)."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def euler_of(q: Quat) -> Vec3:
    """ZYX Euler angles (roll, pitch, yaw) [rad]."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    return roll, pitch, yaw_of(q)


def quat_of_yaw(yaw_rad: float) -> Quat:
    """The level attitude with heading yaw_rad."""
    return math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2)


def quat_from_rot(
    r00: float, r01: float, r02: float, r10: float, r11: float, r12: float, r20: float, r21: float, r22: float
) -> Quat:
    """The unit quaternion of a rotation matrix (rows r0., r1., r2.), Shepperd's branch choice."""
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 0.5 / math.sqrt(tr + 1.0)
        return 0.25 / s, (r21 - r12) * s, (r02 - r20) * s, (r10 - r01) * s
    if r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        return (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    if r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        return (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
    return (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s


def rotate_yaw(yaw_rad: float, v: Vec3) -> Vec3:
    """v rotated about the down axis by yaw_rad (a heading-frame vector into NED)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]


def qmul(a: Quat, b: Quat) -> Quat:
    """Hamilton product a * b (rotate by b, then by a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_of_rotvec(v: Vec3) -> Quat:
    """The rotation by |v| [rad] about the axis v (here: a NED vector)."""
    vx, vy, vz = v
    angle = math.sqrt(vx * vx + vy * vy + vz * vz)
    if angle < 1e-12:
        return 1.0, 0.0, 0.0, 0.0
    s = math.sin(0.5 * angle) / angle
    return math.cos(0.5 * angle), vx * s, vy * s, vz * s
