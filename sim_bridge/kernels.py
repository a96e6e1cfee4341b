"""PURE compiled inner loops (numba): the plant's 1 kHz integration, the attitude P and rate PID loops, the
mixer and the estimator stand-in, advanced together between two position-loop ticks.

Everything here works on flat float64 arrays whose layouts are the index constants below; the Python
classes own the arrays and expose named attributes over them (``plant.Plant``, ``autopilot.Autopilot``,
``simulation.Simulation``). The arithmetic is the pure-Python implementation it replaced, statement for
statement and in the same order, compiled without fastmath (no reassociation, no fused multiply-add), so
results agree with it to the last bit except where a libm function rounds differently.

All kernels live in this one file on purpose: numba's on-disk cache (``cache=True``) is invalidated when the
file of the cached function changes, not when a function it calls changes in another file. Each kernel has
an explicit signature, so it is compiled (or loaded from the cache) when this module is imported, never in
the middle of a flight. ``NUMBA_DISABLE_JIT=1`` runs the very same code as plain Python.
"""

from __future__ import annotations

import math

import numba
import numpy as np

G_MPS2 = 9.80665  # = params.G_MPS2 (kept literal: this module imports nothing of the package)

# ---------------------------------------------------------------- plant state x (float64)
X_P = 0  # position NED [m], 3
X_V = 3  # velocity NED [m/s], 3
X_Q = 6  # attitude quaternion NED <- FRD [w, x, y, z], 4
X_W = 10  # body rates FRD [rad/s], 3
X_ROT = 13  # rotor speeds [rad/s], 4
X_A = 17  # acceleration over the last step NED [m/s^2], 3
X_GND = 20  # on ground (1.0) or not (0.0)
X_CMD = 21  # commanded rotor speeds [rad/s], 4
X_WIND = 25  # air velocity over ground NED [m/s], 3
X_DIST = 28  # extra specific force NED [m/s^2], 3
X_SIZE = 31

# ---------------------------------------------------------------- plant parameters pp (float64)
PP_KF = 0  # thrust constant [N/(rad/s)^2]
PP_CQ = 1  # moment constant [m]
PP_M = 2  # mass [kg]
PP_DX = 3  # rotor |x| [m]
PP_DY = 4  # rotor |y| [m]
PP_C1 = 5  # linear drag per FRD axis [N/(m/s)], 3
PP_C2 = 8  # quadratic drag per FRD axis [N/(m/s)^2], 3
PP_I = 11  # ixx, iyy, izz [kg m^2], 3
PP_CROT = 14  # rotational damping [N m/(rad/s)]
PP_GZ = 15  # ground plane z NED [m]
PP_TAU_UP = 16  # motor spin-up time constant [s]
PP_TAU_DN = 17  # motor spin-down time constant [s]
PP_WMAX = 18  # top rotor speed [rad/s]
PP_HEALTH = 19  # per-motor health 0..1 (1 = working, 0 = failed: docs/faults.md motor=T:INDEX), 4
PP_SIZE = 23

# ---------------------------------------------------------------- inner-loop controller c (float64)
# inputs, written by Autopilot.sync_inner() before each kernel call
C_ARMED = 0
C_TERMINATED = 1
C_BODY_RATE = 2  # 1.0: body-rate offboard, the rate loop takes C_BR directly
C_BR = 3  # offboard body-rate setpoint [rad/s], 3
C_QSP = 6  # attitude setpoint [w, x, y, z], 4
C_YAWSPEED = 10  # yaw-rate feed-forward [rad/s]
C_THRUST = 11  # collective thrust setpoint 0..1
C_INTEG = 12  # 1.0: takeoff state lets the rate integrator run (flight, rampup)
# parameters, written by Autopilot._read_params()
C_ATT_P = 13  # MC_ROLL_P, MC_PITCH_P, MC_YAW_P, 3
C_YAW_W = 16  # MC_YAW_WEIGHT clamped to 0..1
C_RATE_MAX = 17  # [rad/s], 3
C_RATE_P = 20  # 3
C_RATE_I = 23  # 3
C_RATE_D = 26  # roll, pitch (yaw has none), 2
C_RATE_ILIM = 28  # 3
# state and outputs
C_Q = 31  # attitude the attitude loop last saw, 4
C_RATES = 35  # rates the rate loop last saw, 3
C_RATE_SP = 38  # 3
C_TORQUE = 41  # normalised torque setpoint, 3
C_MOTORS = 44  # motor commands 0..1, 4
C_RATE_INT = 48  # 3
C_ANGACC = 51  # filtered angular acceleration, 3
C_PREV_RATES = 54  # 3
# the collective thrust the attitude loop passed on to the rate loop (PX4: vehicle_rates_setpoint.thrust_body)
C_THRUST_RATE = 57
C_SIZE = 58

# ---------------------------------------------------------------- simulation ints si (int64)
SI_I = 0  # physics step index
SI_HEAD = 1  # estimator delay ring: index of the oldest snapshot
SI_COUNT = 2  # estimator delay ring: snapshots held
SI_NOISE = 3  # next unused index in the noise buffer
SI_EST_NEW = 4  # set when an estimate was produced (the caller clears it)
SI_STOPPED = 5  # 1: the kernel stopped at a position-loop tick (estimator part done, control not yet)
SI_BATCH = 6  # control events only at multiples of this many steps
SI_CYCLE = 7  # the schedule repeats every this many steps
SI_DELAY = 8  # estimator delay [steps]
SI_CAP = 9  # rows of the delay ring
SI_HAS_DIST = 10  # 1: the dist rows hold one (wind, acc) per plant chunk
SI_SIZE = 11
# ---------------------------------------------------------------- simulation floats sf (float64)
SF_DT = 0  # physics step [s]
SF_DT_RATE = 1  # rate-loop period [s]
SF_POS_NOISE = 2  # [m], 1 sigma
SF_VEL_NOISE = 3  # [m/s], 1 sigma
SF_SIZE = 4
# schedule columns (uint8): which loops run at a batch boundary
S_SNAP, S_EST, S_POS, S_ATT, S_RATE = 0, 1, 2, 3, 4

INV_RATE_I_SQ = 1.0 / math.radians(400.0) ** 2  # PX4 RateControl i_factor: error scale 400 deg/s
# PX4's control allocator for a quadrotor X (ControlAllocationPseudoInverse, normalised roll/pitch): a unit
# roll or pitch torque command moves each motor by 1/sqrt(2) (PX4 SIH's log: 0.707, docs/benchmarks.md)
MIX_RP = math.sqrt(0.5)

_jit = numba.njit(cache=True, error_model="numpy")
_F1 = numba.float64[::1]
_F2 = numba.float64[:, ::1]
_I1 = numba.int64[::1]
_U2 = numba.uint8[:, ::1]


# ---------------------------------------------------------------- plant
@numba.njit(numba.void(_F1, _F1, numba.float64, numba.int64), cache=True, error_model="numpy")
def plant_steps(x: np.ndarray, pp: np.ndarray, dt: float, n: int) -> None:
    """n steps of dt with the motor commands and wind in x held (see plant.py for the scheme)."""
    k_up = 1.0 - math.exp(-dt / pp[PP_TAU_UP])
    k_dn = 1.0 - math.exp(-dt / pp[PP_TAU_DN])
    kf, cq, m = pp[PP_KF], pp[PP_CQ], pp[PP_M]
    dx, dy = pp[PP_DX], pp[PP_DY]
    c1x, c1y, c1z = pp[PP_C1], pp[PP_C1 + 1], pp[PP_C1 + 2]
    c2x, c2y, c2z = pp[PP_C2], pp[PP_C2 + 1], pp[PP_C2 + 2]
    ixx, iyy, izz, crot = pp[PP_I], pp[PP_I + 1], pp[PP_I + 2], pp[PP_CROT]
    izz_iyy, ixx_izz, iyy_ixx = izz - iyy, ixx - izz, iyy - ixx
    dt_ixx, dt_iyy, dt_izz = dt / ixx, dt / iyy, dt / izz
    inv_m = 1.0 / m
    wind_n, wind_e, wind_d = x[X_WIND], x[X_WIND + 1], x[X_WIND + 2]
    dist_n, dist_e, dist_d = x[X_DIST], x[X_DIST + 1], x[X_DIST + 2] + G_MPS2
    gz = pp[PP_GZ]
    h = 0.5 * dt
    hdt2 = 0.5 * dt * dt
    c1, c2, c3, c4 = x[X_CMD], x[X_CMD + 1], x[X_CMD + 2], x[X_CMD + 3]
    w1, w2, w3, w4 = x[X_ROT], x[X_ROT + 1], x[X_ROT + 2], x[X_ROT + 3]
    px, py, pz = x[X_P], x[X_P + 1], x[X_P + 2]
    vx, vy, vz = x[X_V], x[X_V + 1], x[X_V + 2]
    qw, qx, qy, qz = x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3]
    wx, wy, wz = x[X_W], x[X_W + 1], x[X_W + 2]
    ax = ay = az = 0.0
    on_ground = x[X_GND] != 0.0
    for _ in range(n):
        # rotors: exact first-order lag (spin-up and spin-down time constants differ)
        w1 += (c1 - w1) * (k_up if c1 > w1 else k_dn)
        w2 += (c2 - w2) * (k_up if c2 > w2 else k_dn)
        w3 += (c3 - w3) * (k_up if c3 > w3 else k_dn)
        w4 += (c4 - w4) * (k_up if c4 > w4 else k_dn)
        f1, f2, f3, f4 = kf * w1 * w1, kf * w2 * w2, kf * w3 * w3, kf * w4 * w4
        thrust = f1 + f2 + f3 + f4
        # torques (quad X layout, see params.QUAD_X_LAYOUT): r x F with F = (0, 0, -f)
        tx = dy * (f2 + f3 - f1 - f4)
        ty = dx * (f1 + f3 - f2 - f4)
        tz = cq * (f1 + f2 - f3 - f4)
        # R_ned_frd from q
        xx, yy, zz = qx * qx, qy * qy, qz * qz
        xy, xz, yz = qx * qy, qx * qz, qy * qz
        sx, sy, sz = qw * qx, qw * qy, qw * qz
        r00 = 1.0 - 2.0 * (yy + zz)
        r01 = 2.0 * (xy - sz)
        r02 = 2.0 * (xz + sy)
        r10 = 2.0 * (xy + sz)
        r11 = 1.0 - 2.0 * (xx + zz)
        r12 = 2.0 * (yz - sx)
        r20 = 2.0 * (xz - sy)
        r21 = 2.0 * (yz + sx)
        r22 = 1.0 - 2.0 * (xx + yy)
        # body drag on the air-relative velocity (FRD), linear + quadratic
        un, ue, ud = vx - wind_n, vy - wind_e, vz - wind_d
        bu = r00 * un + r10 * ue + r20 * ud
        bv = r01 * un + r11 * ue + r21 * ud
        bw = r02 * un + r12 * ue + r22 * ud
        fbx = -(c1x + c2x * (bu if bu > 0.0 else -bu)) * bu
        fby = -(c1y + c2y * (bv if bv > 0.0 else -bv)) * bv
        fbz = -(c1z + c2z * (bw if bw > 0.0 else -bw)) * bw - thrust
        ax = (r00 * fbx + r01 * fby + r02 * fbz) * inv_m + dist_n
        ay = (r10 * fbx + r11 * fby + r12 * fbz) * inv_m + dist_e
        az = (r20 * fbx + r21 * fby + r22 * fbz) * inv_m + dist_d
        # rotation: Euler's equations, updated axis by axis with the newest rates (Gauss-Seidel)
        nwx = wx + (tx - crot * wx - izz_iyy * wy * wz) * dt_ixx
        nwy = wy + (ty - crot * wy - ixx_izz * wz * nwx) * dt_iyy
        nwz = wz + (tz - crot * wz - iyy_ixx * nwx * nwy) * dt_izz
        # attitude: q <- q * exp(w_avg dt / 2)
        ox, oy, oz = 0.5 * (wx + nwx), 0.5 * (wy + nwy), 0.5 * (wz + nwz)
        wn2 = ox * ox + oy * oy + oz * oz
        if wn2 > 1e-24:
            a2 = wn2 * h * h  # (|w| dt / 2)^2
            if a2 < 1e-4:  # Taylor series of cos and sin(x)/x, error < 1e-14
                cw = 1.0 - a2 * (0.5 - a2 / 24.0)
                sk = h * (1.0 - a2 * (1.0 / 6.0 - a2 / 120.0))
            else:
                wn = math.sqrt(wn2)
                cw = math.cos(wn * h)
                sk = math.sin(wn * h) / wn
            ex, ey, ez = ox * sk, oy * sk, oz * sk
            nqw = qw * cw - qx * ex - qy * ey - qz * ez
            nqx = qw * ex + qx * cw + qy * ez - qz * ey
            nqy = qw * ey - qx * ez + qy * cw + qz * ex
            nqz = qw * ez + qx * ey - qy * ex + qz * cw
            nn = nqw * nqw + nqx * nqx + nqy * nqy + nqz * nqz
            inv = 1.5 - 0.5 * nn  # first-order renormalisation (|q| stays within 1e-15 of 1)
            qw, qx, qy, qz = nqw * inv, nqx * inv, nqy * inv, nqz * inv
        wx, wy, wz = nwx, nwy, nwz
        # translation: exact for constant acceleration over the step
        px += vx * dt + ax * hdt2
        py += vy * dt + ay * hdt2
        pz += vz * dt + az * hdt2
        vx += ax * dt
        vy += ay * dt
        vz += az * dt
        # ground contact: never below the plane; rest while pressed down
        on_ground = False
        if pz >= gz:
            pz = gz
            if vz > 0.0:
                vz = 0.0
            if az >= 0.0:  # pressed onto the ground: friction holds it, the ground levels it
                on_ground = True
                vx = vy = vz = 0.0
                ax = ay = az = 0.0
                wx = wy = wz = 0.0
                yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
                qw, qx, qy, qz = math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)
    x[X_ROT], x[X_ROT + 1], x[X_ROT + 2], x[X_ROT + 3] = w1, w2, w3, w4
    x[X_P], x[X_P + 1], x[X_P + 2] = px, py, pz
    x[X_V], x[X_V + 1], x[X_V + 2] = vx, vy, vz
    x[X_A], x[X_A + 1], x[X_A + 2] = ax, ay, az
    x[X_W], x[X_W + 1], x[X_W + 2] = wx, wy, wz
    x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3] = qw, qx, qy, qz
    x[X_GND] = 1.0 if on_ground else 0.0


@_jit
def _rotor_command(wmax: float, u: float) -> float:
    """Normalised thrust 0..1 -> rotor speed command (NaN counts as 0)."""
    return (wmax if u >= 1.0 else wmax * math.sqrt(u)) if u > 0.0 else 0.0


@numba.njit(
    numba.void(_F1, _F1, numba.float64, numba.float64, numba.float64, numba.float64),
    cache=True,
    error_model="numpy",
)
def set_motor_commands(x: np.ndarray, pp: np.ndarray, u1: float, u2: float, u3: float, u4: float) -> None:
    wmax = pp[PP_WMAX]
    x[X_CMD] = _rotor_command(wmax, u1) * pp[PP_HEALTH]
    x[X_CMD + 1] = _rotor_command(wmax, u2) * pp[PP_HEALTH + 1]
    x[X_CMD + 2] = _rotor_command(wmax, u3) * pp[PP_HEALTH + 2]
    x[X_CMD + 3] = _rotor_command(wmax, u4) * pp[PP_HEALTH + 3]


# ---------------------------------------------------------------- attitude loop
@numba.njit(numba.void(_F1), cache=True, error_model="numpy")
def attitude_update(c: np.ndarray) -> None:
    """AttitudeControl::update on c[C_Q]: reduced attitude first, yaw weighted by MC_YAW_WEIGHT. Like
    mc_att_control it passes the attitude setpoint's thrust on to the rate loop (C_THRUST_RATE)."""
    c[C_THRUST_RATE] = c[C_THRUST]
    if c[C_ARMED] == 0.0:
        c[C_RATE_SP] = c[C_RATE_SP + 1] = c[C_RATE_SP + 2] = 0.0
        return
    if c[C_BODY_RATE] != 0.0:
        # body-rate offboard: the rate controller takes them directly
        c[C_RATE_SP], c[C_RATE_SP + 1], c[C_RATE_SP + 2] = c[C_BR], c[C_BR + 1], c[C_BR + 2]
        return
    qw, qx, qy, qz = c[C_Q], c[C_Q + 1], c[C_Q + 2], c[C_Q + 3]
    dw, dx, dy, dz = c[C_QSP], c[C_QSP + 1], c[C_QSP + 2], c[C_QSP + 3]
    # body z axes (third column of R) of the attitude and of its setpoint
    e0, e1, e2 = 2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy)
    f0, f1, f2 = 2.0 * (dx * dz + dw * dy), 2.0 * (dy * dz - dw * dx), 1.0 - 2.0 * (dx * dx + dy * dy)
    dot = e0 * f0 + e1 * f1 + e2 * f2
    if dot < -0.9999:
        rw, rx, ry, rz = dw, dx, dy, dz
    else:
        # shortest rotation from e to f, applied on top of q: qd_red = q(e, f) * q
        cw = 1.0 + dot
        cx, cy, cz = e1 * f2 - e2 * f1, e2 * f0 - e0 * f2, e0 * f1 - e1 * f0
        n = 1.0 / math.sqrt(cw * cw + cx * cx + cy * cy + cz * cz)
        cw, cx, cy, cz = cw * n, cx * n, cy * n, cz * n
        rw = cw * qw - cx * qx - cy * qy - cz * qz
        rx = cw * qx + cx * qw + cy * qz - cz * qy
        ry = cw * qy - cx * qz + cy * qw + cz * qx
        rz = cw * qz + cx * qy - cy * qx + cz * qw
    # q_mix = qd_red^-1 * qd: the remaining pure yaw, scaled by the yaw weight
    mw = rw * dw + rx * dx + ry * dy + rz * dz
    mz = rw * dz - rx * dy + ry * dx - rz * dw
    if mw < 0.0:
        mw, mz = -mw, -mz
    mw = 1.0 if mw > 1.0 else mw
    mz = -1.0 if mz < -1.0 else 1.0 if mz > 1.0 else mz
    yw = c[C_YAW_W]
    sw, sz = math.cos(yw * math.acos(mw)), math.sin(yw * math.asin(mz))
    # qd_final = qd_red * (sw, 0, 0, sz)
    fw = rw * sw - rz * sz
    fx = rx * sw + ry * sz
    fy = ry * sw - rx * sz
    fz = rw * sz + rz * sw
    # qe = q^-1 * qd_final; rate setpoint = 2 sign(qe_w) qe_vec * gains
    ew = qw * fw + qx * fx + qy * fy + qz * fz
    ex = qw * fx - qx * fw - qy * fz + qz * fy
    ey = qw * fy + qx * fz - qy * fw - qz * fx
    ez = qw * fz - qx * fy + qy * fx - qz * fw
    k = 2.0 if ew >= 0.0 else -2.0
    kr, kp, ky = c[C_ATT_P], c[C_ATT_P + 1], c[C_ATT_P + 2]
    # PX4 divides the yaw gain by the yaw weight to compensate the weighting of the yaw error
    ky_eff = ky / yw if yw > 1e-4 else ky
    rx_, ry_, rz_ = k * ex * kr, k * ey * kp, k * ez * ky_eff
    ys = c[C_YAWSPEED]
    if ys != 0.0:
        # yaw-rate feed-forward: world z expressed in the body frame, times the yaw rate
        rx_ += 2.0 * (qx * qz - qw * qy) * ys
        ry_ += 2.0 * (qy * qz + qw * qx) * ys
        rz_ += (1.0 - 2.0 * (qx * qx + qy * qy)) * ys
    m0, m1, m2 = c[C_RATE_MAX], c[C_RATE_MAX + 1], c[C_RATE_MAX + 2]
    c[C_RATE_SP] = -m0 if rx_ < -m0 else m0 if rx_ > m0 else rx_
    c[C_RATE_SP + 1] = -m1 if ry_ < -m1 else m1 if ry_ > m1 else ry_
    c[C_RATE_SP + 2] = -m2 if rz_ < -m2 else m2 if rz_ > m2 else rz_


# ---------------------------------------------------------------- rate loop + mixer
@_jit
def _mix(c: np.ndarray, thrust: float, ur: float, up: float, uy: float) -> None:
    """Quad-X allocation: a unit roll/pitch torque command moves each motor by +-1/sqrt(2) of full thrust,
    a unit yaw command by +-1 (yaw authority is ~20x weaker physically), as PX4's normalised
    pseudo-inverse does (roll and pitch columns scaled to norm sqrt(n/2), yaw to a largest entry of 1).
    Motor order and signs as params.QUAD_X_LAYOUT (1 FR CCW, 2 RL CCW, 3 FL CW,
    4 RR CW). Desaturation: roll/pitch are scaled to fit the 0..1 range, yaw gives way to them, then
    the collective is shifted into range (roll/pitch before thrust, as PX4 without airmode)."""
    a = MIX_RP * (up - ur)  # motor 1 (motor 2 gets -a)
    b = MIX_RP * (up + ur)  # motor 3 (motor 4 gets -b)
    y = 1.0 * uy  # motors 1, 2 (+y) and 3, 4 (-y)
    aa = a if a > 0.0 else -a
    bb = b if b > 0.0 else -b
    span = 2.0 * (aa if aa > bb else bb)
    if span > 1.0:
        s = 1.0 / span
        a, b, aa, bb = a * s, b * s, aa * s, bb * s
    # largest yaw fraction that keeps the spread within 1 (the spread grows as aa + bb + 2 |y|)
    ay = abs(y)
    if ay > 0.0 and aa + bb + 2.0 * ay > 1.0 and 2.0 * ay > abs(aa - bb):
        y *= max(0.0, (1.0 - aa - bb) / (2.0 * ay))
    # spread of the four motors around the collective: +-a + y and +-b - y
    hi = (aa + y) if aa + y > bb - y else (bb - y)
    lo = (-aa + y) if -aa + y < -bb - y else (-bb - y)
    t = thrust
    if t + hi > 1.0:
        t = 1.0 - hi
    elif t + lo < 0.0:
        t = -lo
    t1, t2, t3, t4 = t + a + y, t - a + y, t + b - y, t - b - y
    c[C_MOTORS] = 0.0 if t1 < 0.0 else 1.0 if t1 > 1.0 else t1
    c[C_MOTORS + 1] = 0.0 if t2 < 0.0 else 1.0 if t2 > 1.0 else t2
    c[C_MOTORS + 2] = 0.0 if t3 < 0.0 else 1.0 if t3 > 1.0 else t3
    c[C_MOTORS + 3] = 0.0 if t4 < 0.0 else 1.0 if t4 > 1.0 else t4


@numba.njit(numba.void(_F1, numba.float64), cache=True, error_model="numpy")
def rate_update(c: np.ndarray, dt: float) -> None:
    """RateControl on c[C_RATES] (PID, D on the filtered measured angular acceleration, PX4's i-factor and
    integrator limit) and the quad-X allocation into c[C_MOTORS]."""
    r0, r1, r2 = c[C_RATES], c[C_RATES + 1], c[C_RATES + 2]
    if c[C_ARMED] == 0.0 or c[C_TERMINATED] != 0.0:
        c[C_MOTORS] = c[C_MOTORS + 1] = c[C_MOTORS + 2] = c[C_MOTORS + 3] = 0.0
        c[C_PREV_RATES], c[C_PREV_RATES + 1], c[C_PREV_RATES + 2] = r0, r1, r2
        return
    kflt = 1.0 - math.exp(-dt * 2.0 * math.pi * 30.0)  # MC_DTERM_CUTOFF 30 Hz
    inv_dt = 1.0 / dt
    p0, p1, p2 = c[C_PREV_RATES], c[C_PREV_RATES + 1], c[C_PREV_RATES + 2]
    a0 = c[C_ANGACC] + kflt * ((r0 - p0) * inv_dt - c[C_ANGACC])
    a1 = c[C_ANGACC + 1] + kflt * ((r1 - p1) * inv_dt - c[C_ANGACC + 1])
    a2 = c[C_ANGACC + 2] + kflt * ((r2 - p2) * inv_dt - c[C_ANGACC + 2])
    c[C_ANGACC], c[C_ANGACC + 1], c[C_ANGACC + 2] = a0, a1, a2
    c[C_PREV_RATES], c[C_PREV_RATES + 1], c[C_PREV_RATES + 2] = r0, r1, r2
    e0, e1, e2 = c[C_RATE_SP] - r0, c[C_RATE_SP + 1] - r1, c[C_RATE_SP + 2] - r2
    i0, i1, i2 = c[C_RATE_INT], c[C_RATE_INT + 1], c[C_RATE_INT + 2]
    u0 = c[C_RATE_P] * e0 + i0 - c[C_RATE_D] * a0
    u1 = c[C_RATE_P + 1] * e1 + i1 - c[C_RATE_D + 1] * a1
    u2 = c[C_RATE_P + 2] * e2 + i2
    collective = c[C_THRUST_RATE]
    if collective > 0.0 and c[C_INTEG] != 0.0:
        # PX4: the integral gain shrinks for large errors (i_factor), the integral is clamped
        l0, l1, l2 = c[C_RATE_ILIM], c[C_RATE_ILIM + 1], c[C_RATE_ILIM + 2]
        f = 1.0 - e0 * e0 * INV_RATE_I_SQ
        v = i0 + (f if f > 0.0 else 0.0) * c[C_RATE_I] * e0 * dt
        c[C_RATE_INT] = -l0 if v < -l0 else l0 if v > l0 else v
        f = 1.0 - e1 * e1 * INV_RATE_I_SQ
        v = i1 + (f if f > 0.0 else 0.0) * c[C_RATE_I + 1] * e1 * dt
        c[C_RATE_INT + 1] = -l1 if v < -l1 else l1 if v > l1 else v
        f = 1.0 - e2 * e2 * INV_RATE_I_SQ
        v = i2 + (f if f > 0.0 else 0.0) * c[C_RATE_I + 2] * e2 * dt
        c[C_RATE_INT + 2] = -l2 if v < -l2 else l2 if v > l2 else v
    else:
        c[C_RATE_INT] = c[C_RATE_INT + 1] = c[C_RATE_INT + 2] = 0.0
    c[C_TORQUE], c[C_TORQUE + 1], c[C_TORQUE + 2] = u0, u1, u2
    if collective <= 0.0:
        c[C_MOTORS] = c[C_MOTORS + 1] = c[C_MOTORS + 2] = c[C_MOTORS + 3] = 0.0
        return
    _mix(c, collective, u0, u1, u2)


# ---------------------------------------------------------------- the loops between position ticks
@_jit
def _tick_estimator(
    x: np.ndarray,
    si: np.ndarray,
    sf: np.ndarray,
    row: np.ndarray,
    pend: np.ndarray,
    noise: np.ndarray,
    est: np.ndarray,
    i: int,
) -> None:
    """The estimator stand-in at step i: snapshot the truth for the delay line, and/or publish an estimate
    (the truth ``estimator_delay_s`` ago plus white noise)."""
    cap = si[SI_CAP]
    if row[S_SNAP]:
        j = (si[SI_HEAD] + si[SI_COUNT]) % cap
        for m in range(6):
            pend[j, m] = x[X_P + m]  # X_V follows X_P
        si[SI_COUNT] += 1
    if row[S_EST]:
        d = si[SI_DELAY]
        if d != 0 and si[SI_COUNT] > 0 and i >= d:
            j = si[SI_HEAD]
            ex, ey, ez, evx, evy, evz = pend[j, 0], pend[j, 1], pend[j, 2], pend[j, 3], pend[j, 4], pend[j, 5]
            si[SI_HEAD] = (j + 1) % cap
            si[SI_COUNT] -= 1
        else:
            ex, ey, ez = x[X_P], x[X_P + 1], x[X_P + 2]
            evx, evy, evz = x[X_V], x[X_V + 1], x[X_V + 2]
        sp, sv = sf[SF_POS_NOISE], sf[SF_VEL_NOISE]
        if sp > 0.0 or sv > 0.0:
            k = si[SI_NOISE]
            si[SI_NOISE] = k + 6
            ex, ey, ez = ex + sp * noise[k], ey + sp * noise[k + 1], ez + sp * noise[k + 2]
            evx, evy, evz = evx + sv * noise[k + 3], evy + sv * noise[k + 4], evz + sv * noise[k + 5]
        est[0] = i * sf[SF_DT]
        est[1], est[2], est[3], est[4], est[5], est[6] = ex, ey, ez, evx, evy, evz
        si[SI_EST_NEW] = 1


@_jit
def _tick_inner(x: np.ndarray, pp: np.ndarray, c: np.ndarray, sf: np.ndarray, row: np.ndarray) -> None:
    """Rate and attitude loops at a batch boundary, motor commands into the plant. In PX4's order within
    one sensor tick: the rate loop first (it runs on the gyro sample, with the rate setpoint and thrust the
    attitude loop published at its last run), then the attitude loop (on the attitude estimate, with the
    attitude setpoint the position loop published at its last run); the position loop comes after both. So
    a new attitude or thrust setpoint reaches the motors two loop periods later, as in PX4 SIH
    (docs/benchmarks.md, "sim_bridge's module pipeline")."""
    if row[S_RATE]:
        c[C_RATES], c[C_RATES + 1], c[C_RATES + 2] = x[X_W], x[X_W + 1], x[X_W + 2]
        rate_update(c, sf[SF_DT_RATE])
        set_motor_commands(x, pp, c[C_MOTORS], c[C_MOTORS + 1], c[C_MOTORS + 2], c[C_MOTORS + 3])
    if row[S_ATT]:
        c[C_Q], c[C_Q + 1], c[C_Q + 2], c[C_Q + 3] = x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3]
        attitude_update(c)


@_jit
def _tick(
    x: np.ndarray,
    pp: np.ndarray,
    c: np.ndarray,
    si: np.ndarray,
    sf: np.ndarray,
    sched: np.ndarray,
    pend: np.ndarray,
    noise: np.ndarray,
    est: np.ndarray,
    i: int,
) -> bool:
    """The batch boundary at step i: the estimator, the rate and attitude loops, then, at a position-loop
    tick, a stop for the position loop (si[SI_STOPPED] = 1, True: the caller runs it)."""
    row = sched[(i % si[SI_CYCLE]) // si[SI_BATCH]]
    _tick_estimator(x, si, sf, row, pend, noise, est, i)
    _tick_inner(x, pp, c, sf, row)
    if row[S_POS]:
        si[SI_STOPPED] = 1
        return True
    return False


@numba.njit(
    numba.int64(_F1, _F1, _F1, _I1, _F1, _U2, _F2, _F1, _F1, _F2, numba.int64, numba.int64),
    cache=True,
    error_model="numpy",
)
def advance(
    x: np.ndarray,
    pp: np.ndarray,
    c: np.ndarray,
    si: np.ndarray,
    sf: np.ndarray,
    sched: np.ndarray,
    pend: np.ndarray,
    noise: np.ndarray,
    est: np.ndarray,
    dist: np.ndarray,
    n: int,
    phase: int,
) -> int:
    """Advance up to n physics steps from step si[SI_I], running the estimator, rate and attitude loops at
    their ticks, and stop early at a position-loop tick (si[SI_STOPPED] = 1) with the rest of that tick
    done: the caller runs the position loop and calls again with phase 1, which goes on from there. Phase
    2 runs the whole tick at the current step first (the first control pass at t = 0). Returns the steps
    left.

    ``dist`` holds one row (wind NED, specific force NED) per plant chunk when si[SI_HAS_DIST]; chunks are
    the runs of steps between batch boundaries."""
    i = si[SI_I]
    batch = si[SI_BATCH]
    dt = sf[SF_DT]
    si[SI_STOPPED] = 0
    if phase == 2 and _tick(x, pp, c, si, sf, sched, pend, noise, est, i):
        return n
    has_dist = si[SI_HAS_DIST] != 0
    left = n
    r = 0
    while left > 0:
        k = batch - i % batch
        if k > left:
            k = left
        if has_dist:
            # sampled at the middle of the chunk and held over it
            for m in range(6):
                x[X_WIND + m] = dist[r, m]  # X_DIST follows X_WIND
            r += 1
        plant_steps(x, pp, dt, k)
        i += k
        left -= k
        si[SI_I] = i
        if i % batch == 0 and _tick(x, pp, c, si, sf, sched, pend, noise, est, i):
            return left
    return left
