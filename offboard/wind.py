"""PURE wind for PX4 SIH: a flight's disturbance as a schedule of SIH_WIND_N / SIH_WIND_E, and what the
vehicle felt, estimated from the simulator's ground truth.

The schedule (``WindSpec.schedule``) is a function of time, the spec and its seed: sim_bridge's own models
(sim_bridge/wind.py: a steady wind, Dryden-type gusts, the paper's d_v) through ``SihWind``, which keeps
what SIH can fly: the horizontal wind, and the paper's d_v as the wind whose drag is the same force
(``w = m d_v / SIH_KDV``, SIH's drag F = -SIH_KDV (v_ned + wind_from)). Horizontal only: SIH has no vertical
wind, so the vertical gusts and d_v's z are not flown. sim_bridge's ``sihsim_quadx`` applies the very same
profile (its Airframe.sih_wind), so one spec flies the same on both.

Convention, everywhere here: ``*_from_ne_mps`` is PX4's SIH_WIND_N / SIH_WIND_E, the direction the wind
blows FROM (N = 3 pushes the vehicle south); ``air_ned_mps`` is the air's velocity over ground, the opposite.

What the vehicle felt (``FeltWind``): with the thrust along body -z, SIH's drag and gravity, over a short
window of truth samples (velocity, attitude),
``T = (m g - SIH_KDV v_z - m a_z) / d_z`` (d = the body z axis in NED) and the external horizontal force
``F_h = m a_h + T d_h = -SIH_KDV (v_h - air_h)``, so ``air_h = v_h + F_h / SIH_KDV``: the wind the physics
applied, measured from the motion alone (not from what was commanded).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from sim_bridge.wind import SihWind, air_of_sih_wind, make_disturbance, sih_wind_from

G_MPS2 = 9.80665
SIH_MASS_KG = 1.0  # PX4 1.16 SIH's sihsim_quadx defaults: SIH_MASS
SIH_KDV = 1.0  # SIH_KDV, N/(m/s)
AIRBORNE_M = 0.3  # FeltWind: this far above the first altitude seen, the vehicle is off the ground
STEP_MPS = 0.02  # commanded values are rounded to this (a new PARAM_SET only when the rounded value changes)
SPEC_HELP = (
    "none, or '+'-joined parts: wind=N[,E] (steady wind in m/s, the direction it blows FROM as PX4's "
    "SIH_WIND_N/E), gusts[=SIGMA] (m/s, default 1), paper[=SCALE] (the paper's d_v, default 1)"
)


@dataclass(frozen=True)
class WindSpec:
    """A flight's disturbance: a steady wind (FROM convention), gusts (horizontal sigma), the paper's d_v
    (scale) and the seed of the gusts."""

    wind_from_ne_mps: tuple[float, float] = (0.0, 0.0)
    gust_sigma_mps: float = 0.0
    paper_scale: float = 0.0
    seed: int = 0

    @property
    def active(self) -> bool:
        return self.wind_from_ne_mps != (0.0, 0.0) or self.gust_sigma_mps > 0.0 or self.paper_scale != 0.0

    def names(self) -> tuple[str, ...]:
        """sim_bridge's disturbance names for this spec."""
        parts = (
            ("paper", self.paper_scale != 0.0),
            ("wind", self.wind_from_ne_mps != (0.0, 0.0)),
            ("gusts", self.gust_sigma_mps > 0.0),
        )
        return tuple(n for n, on in parts if on)

    def schedule(self, mass_kg: float, kdv_n_per_mps: float) -> SihWind:
        """The wind schedule as SIH flies it (``.wind_from(t_s)``: SIH_WIND_N/E at t_s, t_s non-decreasing
        from 0 = the start of the flight)."""
        inner = make_disturbance(
            self.names(),
            wind_ned_mps=air_of_sih_wind(*self.wind_from_ne_mps),
            seed=self.seed,
            gust_sigma_mps=self.gust_sigma_mps,
            paper_scale=self.paper_scale,
        )
        return SihWind(inner, mass_kg, kdv_n_per_mps)

    def describe(self) -> str:
        out = []
        if self.wind_from_ne_mps != (0.0, 0.0):
            n, e = self.wind_from_ne_mps
            out.append(f"wind from N {n:g} E {e:g} m/s ({math.hypot(n, e):.2f} m/s)")
        if self.gust_sigma_mps > 0.0:
            out.append(f"gusts sigma {self.gust_sigma_mps:g} m/s (seed {self.seed})")
        if self.paper_scale != 0.0:
            out.append(f"paper d_v x{self.paper_scale:g} (horizontal, as wind)")
        return ", ".join(out) or "none"

    def sim_bridge_args(self) -> list[str]:
        """sim_bridge's command-line arguments for the same disturbance (its --wind is the air velocity)."""
        names = self.names()
        if not names:
            return ["--disturbance", "none"]
        an, ae, _ = air_of_sih_wind(*self.wind_from_ne_mps)
        return [
            "--disturbance",
            "+".join(names),
            f"--wind={an + 0.0!r},{ae + 0.0!r},0.0",  # one token: a leading minus is not an option
            "--gust-sigma",
            repr(self.gust_sigma_mps if self.gust_sigma_mps > 0.0 else 1.0),
            "--paper-scale",
            repr(self.paper_scale if self.paper_scale != 0.0 else 1.0),
        ]


def _number(part: str, text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        x = math.nan
    if not math.isfinite(x):
        raise ValueError(f"{part}: {text!r} is not a finite number ({SPEC_HELP})")
    return x


def parse_wind_spec(text: str, seed: int = 0) -> WindSpec:
    """``--disturbance`` text -> WindSpec; a ValueError naming the bad part. Bare ``wind`` has no speed: it is
    refused (say ``wind=N,E``); ``wind=N`` is ``wind=N,0``."""
    wind, gust, paper = (0.0, 0.0), 0.0, 0.0
    for part in (p.strip() for p in text.split("+")):
        name, _, value = part.partition("=")
        name = name.strip()
        if name == "none" and not value:
            continue
        if name == "wind":
            nums = [_number(part, v) for v in value.split(",")] if value else []
            if len(nums) == 1:  # wind=N: from the north (as `offboard check` reads it)
                nums.append(0.0)
            if len(nums) != 2 or max(abs(x) for x in nums) > 30.0:
                raise ValueError(
                    f"{part or 'wind'}: expected wind=N,E in m/s, each within +-30 ({SPEC_HELP})"
                )
            wind = (nums[0], nums[1])
        elif name == "gusts":
            gust = _number(part, value) if value else 1.0
            if not 0.0 <= gust <= 10.0:
                raise ValueError(f"{part}: the gust sigma must be in [0, 10] m/s")
        elif name == "paper":
            paper = _number(part, value) if value else 1.0
            if not 0.0 <= paper <= 10.0:
                raise ValueError(f"{part}: the paper's scale must be in [0, 10]")
        else:
            raise ValueError(f"unknown disturbance part {part!r} ({SPEC_HELP})")
    return WindSpec(wind, gust, paper, int(seed))


def spec_of_conditions(c: Mapping[str, float]) -> WindSpec:
    """A campaign run's disturbance (docs/campaigns.md): its sampled wind (the direction ``wind_dir_rad`` is
    where the air moves, sampling.wind_ned_mps), gusts, the paper's scale and the run's simulation seed."""
    s, d = c.get("disturbance.wind_speed_mps", 0.0), c.get("wind_dir_rad", 0.0)
    air = (s * math.cos(d), s * math.sin(d), 0.0)
    wind = sih_wind_from(air) if s > 0.0 else (0.0, 0.0)
    return WindSpec(
        (wind[0] + 0.0, wind[1] + 0.0),
        float(c.get("disturbance.gust_sigma_mps", 0.0)),
        float(c.get("disturbance.paper_scale", 0.0)),
        int(c.get("sim_seed", 0)),
    )


def rounded(wind_from_ne_mps: tuple[float, float], step_mps: float = STEP_MPS) -> tuple[float, float]:
    """The value to command: each component rounded to ``step_mps`` (no -0.0)."""
    n, e = (round(round(x / step_mps) * step_mps, 6) + 0.0 for x in wind_from_ne_mps)
    return (n, e)


# --- what the vehicle felt ---------------------------------------------------------------------------------


def body_z_ned(q_ned_frd: Sequence[float]) -> tuple[float, float, float]:
    """The body z axis (FRD down) in NED: the third column of the rotation of ``q`` = [w, x, y, z]."""
    w, x, y, z = q_ned_frd
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


@dataclass(frozen=True)
class Felt:
    """The horizontal air velocity the vehicle felt (NED, m/s), its FROM form and the external horizontal
    force (N) over the window."""

    air_ne_mps: tuple[float, float]
    force_ne_n: tuple[float, float]

    @property
    def from_ne_mps(self) -> tuple[float, float]:
        return (-self.air_ne_mps[0] + 0.0, -self.air_ne_mps[1] + 0.0)


class FeltWind:
    """The wind the vehicle felt, from truth samples (t_s, velocity NED, attitude, altitude) over the last
    ``window_s`` (module docstring). Valid in the air only (on the ground the contact force is unknown):
    no estimate while any sample of the window is within ``AIRBORNE_M`` of the first altitude seen (the
    vehicle starts on the ground)."""

    def __init__(self, mass_kg: float, kdv_n_per_mps: float, window_s: float = 1.0) -> None:
        self.mass_kg = float(mass_kg)
        self.kdv_n_per_mps = float(kdv_n_per_mps)
        self.window_s = float(window_s)
        self.ground_alt_m: float | None = None
        self._t: deque[float] = deque()
        self._v: deque[tuple[float, float, float]] = deque()
        self._d: deque[tuple[float, float, float]] = deque()
        self._air: deque[bool] = deque()

    def push(
        self, t_s: float, v_ned_mps: Sequence[float], q_ned_frd: Sequence[float], alt_m: float | None = None
    ) -> None:
        """One truth sample; ``alt_m`` (up, any datum) tells the air from the ground (None: in the air)."""
        if self._t and t_s <= self._t[-1]:
            return
        v = (float(v_ned_mps[0]), float(v_ned_mps[1]), float(v_ned_mps[2]))
        if not all(math.isfinite(x) for x in (*v, *q_ned_frd)):
            return
        airborne = True
        if alt_m is not None and math.isfinite(alt_m):
            if self.ground_alt_m is None:
                self.ground_alt_m = float(alt_m)
            airborne = alt_m > self.ground_alt_m + AIRBORNE_M
        self._t.append(float(t_s))
        self._v.append(v)
        self._d.append(body_z_ned(q_ned_frd))
        self._air.append(airborne)
        while self._t[0] < t_s - self.window_s:
            self._t.popleft()
            self._v.popleft()
            self._d.popleft()
            self._air.popleft()

    def estimate(self, min_samples: int = 8) -> Felt | None:
        """None until the window holds ``min_samples`` spanning half of it, all airborne, or without drag."""
        n = len(self._t)
        if n < min_samples or self._t[-1] - self._t[0] < 0.5 * self.window_s or self.kdv_n_per_mps <= 0.0:
            return None
        if not all(self._air):
            return None
        t = np.array(self._t) - self._t[-1]
        v = np.array(self._v)
        d = np.array(self._d)
        a = np.polyfit(t, v, 1)[0]  # the window's acceleration (least squares slope), NED
        m, k = self.mass_kg, self.kdv_n_per_mps
        dz = d[:, 2]
        if np.min(dz) < 0.2:  # tilted past ~78 deg: no estimate
            return None
        thrust = (m * G_MPS2 - k * v[:, 2] - m * a[2]) / dz
        force = m * a[:2] + np.mean(thrust[:, None] * d[:, :2], axis=0)
        air = np.mean(v[:, :2], axis=0) + force / k
        return Felt((float(air[0]), float(air[1])), (float(force[0]), float(force[1])))


def wind_message(
    schedule_t_s: float,
    commanded_from_ne_mps: tuple[float, float],
    echoed_from_ne_mps: tuple[float, float] | None,
    felt: Felt | None,
    sets: int,
    echoes: int,
) -> dict[str, object]:
    """One ``/wind`` message (offboard/recording/topics.py; nulls where nothing is known yet)."""
    nan2 = [math.nan, math.nan]
    n, e = commanded_from_ne_mps
    return {
        "schedule_t_s": schedule_t_s,
        "commanded_from_ne_mps": [n, e],
        "air_ned_mps": [-n + 0.0, -e + 0.0, 0.0],
        "echoed_from_ne_mps": list(echoed_from_ne_mps) if echoed_from_ne_mps is not None else nan2,
        "felt_from_ne_mps": list(felt.from_ne_mps) if felt is not None else nan2,
        "felt_force_ne_n": list(felt.force_ne_n) if felt is not None else nan2,
        "sets": int(sets),
        "echoes": int(echoes),
    }
