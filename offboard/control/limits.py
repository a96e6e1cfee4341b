"""PX4's acceleration limits (mc_pos_control PositionControl::_accelerationControl) for every variant (pure).

The arithmetic is one copy, compiled: kernel/common.py ``limit_accel``; ``limit_accel`` here packs an
AccelLimits into the kernel's controller-level block and calls it (the paper variant and tests use it; the
compiled steps call the kernel directly).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from offboard.control.config import G_MPS2, PositionControllerConfig
from offboard.control.kernel import common as _kc


@dataclass(frozen=True)
class AccelLimits:
    tilt_max_rad: float = math.radians(45.0)
    hover_thrust: float = 0.5
    thr_min: float = 0.12
    thr_max: float = 1.0
    thr_xy_margin: float = 0.3
    g_mps2: float = G_MPS2
    decouple: bool = True

    @staticmethod
    def of(cfg: PositionControllerConfig) -> AccelLimits:
        return AccelLimits(
            cfg.tilt_max_rad,
            cfg.hover_thrust,
            cfg.thr_min,
            cfg.thr_max,
            cfg.thr_xy_margin,
            cfg.g_mps2,
            cfg.acc_decouple,
        )


def limits_values(lim: AccelLimits | None) -> list[float]:
    """AccelLimits (None: off) as the controller-level block of a kernel's ``par`` (kernel/layout.py L_*)."""
    if lim is None:
        return [0.0, math.radians(45.0), 0.5, 0.12, 1.0, 0.3, G_MPS2, 1.0]
    v = [1.0, lim.tilt_max_rad, lim.hover_thrust, lim.thr_min, lim.thr_max, lim.thr_xy_margin, lim.g_mps2]
    return [float(x) for x in v] + [1.0 if lim.decouple else 0.0]


def limit_accel(ax: float, ay: float, az: float, lim: AccelLimits) -> tuple[float, float, float, bool]:
    """The setpoint PX4 would not alter (kernel/common.py ``limit_accel``): (ax, ay, az, saturated)."""
    x, y, z, sat = _kc.limit_accel(float(ax), float(ay), float(az), np.array(limits_values(lim)))
    return float(x), float(y), float(z), bool(sat)
