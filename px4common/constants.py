"""Physical constants, SI units."""

from __future__ import annotations

G_MPS2 = 9.80665  # standard gravity [m/s^2] (PX4's CONSTANTS_ONE_G)
