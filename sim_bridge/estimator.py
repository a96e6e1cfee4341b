"""PURE estimate error beyond the white noise the compiled estimator adds: what makes PX4's EKF2 output
differ from the truth on SIH (measured with benchmarks/fidelity.py, docs/benchmarks.md).

* a boot offset of the estimated z, drawn once per boot uniformly from ``z_offset_range_m`` (EKF2's
  height origin from baro/GPS: PX4 SIH reads -0.4..+0.5 m on the ground between boots);
* a slow wander per axis of the position (PX4 SIH: the height error wanders over +-0.5 m in a minute);
* in the air only (EKF2 fuses zero velocity at rest): a velocity error of its own per axis and a bias of
  the vertical velocity (PX4 SIH hovers with an estimated vz of -0.13..-0.25 m/s while the truth is
  ~0), both faded in and out with ``air_tau_s`` after take-off and touchdown.

The wanders are first-order Gauss-Markov processes (standard deviation ``sigma``, time constant ``tau``)
discretised exactly at whatever interval they are stepped, so the statistics do not depend on the
estimator rate: ``b_k+1 = a b_k + sigma sqrt(1 - a^2) n_k``, ``a = exp(-dt / tau)``; they start in their
stationary distribution.

Seeded (its own random stream: the white noise and the gusts draw the same numbers with or without it).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from sim_bridge.frames import Vec3


@dataclass(frozen=True)
class EstimateErrorConfig:
    z_offset_range_m: tuple[float, float] = (0.0, 0.0)  # boot offset of z, uniform in [lo, hi]
    position_sigma_m: Vec3 = (0.0, 0.0, 0.0)  # Gauss-Markov wander of x, y, z (1 sigma)
    position_tau_s: float = 10.0
    air_velocity_sigma_mps: Vec3 = (0.0, 0.0, 0.0)  # Gauss-Markov error of vx, vy, vz in the air
    air_velocity_tau_s: float = 0.5
    air_vz_bias_mps: float = 0.0  # vertical velocity bias in the air (NED, negative = reads climbing)
    air_tau_s: float = 2.0  # fade-in/out of the in-air errors

    def __post_init__(self) -> None:
        lo, hi = self.z_offset_range_m
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"z_offset_range_m must be finite with lo <= hi, got {self.z_offset_range_m!r}")
        for name in ("position_sigma_m", "air_velocity_sigma_mps"):
            value = getattr(self, name)
            if len(value) != 3 or not all(math.isfinite(c) and c >= 0.0 for c in value):
                raise ValueError(f"{name} must be 3 finite numbers >= 0, got {value!r}")
        for name in ("position_tau_s", "air_velocity_tau_s", "air_tau_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if not math.isfinite(self.air_vz_bias_mps):
            raise ValueError(f"air_vz_bias_mps must be finite, got {self.air_vz_bias_mps!r}")

    @property
    def active(self) -> bool:
        return bool(
            self.z_offset_range_m != (0.0, 0.0)
            or any(self.position_sigma_m)
            or any(self.air_velocity_sigma_mps)
            or self.air_vz_bias_mps
        )


class EstimateError:
    """The current error of the estimate: :meth:`step` advances it to time t, then ``position_m`` and
    ``velocity_mps`` hold it (NED, m and m/s)."""

    def __init__(self, config: EstimateErrorConfig, seed: int) -> None:
        self.config = config
        self._rng = random.Random(seed * 104729 + 17)
        lo, hi = config.z_offset_range_m
        self.z_offset_m = lo + (hi - lo) * self._rng.random()
        self._sigma = (*config.position_sigma_m, *config.air_velocity_sigma_mps)
        self._tau = (config.position_tau_s,) * 3 + (config.air_velocity_tau_s,) * 3
        self._active = tuple(i for i, s in enumerate(self._sigma) if s > 0.0)
        self._b = [s * self._rng.gauss(0.0, 1.0) if s > 0.0 else 0.0 for s in self._sigma]
        self._air = 0.0  # 0 on the ground .. 1 in the air
        self._t_s: float | None = None
        self._dt = -1.0
        self._ab: list[tuple[float, float]] = []
        self._air_a = 0.0
        self.position_m: Vec3 = (0.0, 0.0, 0.0)
        self.velocity_mps: Vec3 = (0.0, 0.0, 0.0)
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
        g = self._rng.gauss
        b, ab = self._b, self._ab
        for i in self._active:
            a, k = ab[i]
            b[i] = a * b[i] + k * g(0.0, 1.0)
        target = 1.0 if in_air else 0.0
        self._air = target + (self._air - target) * self._air_a
        self._publish()

    def _publish(self) -> None:
        b = self._b
        f = self._air
        self.position_m = (b[0], b[1], b[2] + self.z_offset_m)
        self.velocity_mps = (f * b[3], f * b[4], f * (b[5] + self.config.air_vz_bias_mps))


# PX4 v1.16 SIH (sihsim_quadx), EKF2 defaults, as benchmarks/fidelity.py measures it (horizontal errors
# were not measured: only the white noise of SimConfig acts there)
PX4_SIH_ESTIMATE_ERROR = EstimateErrorConfig(
    z_offset_range_m=(-0.4, 0.5),
    position_sigma_m=(0.0, 0.0, 0.17),
    position_tau_s=10.0,
    air_velocity_sigma_mps=(0.0, 0.0, 0.05),
    air_velocity_tau_s=0.5,
    air_vz_bias_mps=-0.2,
    air_tau_s=2.0,
)
