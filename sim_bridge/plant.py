"""PURE 6-DOF quadrotor: rigid body, quaternion attitude, 4 rotors with first-order lag, drag, ground.

Frames: world = local NED (z down), body = FRD; ``q`` = [w, x, y, z] rotates FRD vectors into NED.
State and arithmetic are plain Python floats: numpy on 3-vectors costs microseconds per call, and this
step runs 1000 times per simulated second.

Integration of one step ``dt`` (forces evaluated at the start of the step):

* rotors: exact discretisation of the first-order lag ``d(omega)/dt = (omega_cmd - omega)/tau``
  (``tau`` differs for spin-up and spin-down);
* translation: ``p += v dt + a dt^2/2``, ``v += a dt`` -- exact for a constant force, so free fall and
  a ballistic arc are exact and hover (a = 0) stays put;
* rotation: Euler's equations updated axis by axis with the newest rates (Gauss-Seidel, nearly
  symplectic: a torque-free tumble keeps its kinetic energy to ~1e-5 over 10 s at 1 kHz, where plain
  explicit Euler drifts 0.5 %), then the attitude is advanced by the exponential of the average body rate
  of the step and renormalised;
* ground: a plane at ``ground_z_ned_m``; the body never sinks below it, and while the net force presses it
  down it rests (velocity and rates zero, roll/pitch levelled, heading kept).

Motor commands are normalised thrusts 0..1 per rotor (what PX4's mixer outputs with ``THR_MDL_FAC = 1``
compensation); the rotor speed command is ``omega_max * sqrt(u)`` so steady thrust is linear in ``u``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim_bridge.params import G_MPS2, QUAD_X_LAYOUT, Airframe


@dataclass
class PlantState:
    """A snapshot of the true state (for tests and the estimator)."""

    p_ned_m: tuple[float, float, float]
    v_ned_mps: tuple[float, float, float]
    q_ned_frd: tuple[float, float, float, float]
    w_frd_radps: tuple[float, float, float]
    rotor_speed_radps: tuple[float, float, float, float]
    a_ned_mps2: tuple[float, float, float]  # acceleration over the last step (kinematic, incl. gravity)
    on_ground: bool


class Plant:
    """The quadrotor rigid body. Call :meth:`set_motor_commands` then :meth:`step` repeatedly."""

    def __init__(self, airframe: Airframe, p_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 yaw_rad: float = 0.0) -> None:
        self.airframe = airframe
        af = airframe
        self._m = af.mass_kg
        self._ixx, self._iyy, self._izz = af.ixx_kgm2, af.iyy_kgm2, af.izz_kgm2
        self._kf = af.motor_constant_n_s2
        self._cq = af.moment_constant_m
        self._wmax = af.rotor_speed_max_radps
        self._tau_up = af.motor_tau_up_s
        self._tau_dn = af.motor_tau_down_s
        self._c1x, self._c1y, self._c1z = af.drag_linear_n_per_mps
        self._c2x, self._c2y, self._c2z = af.drag_quadratic_n_per_mps2
        self._crot = af.rot_damping_nm_per_radps
        self._ground_z = af.ground_z_ned_m
        self._rx = tuple(sx * af.rotor_dx_m for sx, _, _ in QUAD_X_LAYOUT)
        self._ry = tuple(sy * af.rotor_dy_m for _, sy, _ in QUAD_X_LAYOUT)
        self._rdir = tuple(d for _, _, d in QUAD_X_LAYOUT)
        self._dt_cached = -1.0
        self._k_up = 0.0
        self._k_dn = 0.0
        # state
        self.px, self.py, self.pz = (float(c) for c in p_ned_m)
        self.vx = self.vy = self.vz = 0.0
        self.qw, self.qx, self.qy, self.qz = math.cos(yaw_rad / 2.0), 0.0, 0.0, math.sin(yaw_rad / 2.0)
        self.wx = self.wy = self.wz = 0.0
        self.rotor = [0.0, 0.0, 0.0, 0.0]  # rotor speeds [rad/s]
        self._cmd = [0.0, 0.0, 0.0, 0.0]  # commanded rotor speeds [rad/s]
        self.ax = self.ay = self.az = 0.0
        self.on_ground = self.pz >= self._ground_z
        # external inputs (set by the simulation each step)
        self.wind_n = self.wind_e = self.wind_d = 0.0  # air velocity over ground, NED [m/s]
        self.dist_n = self.dist_e = self.dist_d = 0.0  # extra specific force (disturbance), NED [m/s^2]
        self.motors_enabled = True

    # -- inputs -----------------------------------------------------------------------------------
    def set_motor_commands(self, u1: float, u2: float, u3: float, u4: float) -> None:
        """Normalised rotor thrust commands 0..1 (clamped; NaN counts as 0)."""
        wmax = self._wmax
        sqrt = math.sqrt
        self._cmd = [
            (wmax if u1 >= 1.0 else wmax * sqrt(u1)) if u1 > 0.0 else 0.0,
            (wmax if u2 >= 1.0 else wmax * sqrt(u2)) if u2 > 0.0 else 0.0,
            (wmax if u3 >= 1.0 else wmax * sqrt(u3)) if u3 > 0.0 else 0.0,
            (wmax if u4 >= 1.0 else wmax * sqrt(u4)) if u4 > 0.0 else 0.0,
        ]

    def set_wind(self, wind_ned_mps: tuple[float, float, float], dist_ned_mps2: tuple[float, float, float]
                 ) -> None:
        self.wind_n, self.wind_e, self.wind_d = wind_ned_mps
        self.dist_n, self.dist_e, self.dist_d = dist_ned_mps2

    # -- integration ------------------------------------------------------------------------------
    def step(self, dt: float) -> None:
        self.step_n(dt, 1)

    def step_n(self, dt: float, n: int) -> None:
        """n steps of dt with the current motor commands and wind held (state kept in locals)."""
        if dt != self._dt_cached:
            self._dt_cached = dt
            self._k_up = 1.0 - math.exp(-dt / self._tau_up)
            self._k_dn = 1.0 - math.exp(-dt / self._tau_dn)
        k_up, k_dn = self._k_up, self._k_dn
        kf, cq, m = self._kf, self._cq, self._m
        dx, dy = self.airframe.rotor_dx_m, self.airframe.rotor_dy_m
        c1x, c1y, c1z, c2x, c2y, c2z = self._c1x, self._c1y, self._c1z, self._c2x, self._c2y, self._c2z
        ixx, iyy, izz, crot = self._ixx, self._iyy, self._izz, self._crot
        izz_iyy, ixx_izz, iyy_ixx = izz - iyy, ixx - izz, iyy - ixx
        dt_ixx, dt_iyy, dt_izz = dt / ixx, dt / iyy, dt / izz
        inv_m = 1.0 / m
        wind_n, wind_e, wind_d = self.wind_n, self.wind_e, self.wind_d
        dist_n, dist_e, dist_d = self.dist_n, self.dist_e, self.dist_d + G_MPS2
        gz = self._ground_z
        h = 0.5 * dt
        hdt2 = 0.5 * dt * dt
        c1, c2, c3, c4 = self._cmd
        w1, w2, w3, w4 = self.rotor
        px, py, pz = self.px, self.py, self.pz
        vx, vy, vz = self.vx, self.vy, self.vz
        qw, qx, qy, qz = self.qw, self.qx, self.qy, self.qz
        wx, wy, wz = self.wx, self.wy, self.wz
        ax = ay = az = 0.0
        on_ground = self.on_ground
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
            # rotation: Euler's equations, updated axis by axis with the newest rates (Gauss-Seidel;
            # near-symplectic: a torque-free tumble keeps its energy to ~1e-6 over 10 s at 1 kHz)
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
        self.rotor = [w1, w2, w3, w4]
        self.px, self.py, self.pz = px, py, pz
        self.vx, self.vy, self.vz = vx, vy, vz
        self.ax, self.ay, self.az = ax, ay, az
        self.wx, self.wy, self.wz = wx, wy, wz
        self.qw, self.qx, self.qy, self.qz = qw, qx, qy, qz
        self.on_ground = on_ground

    # -- outputs ----------------------------------------------------------------------------------
    def state(self) -> PlantState:
        r = self.rotor
        return PlantState(
            p_ned_m=(self.px, self.py, self.pz),
            v_ned_mps=(self.vx, self.vy, self.vz),
            q_ned_frd=(self.qw, self.qx, self.qy, self.qz),
            w_frd_radps=(self.wx, self.wy, self.wz),
            rotor_speed_radps=(r[0], r[1], r[2], r[3]),
            a_ned_mps2=(self.ax, self.ay, self.az),
            on_ground=self.on_ground,
        )

    def rotor_thrusts_n(self) -> tuple[float, float, float, float]:
        kf = self._kf
        r = self.rotor
        return (kf * r[0] ** 2, kf * r[1] ** 2, kf * r[2] ** 2, kf * r[3] ** 2)

    def set_state(self, *, p_ned_m: tuple[float, float, float] | None = None,
                  v_ned_mps: tuple[float, float, float] | None = None,
                  q_ned_frd: tuple[float, float, float, float] | None = None,
                  w_frd_radps: tuple[float, float, float] | None = None,
                  rotor_speed_radps: tuple[float, float, float, float] | None = None) -> None:
        """Place the body (tests and scenario set-up)."""
        if p_ned_m is not None:
            self.px, self.py, self.pz = (float(c) for c in p_ned_m)
            self.on_ground = self.pz >= self._ground_z
        if v_ned_mps is not None:
            self.vx, self.vy, self.vz = (float(c) for c in v_ned_mps)
        if q_ned_frd is not None:
            w, x, y, z = (float(c) for c in q_ned_frd)
            n = math.sqrt(w * w + x * x + y * y + z * z)
            self.qw, self.qx, self.qy, self.qz = w / n, x / n, y / n, z / n
        if w_frd_radps is not None:
            self.wx, self.wy, self.wz = (float(c) for c in w_frd_radps)
        if rotor_speed_radps is not None:
            self.rotor = [float(c) for c in rotor_speed_radps]
            self._cmd = list(self.rotor)

    def kinetic_energy_j(self) -> float:
        m = self._m
        return 0.5 * m * (self.vx**2 + self.vy**2 + self.vz**2) + 0.5 * (
            self._ixx * self.wx**2 + self._iyy * self.wy**2 + self._izz * self.wz**2)

    def angular_momentum_ned(self) -> tuple[float, float, float]:
        hx, hy, hz = self._ixx * self.wx, self._iyy * self.wy, self._izz * self.wz
        return rotate_frd_to_ned((self.qw, self.qx, self.qy, self.qz), (hx, hy, hz))


def rotate_frd_to_ned(q: tuple[float, float, float, float], v: tuple[float, float, float]
                      ) -> tuple[float, float, float]:
    """R(q) v for a unit quaternion q = [w, x, y, z]."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 q_vec x v ; v' = v + w t + q_vec x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx))


def yaw_of(q: tuple[float, float, float, float]) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
