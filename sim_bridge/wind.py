"""PURE disturbances: none, constant wind, gusts, and the paper's acceleration disturbance d_v(t).

A disturbance gives two things at time t: the air velocity over ground (NED, m/s; it acts through the
plant's body drag) and an extra specific force (NED, m/s^2; added straight to the acceleration, the way
the paper's ``d_v`` enters eq. (56)). Models combine by summing both. Every random model takes a seed and
is reproducible.

Adding a disturbance: one :class:`Disturbance` subclass and one :func:`register` call naming it, with its
one-line help and a factory from the shared :class:`DisturbanceOptions` (what the CLI and SimConfig set).
``parse_disturbance``, ``make_disturbance`` and ``sim-bridge --help`` read the registry.

Gusts: a first-order Gauss-Markov process per axis (the Dryden spectrum's low-order approximation),
time constant ``L / V`` with the MIL-F-8785C low-altitude turbulence lengths at a few metres height, updated
at ``update_hz`` and held between updates. Discretised exactly: ``x_k+1 = a x_k + sigma sqrt(1 - a^2) n_k``,
``a = exp(-dt / tau)``, so its standard deviation is ``sigma`` at any update rate.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass

from sim_bridge.frames import Vec3

ZERO3: Vec3 = (0.0, 0.0, 0.0)


class Disturbance:
    """Base: no disturbance."""

    def sample(self, t_s: float) -> tuple[Vec3, Vec3]:
        """(wind_ned_mps, accel_ned_mps2) at time t_s. Called with non-decreasing t_s."""
        return ZERO3, ZERO3


@dataclass
class ConstantWind(Disturbance):
    wind_ned_mps: Vec3 = (0.0, 0.0, 0.0)

    def sample(self, t_s: float) -> tuple[Vec3, Vec3]:
        return self.wind_ned_mps, ZERO3


@dataclass(frozen=True)
class DisturbanceOptions:
    """What the factories may read: the CLI's and SimConfig's disturbance settings."""

    wind_ned_mps: Vec3 = (0.0, 0.0, 0.0)
    seed: int = 0
    gust_sigma_mps: float = 1.0
    paper_scale: float = 1.0


@dataclass(frozen=True)
class DisturbanceKind:
    help: str
    factory: Callable[[DisturbanceOptions], Disturbance]


# name -> kind, in registration order (the order of the CLI help)
DISTURBANCES: dict[str, DisturbanceKind] = {}


def register(name: str, help: str, factory: Callable[[DisturbanceOptions], Disturbance]) -> None:
    """Make a disturbance selectable by name (``--disturbance NAME``, SimConfig.disturbance)."""
    if name == "none" or name in DISTURBANCES or not name.isidentifier():
        raise ValueError(f"disturbance name {name!r} is taken or not an identifier")
    DISTURBANCES[name] = DisturbanceKind(help, factory)


register(
    "wind",
    "constant wind (--wind N,E,D in m/s)",
    lambda o: ConstantWind((float(o.wind_ned_mps[0]), float(o.wind_ned_mps[1]), float(o.wind_ned_mps[2]))),
)


class Gusts(Disturbance):
    """Filtered-noise turbulence (Dryden-type, first order) on the air velocity."""

    def __init__(
        self,
        seed: int = 0,
        sigma_horizontal_mps: float = 1.0,
        sigma_vertical_mps: float = 0.5,
        tau_horizontal_s: float = 2.0,
        tau_vertical_s: float = 1.0,
        update_hz: float = 100.0,
    ) -> None:
        # Defaults: light turbulence (MIL-F-8785C "light": sigma_w ~ 0.1 * W20 with W20 = 15 kn -> ~0.8
        # m/s); tau = L/V with L ~ 10-20 m at low altitude and V ~ 5-10 m/s relative airspeed.
        for name, value in (
            ("sigma_horizontal_mps", sigma_horizontal_mps),
            ("sigma_vertical_mps", sigma_vertical_mps),
        ):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"gusts: {name} must be finite and >= 0, got {value!r}")
        for name, value in (
            ("tau_horizontal_s", tau_horizontal_s),
            ("tau_vertical_s", tau_vertical_s),
            ("update_hz", update_hz),
        ):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"gusts: {name} must be finite and > 0, got {value!r}")
        self._rng = random.Random(seed)
        self._sigma = (sigma_horizontal_mps, sigma_horizontal_mps, sigma_vertical_mps)
        self._tau = (tau_horizontal_s, tau_horizontal_s, tau_vertical_s)
        self._dt = 1.0 / update_hz
        self._a = tuple(math.exp(-self._dt / tau) for tau in self._tau)
        self._b = tuple(s * math.sqrt(1.0 - a * a) for s, a in zip(self._sigma, self._a, strict=True))
        # start in the stationary distribution
        self._x = [self._rng.gauss(0.0, s) for s in self._sigma]
        self._t_next = 0.0
        self._value: Vec3 = (self._x[0], self._x[1], self._x[2])

    def sample(self, t_s: float) -> tuple[Vec3, Vec3]:
        if t_s < self._t_next:  # held between updates (most calls)
            return self._value, ZERO3
        if t_s >= self._t_next:
            n = 0
            while t_s >= self._t_next and n < 1000:
                for i in range(3):
                    self._x[i] = self._a[i] * self._x[i] + self._b[i] * self._rng.gauss(0.0, 1.0)
                self._t_next += self._dt
                n += 1
            if t_s >= self._t_next:  # a very long jump: restart the schedule
                self._t_next = t_s + self._dt
            self._value = (self._x[0], self._x[1], self._x[2])
        return self._value, ZERO3


register(
    "gusts",
    "Dryden-type turbulence on the air velocity (--gust-sigma, seeded by --seed)",
    lambda o: Gusts(
        seed=o.seed, sigma_horizontal_mps=o.gust_sigma_mps, sigma_vertical_mps=0.5 * o.gust_sigma_mps
    ),
)


class PaperDisturbance(Disturbance):
    """d_v(t) of the paper's Example 2 (eq. (56)-(58), docs/method.md), an acceleration in m/s^2 on each
    NED axis.

    d_v = [sin 4t + cos 2t - sin t, cos 4t + sin 2t - cos t, sin 3t cos 2t - cos t]; t in seconds from
    ``t0_s`` (the disturbance's own start; before it, zero). ``scale`` multiplies it (1 = the paper's).
    """

    def __init__(self, scale: float = 1.0, t0_s: float = 0.0) -> None:
        if not math.isfinite(scale):
            raise ValueError(f"paper disturbance: scale must be finite, got {scale!r}")
        self.scale = scale
        self.t0_s = t0_s

    def sample(self, t_s: float) -> tuple[Vec3, Vec3]:
        t = t_s - self.t0_s
        if t < 0.0:
            return ZERO3, ZERO3
        k = self.scale
        s = math.sin
        c = math.cos
        c1, c2 = c(t), c(2 * t)  # each computed once (the same numbers as computing them twice)
        return ZERO3, (
            k * (s(4 * t) + c2 - s(t)),
            k * (c(4 * t) + s(2 * t) - c1),
            k * (s(3 * t) * c2 - c1),
        )


register(
    "paper",
    "the acceleration disturbance d_v(t) of the paper's Example 2 (--paper-scale)",
    lambda o: PaperDisturbance(scale=o.paper_scale),
)


WIND_ONLY = (ConstantWind, Gusts)  # models whose acceleration is always zero
ACCEL_ONLY = (PaperDisturbance,)  # models whose air velocity is always zero


class Combined(Disturbance):
    """The sum of ``parts``. The built-in models that give only a wind or only an acceleration add only
    that (adding their zeros would not change a sum that starts at 0.0: the same numbers, fewer steps)."""

    def __init__(self, parts: list[Disturbance]) -> None:
        self.parts = parts
        # (sample, 1: add its wind, 2: add its acceleration), in the parts' order (the sums' order)
        self._parts = [
            (p.sample, 1 if type(p) in WIND_ONLY else 2 if type(p) in ACCEL_ONLY else 3) for p in parts
        ]

    def sample(self, t_s: float) -> tuple[Vec3, Vec3]:
        wn = we = wd = an = ae = ad = 0.0
        for sample, kind in self._parts:
            w, acc = sample(t_s)
            if kind & 1:
                wn += w[0]
                we += w[1]
                wd += w[2]
            if kind & 2:
                an += acc[0]
                ae += acc[1]
                ad += acc[2]
        return (wn, we, wd), (an, ae, ad)


def disturbance_names() -> tuple[str, ...]:
    return ("none", *DISTURBANCES)


def parse_disturbance(spec: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """'none', a registered name or a '+'/','-joined combination -> normalised names."""
    if isinstance(spec, str):
        items = [s.strip() for s in spec.replace("+", ",").split(",")]
    else:
        items = [str(s).strip() for s in spec]
    names: list[str] = []
    for item in items:
        if not item:
            continue
        if item != "none" and item not in DISTURBANCES:
            raise ValueError(
                f"unknown disturbance {item!r} (choose from {', '.join(disturbance_names())}, "
                f"combined with '+')"
            )
        if item != "none" and item not in names:
            names.append(item)
    return tuple(names)


def make_disturbance(
    names: tuple[str, ...],
    *,
    wind_ned_mps: Vec3 = (0.0, 0.0, 0.0),
    seed: int = 0,
    gust_sigma_mps: float = 1.0,
    paper_scale: float = 1.0,
) -> Disturbance:
    options = DisturbanceOptions(wind_ned_mps, seed, gust_sigma_mps, paper_scale)
    parts = [DISTURBANCES[name].factory(options) for name in names if name in DISTURBANCES]
    if not parts:
        return Disturbance()
    if len(parts) == 1:
        return parts[0]
    return Combined(parts)


DISTURBANCE_NAMES = disturbance_names()  # the built-in ones (disturbance_names() also sees later ones)


# --- PX4 SIH's wind: SIH_WIND_N / SIH_WIND_E -------------------------------------------------------------
#
# PX4 SIH (the archive in docs/px4.md, and upstream PX4 from v1.18) takes a horizontal wind as two
# parameters in the meteorological "from" convention: SIH_WIND_N = 3 is a 3 m/s wind blowing FROM the north,
# so the air moves south and pushes the vehicle south. The air's velocity over ground (what this module's
# models and the plant call "wind") is the opposite: air_ned = (-SIH_WIND_N, -SIH_WIND_E, 0). SIH's
# multicopter drag is F = -SIH_KDV * (v_ned + wind_from) = -SIH_KDV * (v_ned - air_ned), the plant's linear
# drag with sihsim_quadx's isotropic 1 N/(m/s).


def sih_wind_from(air_ned_mps: Vec3) -> tuple[float, float]:
    """(SIH_WIND_N, SIH_WIND_E) of an air velocity over ground (NED, m/s): the direction it blows FROM."""
    return (-air_ned_mps[0], -air_ned_mps[1])


def air_of_sih_wind(wind_n_mps: float, wind_e_mps: float) -> Vec3:
    """The air's velocity over ground (NED, m/s) of SIH_WIND_N / SIH_WIND_E (no vertical wind in SIH)."""
    return (-wind_n_mps, -wind_e_mps, 0.0)


class SihWind(Disturbance):
    """``inner`` as PX4 SIH can fly it: a horizontal wind only, acting through the linear drag.

    The wind's horizontal part is kept; an acceleration disturbance (the paper's d_v) becomes the wind whose
    drag is the same force: with F = -k (v - w), an extra wind w adds k w, so ``w = m d_v / k`` (m the mass,
    k SIH_KDV). Exact for a linear isotropic drag (sihsim_quadx, SIH); the vertical parts (vertical gusts,
    d_v's z) are dropped because SIH has no vertical wind. ``k <= 0`` (no drag): the acceleration cannot act
    as a wind and is dropped too."""

    def __init__(self, inner: Disturbance, mass_kg: float, kdv_n_per_mps: float) -> None:
        if not (math.isfinite(mass_kg) and mass_kg > 0.0 and math.isfinite(kdv_n_per_mps)):
            raise ValueError(
                f"SIH wind: mass {mass_kg!r} kg and drag {kdv_n_per_mps!r} N/(m/s) must be finite"
            )
        self.inner = inner
        self.mass_kg = float(mass_kg)
        self.kdv_n_per_mps = float(kdv_n_per_mps)
        self._k = self.mass_kg / self.kdv_n_per_mps if self.kdv_n_per_mps > 0.0 else 0.0

    def sample(self, t_s: float) -> tuple[Vec3, Vec3]:
        w, a = self.inner.sample(t_s)
        k = self._k
        return (w[0] + k * a[0], w[1] + k * a[1], 0.0), ZERO3

    def wind_from(self, t_s: float) -> tuple[float, float]:
        """(SIH_WIND_N, SIH_WIND_E) at t_s: what PX4 is to be given (call with non-decreasing t_s)."""
        air, _ = self.sample(t_s)
        return sih_wind_from(air)
