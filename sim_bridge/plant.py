"""PURE 6-DOF quadrotor: rigid body, quaternion attitude, 4 rotors with first-order lag, drag, ground.

Frames: world = local NED (z down), body = FRD; ``q`` = [w, x, y, z] rotates FRD vectors into NED.
The state is a float64 array advanced by the compiled kernel ``kernels.plant_steps`` (numba; the
arithmetic below is written out there scalar by scalar, as it was in pure Python).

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
from typing import cast

import numpy as np

from sim_bridge import kernels as K
from sim_bridge.frames import rotate_frd_to_ned, yaw_of
from sim_bridge.params import Airframe

__all__ = ["Plant", "PlantState", "rotate_frd_to_ned", "yaw_of"]  # the frame helpers, re-exported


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


class _Slot:
    """A named float of the state array (``plant.px`` reads and writes ``plant.x[X_P]``)."""

    __slots__ = ("i",)

    def __init__(self, i: int) -> None:
        self.i = i

    def __get__(self, obj: Plant, owner: type | None = None) -> float:
        return obj._xm[self.i]

    def __set__(self, obj: Plant, value: float) -> None:
        obj._xm[self.i] = value


class Plant:
    """The quadrotor rigid body. Call :meth:`set_motor_commands` then :meth:`step` repeatedly.

    The state lives in the float64 array ``x`` (layout ``kernels.X_*``) that the compiled kernels advance;
    the attributes ``px ... qz, wx ... wz, ax ... az`` are views of it."""

    px, py, pz = _Slot(K.X_P), _Slot(K.X_P + 1), _Slot(K.X_P + 2)
    vx, vy, vz = _Slot(K.X_V), _Slot(K.X_V + 1), _Slot(K.X_V + 2)
    qw, qx, qy, qz = _Slot(K.X_Q), _Slot(K.X_Q + 1), _Slot(K.X_Q + 2), _Slot(K.X_Q + 3)
    wx, wy, wz = _Slot(K.X_W), _Slot(K.X_W + 1), _Slot(K.X_W + 2)
    ax, ay, az = _Slot(K.X_A), _Slot(K.X_A + 1), _Slot(K.X_A + 2)
    wind_n, wind_e, wind_d = _Slot(K.X_WIND), _Slot(K.X_WIND + 1), _Slot(K.X_WIND + 2)  # air over ground
    dist_n, dist_e, dist_d = _Slot(K.X_DIST), _Slot(K.X_DIST + 1), _Slot(K.X_DIST + 2)  # extra force/mass

    def __init__(
        self, airframe: Airframe, p_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0
    ) -> None:
        self.airframe = airframe
        af = airframe
        self._m = af.mass_kg
        self._ixx, self._iyy, self._izz = af.ixx_kgm2, af.iyy_kgm2, af.izz_kgm2
        self._kf = af.motor_constant_n_s2
        pp = np.zeros(K.PP_SIZE)
        pp[K.PP_KF] = af.motor_constant_n_s2
        pp[K.PP_CQ] = af.moment_constant_m
        pp[K.PP_M] = af.mass_kg
        pp[K.PP_DX], pp[K.PP_DY] = af.rotor_dx_m, af.rotor_dy_m
        pp[K.PP_C1 : K.PP_C1 + 3] = af.drag_linear_n_per_mps
        pp[K.PP_C2 : K.PP_C2 + 3] = af.drag_quadratic_n_per_mps2
        pp[K.PP_I : K.PP_I + 3] = (af.ixx_kgm2, af.iyy_kgm2, af.izz_kgm2)
        pp[K.PP_CROT] = af.rot_damping_nm_per_radps
        pp[K.PP_GZ] = af.ground_z_ned_m
        pp[K.PP_TAU_UP], pp[K.PP_TAU_DN] = af.motor_tau_up_s, af.motor_tau_down_s
        pp[K.PP_WMAX] = af.rotor_speed_max_radps
        pp[K.PP_HEALTH : K.PP_HEALTH + 4] = 1.0  # all motors working (fail_motor stops one)
        self.pp = pp
        # state (rotor speeds, commanded rotor speeds, wind and disturbance start at zero)
        self.x = np.zeros(K.X_SIZE)
        self._xm = cast("memoryview[float]", self.x.data)  # element access at half numpy's cost
        self.px, self.py, self.pz = (float(c) for c in p_ned_m)
        self.qw, self.qz = math.cos(yaw_rad / 2.0), math.sin(yaw_rad / 2.0)
        self.x[K.X_GND] = 1.0 if self.pz >= af.ground_z_ned_m else 0.0

    @property
    def on_ground(self) -> bool:
        return self._xm[K.X_GND] != 0.0

    @property
    def rotor(self) -> list[float]:
        """Rotor speeds [rad/s]."""
        return self.x[K.X_ROT : K.X_ROT + 4].tolist()

    # -- inputs -----------------------------------------------------------------------------------
    def set_motor_commands(self, u1: float, u2: float, u3: float, u4: float) -> None:
        """Normalised rotor thrust commands 0..1 (clamped; NaN counts as 0)."""
        K.set_motor_commands(self.x, self.pp, u1, u2, u3, u4)

    def fail_motor(self, index: int) -> None:
        """Motor ``index`` (1-4, PX4's numbering) stops: its rotor spins down with the motor lag and gives
        no more thrust whatever it is commanded (docs/faults.md)."""
        self.pp[K.PP_HEALTH + index - 1] = 0.0
        self.x[K.X_CMD + index - 1] = 0.0

    def set_wind(
        self, wind_ned_mps: tuple[float, float, float], dist_ned_mps2: tuple[float, float, float]
    ) -> None:
        self.wind_n, self.wind_e, self.wind_d = wind_ned_mps
        self.dist_n, self.dist_e, self.dist_d = dist_ned_mps2

    # -- integration ------------------------------------------------------------------------------
    def step(self, dt: float) -> None:
        K.plant_steps(self.x, self.pp, dt, 1)

    def step_n(self, dt: float, n: int) -> None:
        """n steps of dt with the current motor commands and wind held (compiled: kernels.plant_steps)."""
        K.plant_steps(self.x, self.pp, dt, n)

    # -- outputs ----------------------------------------------------------------------------------
    def state(self) -> PlantState:
        s = self.x.tolist()
        return PlantState(
            p_ned_m=(s[0], s[1], s[2]),
            v_ned_mps=(s[3], s[4], s[5]),
            q_ned_frd=(s[6], s[7], s[8], s[9]),
            w_frd_radps=(s[10], s[11], s[12]),
            rotor_speed_radps=(s[13], s[14], s[15], s[16]),
            a_ned_mps2=(s[17], s[18], s[19]),
            on_ground=s[K.X_GND] != 0.0,
        )

    def rotor_thrusts_n(self) -> tuple[float, float, float, float]:
        kf = self._kf
        r = self.rotor
        return (kf * r[0] ** 2, kf * r[1] ** 2, kf * r[2] ** 2, kf * r[3] ** 2)

    def set_state(
        self,
        *,
        p_ned_m: tuple[float, float, float] | None = None,
        v_ned_mps: tuple[float, float, float] | None = None,
        q_ned_frd: tuple[float, float, float, float] | None = None,
        w_frd_radps: tuple[float, float, float] | None = None,
        rotor_speed_radps: tuple[float, float, float, float] | None = None,
    ) -> None:
        """Place the body (tests and scenario set-up)."""
        if p_ned_m is not None:
            self.px, self.py, self.pz = (float(c) for c in p_ned_m)
            self.x[K.X_GND] = 1.0 if self.pz >= self.airframe.ground_z_ned_m else 0.0
        if v_ned_mps is not None:
            self.vx, self.vy, self.vz = (float(c) for c in v_ned_mps)
        if q_ned_frd is not None:
            w, x, y, z = (float(c) for c in q_ned_frd)
            n = math.sqrt(w * w + x * x + y * y + z * z)
            self.qw, self.qx, self.qy, self.qz = w / n, x / n, y / n, z / n
        if w_frd_radps is not None:
            self.wx, self.wy, self.wz = (float(c) for c in w_frd_radps)
        if rotor_speed_radps is not None:
            r = [float(c) for c in rotor_speed_radps]
            self.x[K.X_ROT : K.X_ROT + 4] = r
            self.x[K.X_CMD : K.X_CMD + 4] = r

    def kinetic_energy_j(self) -> float:
        m = self._m
        return 0.5 * m * (self.vx**2 + self.vy**2 + self.vz**2) + 0.5 * (
            self._ixx * self.wx**2 + self._iyy * self.wy**2 + self._izz * self.wz**2
        )

    def angular_momentum_ned(self) -> tuple[float, float, float]:
        hx, hy, hz = self._ixx * self.wx, self._iyy * self.wy, self._izz * self.wz
        return rotate_frd_to_ned((self.qw, self.qx, self.qy, self.qz), (hx, hy, hz))
