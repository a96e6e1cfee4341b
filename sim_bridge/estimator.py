"""PURE estimate error beyond the white noise the compiled estimator adds: what makes PX4's EKF2 output
differ from the truth on SIH (measured with benchmarks/fidelity.py and benchmarks/px4_figure8.py against
SIH's ground truth, docs/benchmarks.md "Real PX4").

* a boot offset of the estimated z, drawn once per boot uniformly from ``z_offset_range_m`` (EKF2's
  height origin from baro/GPS: PX4 SIH reads -0.4..+0.5 m on the ground between boots);
* a wander per axis of the position (PX4 SIH in flight: x, y, z errors of 0.12, 0.26, 0.2 m rms that
  decorrelate in 2-5 s; they follow SIH's simulated GPS, whose position and velocity noises are separate
  processes, so EKF2's position and velocity errors are not each other's integral and derivative);
* in the air only (EKF2 fuses zero velocity at rest): a velocity error of its own per axis (PX4 SIH:
  0.2, 0.36 m/s rms, decorrelating in 2-3 s; vz 0.08-0.1 m/s in hover), a bias of the vertical
  velocity (PX4 SIH hovers with an estimated vz of -0.13..-0.25 m/s while the truth is ~0) and a shift
  of the height (``air_z_shift_m``: in 8 of 9 figure-8 flights on SIH the height error was 0.33-0.44 m
  more negative in the air than on the ground, i.e. the estimate reads higher than the truth once
  flying), and an error of the attitude estimate (EKF2 on SIH: tilt 1.5 deg, yaw 5 deg rms, decorrelating
  in about 2 s; the autopilot controls its estimated attitude, so the true thrust direction is off by it),
  all faded in and out with ``air_tau_s`` after take-off and touchdown.

The wanders are first-order Gauss-Markov processes (standard deviation ``sigma``, time constant ``tau``)
discretised exactly at whatever interval they are stepped, so the statistics do not depend on the
estimator rate: ``b_k+1 = a b_k + sigma sqrt(1 - a^2) n_k``, ``a = exp(-dt / tau)``; they start in their
stationary distribution. The position's are then low-passed (``position_smooth_s``; PX4 SIH's position
error changes at 0.08-0.10 m/s rms over 0.2 s in x and y and 0.10-0.13 m/s in z, not as a raw
Gauss-Markov path sampled at 250 Hz would; a low-passed one changes at sigma / sqrt(T tau)).

Two configurations: ``PX4_SIH_ESTIMATE_ERROR``, every airframe's default (the height errors only), and
``SIH_EKF2_ESTIMATE_ERROR``, the ``sihsim_quadx`` airframe's (every axis; ``estimate_error_for``).

Seeded (its own random stream: the white noise and the gusts draw the same numbers with or without it).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from sim_bridge.frames import Quat, Vec3, quat_of_rotvec


@dataclass(frozen=True)
class EstimateErrorConfig:
    z_offset_range_m: tuple[float, float] = (0.0, 0.0)  # boot offset of z, uniform in [lo, hi]
    position_sigma_m: Vec3 = (0.0, 0.0, 0.0)  # Gauss-Markov wander of x, y, z (1 sigma)
    position_tau_s: Vec3 = (10.0, 10.0, 10.0)
    # the wander low-passed with this time constant (0: not): EKF2's position error is smooth at short
    # time scales (its position integrates its velocity between GPS fixes); sigma stays the stationary one
    position_smooth_s: Vec3 = (0.0, 0.0, 0.0)
    air_velocity_sigma_mps: Vec3 = (0.0, 0.0, 0.0)  # Gauss-Markov error of vx, vy, vz in the air
    air_velocity_tau_s: Vec3 = (0.5, 0.5, 0.5)
    # the velocity error low-passed likewise (0: not): EKF2's velocity error is smooth at short time scales
    air_velocity_smooth_s: Vec3 = (0.0, 0.0, 0.0)
    air_vz_bias_mps: float = 0.0  # vertical velocity bias in the air (NED, negative = reads climbing)
    air_z_shift_m: float = 0.0  # height error in the air minus on the ground (NED, negative = reads high)
    air_tau_s: float = 2.0  # fade-in/out of the in-air errors
    # in the air: Gauss-Markov error of the attitude estimate, a rotation about NED x, y (tilt) and z (yaw)
    air_attitude_sigma_rad: Vec3 = (0.0, 0.0, 0.0)
    air_attitude_tau_s: float = 2.0

    def __post_init__(self) -> None:
        lo, hi = self.z_offset_range_m
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"z_offset_range_m must be finite with lo <= hi, got {self.z_offset_range_m!r}")
        for name in ("position_sigma_m", "air_velocity_sigma_mps", "air_attitude_sigma_rad"):
            value = getattr(self, name)
            if len(value) != 3 or not all(math.isfinite(c) and c >= 0.0 for c in value):
                raise ValueError(f"{name} must be 3 finite numbers >= 0, got {value!r}")
        for name in ("position_tau_s", "air_velocity_tau_s"):
            value = getattr(self, name)
            if len(value) != 3 or not all(math.isfinite(c) and c > 0.0 for c in value):
                raise ValueError(f"{name} must be 3 finite numbers > 0, got {value!r}")
        for name in ("air_tau_s", "air_attitude_tau_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {getattr(self, name)!r}")
        for name in ("position_smooth_s", "air_velocity_smooth_s"):
            ts = getattr(self, name)
            if len(ts) != 3 or not all(math.isfinite(c) and c >= 0.0 for c in ts):
                raise ValueError(f"{name} must be 3 finite numbers >= 0, got {ts!r}")
        for name in ("air_vz_bias_mps", "air_z_shift_m"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")

    @property
    def active(self) -> bool:
        return bool(
            self.z_offset_range_m != (0.0, 0.0)
            or any(self.position_sigma_m)
            or any(self.air_velocity_sigma_mps)
            or any(self.air_attitude_sigma_rad)
            or self.air_vz_bias_mps
            or self.air_z_shift_m
        )


class EstimateError:
    """The current error of the estimate: :meth:`step` advances it to time t, then ``position_m`` and
    ``velocity_mps`` hold it (NED, m and m/s), ``attitude_q`` the attitude estimate's error (the estimate
    is ``attitude_q * q_true``)."""

    def __init__(self, config: EstimateErrorConfig, seed: int) -> None:
        self.config = config
        self._rng = random.Random(seed * 104729 + 17)
        lo, hi = config.z_offset_range_m
        self.z_offset_m = lo + (hi - lo) * self._rng.random()
        self._tau = (*config.position_tau_s, *config.air_velocity_tau_s, *(config.air_attitude_tau_s,) * 3)
        # a Gauss-Markov process (sigma1, tau) low-passed with T has the variance sigma1^2 tau / (tau + T):
        # the position's driving processes get sigma1 = sigma sqrt((tau + T) / tau), so it keeps sigma
        self._smooth_s = (*config.position_smooth_s, *config.air_velocity_smooth_s)
        gain = [math.sqrt((tau + ts) / tau) for tau, ts in zip(self._tau[:6], self._smooth_s, strict=True)]
        sig6 = (*config.position_sigma_m, *config.air_velocity_sigma_mps)
        self._sigma = tuple(s * k for s, k in zip(sig6, gain, strict=True))
        self._sigma += config.air_attitude_sigma_rad
        self._active = tuple(i for i, s in enumerate(self._sigma) if s > 0.0)
        # the attitude's processes (6..8) draw from their own stream: the others' paths do not depend on them
        self._att_rng = random.Random(seed * 7907 + 29)
        self._gauss = [self._rng.gauss] * 6 + [self._att_rng.gauss] * 3
        self._b = [s * self._gauss[i](0.0, 1.0) if s > 0.0 else 0.0 for i, s in enumerate(self._sigma)]
        self._p = [self._b[i] / gain[i] for i in range(6)]  # the smoothed position and velocity wanders
        self._smooth_a = [0.0] * 6
        self._air = 0.0  # 0 on the ground .. 1 in the air
        self._t_s: float | None = None
        self._dt = -1.0
        self._ab: list[tuple[float, float]] = []
        self._air_a = 0.0
        self.position_m: Vec3 = (0.0, 0.0, 0.0)
        self.velocity_mps: Vec3 = (0.0, 0.0, 0.0)
        self.attitude_q: Quat = (1.0, 0.0, 0.0, 0.0)
        self._publish()

    def step(self, t_s: float, in_air: bool) -> None:
        if self._t_s is None:
            self._t_s = t_s
            return
        dt = t_s - self._t_s
        if dt <= 0.0:
            return
        self._t_s = t_s
        if abs(dt - self._dt) > 1e-9:  # the coefficients of the exact discretisation, cached per interval
            self._dt = dt
            self._ab = []
            for s, tau in zip(self._sigma, self._tau, strict=True):
                a = math.exp(-dt / tau)
                self._ab.append((a, s * math.sqrt(1.0 - a * a)))
            self._air_a = math.exp(-dt / self.config.air_tau_s)
            self._smooth_a = [math.exp(-dt / ts) if ts > 0.0 else 0.0 for ts in self._smooth_s]
        g = self._gauss
        b, ab = self._b, self._ab
        for i in self._active:
            a, k = ab[i]
            b[i] = a * b[i] + k * g[i](0.0, 1.0)
        sa, p = self._smooth_a, self._p
        for i in range(6):
            p[i] = sa[i] * p[i] + (1.0 - sa[i]) * b[i]
        target = 1.0 if in_air else 0.0
        self._air = target + (self._air - target) * self._air_a
        self._publish()

    def _publish(self) -> None:
        b, p = self._b, self._p
        f = self._air
        self.position_m = (p[0], p[1], p[2] + self.z_offset_m + f * self.config.air_z_shift_m)
        self.velocity_mps = (f * p[3], f * p[4], f * (p[5] + self.config.air_vz_bias_mps))
        if b[6] or b[7] or b[8]:
            self.attitude_q = quat_of_rotvec((f * b[6], f * b[7], f * b[8]))


# The default of every airframe: PX4 v1.16 SIH's height errors as benchmarks/fidelity.py first measured
# them (a boot offset, a slow height wander, the in-air vz bias); horizontally only SimConfig's white noise.
PX4_SIH_ESTIMATE_ERROR = EstimateErrorConfig(
    z_offset_range_m=(-0.4, 0.5),
    position_sigma_m=(0.0, 0.0, 0.17),
    position_tau_s=(10.0, 10.0, 10.0),
    air_velocity_sigma_mps=(0.0, 0.0, 0.05),
    air_velocity_tau_s=(0.5, 0.5, 0.5),
    air_vz_bias_mps=-0.2,
    air_tau_s=2.0,
)

# The sihsim_quadx airframe's: EKF2 on SIH in every axis, as measured against SIH's ground truth with
# benchmarks/px4_figure8.py (figure-8, 9 flights, and hover; the per-axis values are one noise
# realisation: lockstep SIH seeds its sensor noise the same at every boot) and benchmarks/fidelity.py,
# docs/benchmarks.md "Real PX4". Not the default of the other airframes: flown with the default gains on
# quad_x_2kg, hover then leaves 0.3 m of error against the estimate (0.12 m on PX4 SIH with its profile).
SIH_EKF2_ESTIMATE_ERROR = EstimateErrorConfig(
    z_offset_range_m=(-0.4, 0.5),
    position_sigma_m=(0.12, 0.26, 0.17),
    position_tau_s=(2.0, 4.0, 4.0),
    position_smooth_s=(2.0, 2.0, 0.5),
    air_velocity_sigma_mps=(0.2, 0.38, 0.08),
    air_velocity_tau_s=(2.0, 3.0, 0.5),
    # EKF2's velocity error on SIH changes by 0.014 / 0.032 / 0.025 m/s rms over 0.08 s and 0.03 / 0.058 /
    # 0.043 over 0.2 s (figure-8, 4 flights); a raw Gauss-Markov path 2-4x as fast (docs/benchmarks.md)
    air_velocity_smooth_s=(0.7, 0.4, 0.2),
    air_vz_bias_mps=-0.2,
    air_z_shift_m=-0.35,
    air_tau_s=2.0,
    # EKF2's attitude against SIH's truth over the track of figure-8 flights (docs/benchmarks.md "Real PX4",
    # 2026-12-16 19:00): tilt 1.2-1.3 deg std per axis about a mean of 0.6-1.5 deg, yaw 4-4.4 deg std about
    # +4..+5 deg, all decorrelating (1/e) in 1.7-2.5 s
    air_attitude_sigma_rad=(math.radians(1.5), math.radians(1.5), math.radians(5.0)),
    air_attitude_tau_s=2.0,
)


def estimate_error_for(airframe: str) -> EstimateErrorConfig:
    """The estimate error a sim_bridge with this airframe gets by default."""
    return SIH_EKF2_ESTIMATE_ERROR if airframe == "sihsim_quadx" else PX4_SIH_ESTIMATE_ERROR


def white_noise_for(airframe: str) -> tuple[float, float]:
    """The white noise (position m, velocity m/s, 1 sigma per 250 Hz sample) a sim_bridge with this
    airframe adds by default. sihsim_quadx: EKF2's output on SIH is smooth from sample to sample (its
    second difference at 50 Hz: 0.001-0.004 m and 0.007-0.02 m/s rms, i.e. about 0.0015 m and 0.006 m/s
    of white noise; docs/benchmarks.md "Real PX4"); every other airframe keeps SimConfig's 0.01 and 0.02."""
    return (0.0015, 0.006) if airframe == "sihsim_quadx" else (0.01, 0.02)
