"""Envelope feasibility as a verdict: can each envelope channel be kept under the disturbance the flight
flies, on this vehicle? (pure)

The derivation is docs/controller.md, "Feasibility: can the envelope be kept?" (equations (F1)-(F6)); in
short, per NED axis and per channel (position and velocity error):

- the disturbance the flight flies, as an acceleration on the vehicle: the paper's d_v(t) (eq. (56), a sum
  of sines, scaled), steady wind w through the vehicle's linear drag, d = drag_per_s * w (F1, a constant:
  the USDE removes it in steady state, but it takes tilt), and gusts, a first-order Gauss-Markov air
  velocity (sim_bridge/wind.py ``Gusts``) through the same drag (F2, a random process with a known
  spectrum);
- the linear loop of the axis (control/gain.py, (G6)) with the vehicle's lag and dead time turns each into
  an error: the sines into an exact peak over time (F3), the gusts into a standard deviation by integrating
  their spectrum (F4); the estimate's noise adds straight to the error the envelope is judged on;
- the peak over the track of the random part: its largest of n samples (n the control steps of the
  track) at the 99 % quantile, ~4.4 standard deviations for 800 steps (F5);
- the peak error is evaluated twice: at the nominal gains (what the loop gives while the error is well
  inside, the barrier idle) and at the barrier's gain ceiling (the most the barrier may ever add). Against
  the final half-width h of the channel (F6): keepable when the nominal loop already stays inside
  (``margin = 1 - e_nominal / h > 0``), not keepable when even the ceiling gains leave the envelope, and
  marginal between (the barrier must do the work, the outcome is not certain);
- the acceleration the vehicle must give (the reference's peak plus the disturbance's) against its tilt
  and thrust limits: beyond them no controller keeps the axis's channels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from statistics import NormalDist
from typing import Any, NamedTuple

import numpy as np

from offboard.control.gain import AxisLoop

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)
CHANNELS = ("px", "py", "pz", "vx", "vy", "vz")
KEEPABLE, MARGINAL, NOT_KEEPABLE = "keepable", "marginal", "not_keepable"
# sim_bridge's Gusts: horizontal sigma and tau 2 s, vertical half the sigma and tau 1 s (sim_bridge/wind.py)
GUST_TAU_S: Vec3 = (2.0, 2.0, 1.0)
GUST_SIGMA_FACTOR: Vec3 = (1.0, 1.0, 0.5)
G_MPS2 = 9.80665


@dataclass(frozen=True)
class FlownDisturbance:
    """What the flight flies: the paper's d_v(t) scaled (0: off), a steady wind (air velocity over ground,
    NED, m/s: sim_bridge's convention; only its magnitude per axis matters here) and gusts (1 sigma, m/s)."""

    paper_scale: float = 0.0
    wind_ned_mps: Vec3 = ZERO3
    gust_sigma_mps: float = 0.0

    def describe(self) -> str:
        parts = []
        if self.paper_scale > 0.0:
            parts.append("paper d_v" + (f" x{self.paper_scale:g}" if self.paper_scale != 1.0 else ""))
        w = math.hypot(self.wind_ned_mps[0], self.wind_ned_mps[1])
        if w > 0.0 or self.wind_ned_mps[2] != 0.0:
            parts.append(f"wind {math.hypot(w, self.wind_ned_mps[2]):.2g} m/s")
        if self.gust_sigma_mps > 0.0:
            parts.append(f"gusts sigma {self.gust_sigma_mps:g} m/s")
        return " + ".join(parts) or "none"


def parse_flown(spec: str) -> FlownDisturbance:
    """A disturbance SPEC as ``offboard demo --disturbance`` takes it: ``none``, or names joined by '+'
    (``paper``, ``wind``, ``gusts``), each optionally ``=VALUE``: ``paper=0.5`` (the scale, default 1),
    ``wind=3`` (m/s from the north) or ``wind=3,1.5`` (N, E air velocity, m/s; default 0: sim_bridge's
    ``--wind`` default), ``gusts=0.5`` (sigma m/s, default 1: sim_bridge's ``--gust-sigma``). ValueError
    names the bad part."""
    paper, wind, gust = 0.0, ZERO3, 0.0
    joined = spec if "=" in spec else spec.replace(",", "+")  # demo also takes "paper,wind"
    for raw in joined.split("+"):
        item = raw.strip()
        name, _, val = item.partition("=")
        name = name.strip()
        if name in ("", "none"):
            continue
        try:
            nums = [float(x) for x in val.split(",")] if val.strip() else []
        except ValueError:
            raise ValueError(f"{item!r}: {val!r} is not a number (or N,E)") from None
        if not all(math.isfinite(x) for x in nums) or len(nums) > (2 if name == "wind" else 1):
            raise ValueError(f"{item!r}: expected {'N[,E]' if name == 'wind' else 'one number'}")
        if name == "paper":
            paper = nums[0] if nums else 1.0
        elif name == "wind":
            wind = (nums[0], nums[1] if len(nums) > 1 else 0.0, 0.0) if nums else ZERO3
        elif name == "gusts":
            gust = nums[0] if nums else 1.0
        else:
            raise ValueError(
                f"unknown disturbance {name!r} (choose from none, paper, wind, gusts, joined by +)"
            )
        if paper < 0.0 or gust < 0.0:
            raise ValueError(f"{item!r}: must be >= 0")
    return FlownDisturbance(paper, wind, gust)


@dataclass(frozen=True)
class VehicleModel:
    """What the verdict needs of the vehicle beyond the loop: linear drag per axis (1/s, drag force / mass /
    air speed: the profile's ``drag_per_s``), quadratic drag (1/m, force / mass / air speed^2, where the
    airframe is known: sim_bridge's), the estimate's noise (1 sigma) and the acceleration limits (the
    plan's tilt and thrust limits, the true hover thrust)."""

    drag_per_s: Vec3
    position_noise_m: Vec3
    velocity_noise_mps: Vec3
    tilt_max_deg: float = 35.0
    hover_thrust: float = 0.5
    thr_min: float = 0.12
    thr_max: float = 1.0
    drag_quadratic_per_m: Vec3 = ZERO3
    name: str = ""

    def drag_slope_per_s(self, axis: int, wind_mps: float) -> float:
        """(F2): d(drag accel)/d(air speed) at the steady air speed |wind| on one axis."""
        return self.drag_per_s[axis] + 2.0 * self.drag_quadratic_per_m[axis] * abs(wind_mps)

    def drag_accel_mps2(self, axis: int, wind_mps: float) -> float:
        """(F1): the steady drag acceleration a wind of ``wind_mps`` gives one axis of a vehicle at rest."""
        w = abs(wind_mps)
        return self.drag_per_s[axis] * w + self.drag_quadratic_per_m[axis] * w * w

    def accel_available_mps2(self) -> tuple[float, float, float]:
        """(horizontal, up, down) acceleration the limits allow beyond hover, m/s^2."""
        xy = G_MPS2 * math.tan(math.radians(self.tilt_max_deg))
        up = G_MPS2 * (self.thr_max / self.hover_thrust - 1.0)
        down = G_MPS2 * (1.0 - self.thr_min / self.hover_thrust)
        return xy, up, down


@dataclass(frozen=True)
class AxisGains:
    """One axis's loop (gain.py AxisLoop), its nominal gains and the gains the barrier may reach (1/s)."""

    loop: AxisLoop
    k_p: float
    k_v: float
    gmax_p: float
    gmax_v: float
    c_p: float = 0.0  # the barrier's slope at e = 0 per level (barrier_gain_p / _v), 1/s
    c_v: float = 0.0


@dataclass(frozen=True)
class ChannelVerdict:
    channel: str
    half_width: float  # the final envelope's half-width (the nearer bound), m or m/s
    error_nominal: float  # expected peak error at the nominal gains (the loop alone, no barrier), (F5)
    error_ceiling: float  # the same with the gains at the barrier's ceiling
    error_barrier: float  # where the barrier settles (F7): what the verdict judges
    verdict: str  # KEEPABLE | MARGINAL | NOT_KEEPABLE
    cause: str = ""  # what makes it marginal or not keepable

    @property
    def margin(self) -> float:
        """(F8) 1 - e_barrier / h: the fraction of the half-width left (< 0: missing)."""
        return 1.0 - self.error_barrier / self.half_width if self.half_width > 0 else -math.inf

    @property
    def margin_nominal(self) -> float:
        """1 - e_nominal / h: > 0 where the loop keeps it without the barrier (wppc, pid may too)."""
        return 1.0 - self.error_nominal / self.half_width if self.half_width > 0 else -math.inf

    def to_json(self) -> dict[str, Any]:
        return {
            "verdict": self.verdict,
            "margin": round(self.margin, 4),
            "margin_nominal": round(self.margin_nominal, 4),
            "half_width": self.half_width,
            "error_barrier": round(self.error_barrier, 4),
            "error_nominal": round(self.error_nominal, 4),
            "error_ceiling": round(self.error_ceiling, 4),
            "cause": self.cause,
        }


@dataclass(frozen=True)
class Verdict:
    disturbance: FlownDisturbance
    channels: tuple[ChannelVerdict, ...]
    accel_needed_mps2: tuple[float, float, float]  # (horizontal, up, down)
    accel_available_mps2: tuple[float, float, float]
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def verdict(self) -> str:
        """The worst channel's: not_keepable > marginal > keepable."""
        order = (KEEPABLE, MARGINAL, NOT_KEEPABLE)
        return max((c.verdict for c in self.channels), key=order.index, default=KEEPABLE)

    @property
    def keepable(self) -> bool:
        return self.verdict == KEEPABLE

    @property
    def margin(self) -> float:
        """The smallest channel margin (F8)."""
        return min((c.margin for c in self.channels), default=math.inf)

    def worst(self) -> list[ChannelVerdict]:
        return [c for c in self.channels if c.verdict != KEEPABLE]

    def lines(self) -> list[str]:
        """One line per channel that is not keepable (or marginal)."""
        return [
            f"[envelope.{c.channel}] {c.verdict.replace('_', ' ')}: final half-width {c.half_width:.3g} "
            f"{'m' if c.channel.startswith('p') else 'm/s'}, expected peak error {c.error_barrier:.2g} "
            f"with the barrier (without: {c.error_nominal:.2g}; at the gain ceiling: {c.error_ceiling:.2g}); "
            f"{c.cause}"
            for c in self.worst()
        ]

    def summary(self) -> str:
        bad = self.worst()
        head = f"feasibility under {self.disturbance.describe()}: {self.verdict.replace('_', ' ')}"
        if not bad:
            return f"{head} (every channel, smallest margin {100 * self.margin:.0f} %)"
        names = ", ".join(c.channel for c in bad)
        return f"{head} ({names}; smallest margin {100 * self.margin:.0f} %)"

    def to_json(self) -> dict[str, Any]:
        return {
            "verdict": self.verdict,
            "keepable": self.keepable,
            "margin": round(self.margin, 4),
            "disturbance": self.disturbance.describe(),
            "channels": {c.channel: c.to_json() for c in self.channels},
            "accel_needed_mps2": [round(a, 3) for a in self.accel_needed_mps2],
            "accel_available_mps2": [round(a, 3) for a in self.accel_available_mps2],
        }


# --- the error the disturbance leaves -------------------------------------------------------------------


class Feasibility(NamedTuple):
    """Steady-state peak errors the linear loop leaves under a periodic disturbance."""

    e_p_m: float  # peak position error
    e_v_mps: float  # peak velocity error


def disturbance_response(loop: AxisLoop, g_a: float, g_b: float, w: np.ndarray) -> tuple[np.ndarray, ...]:
    """(G6): the position and velocity error per unit acceleration disturbance at s = j w (continuous
    approximation of the loop, valid well below the Nyquist frequency)."""
    s = 1j * w
    pa = np.exp(-s * loop.dead_s) / (loop.tau_s * s + 1.0)
    f = 1.0 / (loop.k_usde_s * s + 1.0)
    lm = 1.0 / (loop.tau_model_s * s + 1.0)
    c = g_a * s / (loop.tau_cmd_s * s + 1.0) + g_b * (s + g_a)
    # s^2 e = P_a u + d,  u (1 + F (P_a - L_m)) = -C e - F d
    e_p = (1.0 - f * lm) / (s**2 * (1.0 + f * (pa - lm)) + pa * c)
    return e_p, s * e_p


def envelope_feasibility(
    loop: AxisLoop, g_a: float, g_b: float, components: list[tuple[float, float, float]]
) -> Feasibility:
    """Steady-state peak errors under d(t) = sum a sin(w t + phi), components (a m/s^2, w rad/s, phi rad),
    from (G6) evaluated over a time grid (the exact peak of the sum, not the sum of the peaks)."""
    if not components:
        return Feasibility(0.0, 0.0)
    amp = np.array([c[0] for c in components])
    w = np.array([max(c[1], 1e-6) for c in components])
    ph = np.array([c[2] for c in components])
    h_p, h_v = disturbance_response(loop, g_a, g_b, w)
    t = np.linspace(0.0, 4.0 * math.pi / float(np.min(w)), 2000)[:, None]
    e_p = np.sum(amp * np.abs(h_p) * np.sin(w * t + ph + np.angle(h_p)), axis=1)
    e_v = np.sum(amp * np.abs(h_v) * np.sin(w * t + ph + np.angle(h_v)), axis=1)
    return Feasibility(float(np.max(np.abs(e_p))), float(np.max(np.abs(e_v))))


# The paper's d_v(t) (sim_bridge's "paper" disturbance, docs/method.md §1.8) per NED axis as components
# (amplitude m/s^2, rad/s, phase rad) of a sum of sines:
# x: sin 4t + cos 2t - sin t;  y: cos 4t + sin 2t - cos t;
# z: sin 3t cos 2t - cos t = 0.5 sin 5t + 0.5 sin t - cos t.
_HALF_PI = 0.5 * math.pi
PAPER_DISTURBANCE: tuple[tuple[tuple[float, float, float], ...], ...] = (
    ((1.0, 4.0, 0.0), (1.0, 2.0, _HALF_PI), (1.0, 1.0, math.pi)),
    ((1.0, 4.0, _HALF_PI), (1.0, 2.0, 0.0), (1.0, 1.0, -_HALF_PI)),
    ((0.5, 5.0, 0.0), (0.5, 1.0, 0.0), (1.0, 1.0, -_HALF_PI)),
)


def paper_components(axis: int, scale: float) -> list[tuple[float, float, float]]:
    """The paper's d_v(t) on one NED axis as (amplitude m/s^2, rad/s, phase rad) sines, scaled."""
    if scale <= 0.0:
        return []
    return [(a * scale, w, ph) for a, w, ph in PAPER_DISTURBANCE[axis]]


def gust_sigma_error(
    loop: AxisLoop, g_p: float, g_v: float, accel_sigma_mps2: float, tau_s: float
) -> tuple[float, float]:
    """(F4): the standard deviations of the position and velocity error a first-order Gauss-Markov
    acceleration (sigma, correlation time tau; one-sided spectrum 2 sigma^2 tau / (pi (1 + (w tau)^2)))
    leaves in the linear loop (G6)."""
    if accel_sigma_mps2 <= 0.0:
        return 0.0, 0.0
    w = np.geomspace(1e-3, math.pi / loop.h_s, 400)
    spec = 2.0 * accel_sigma_mps2**2 * tau_s / (math.pi * (1.0 + (w * tau_s) ** 2))
    h_p, h_v = disturbance_response(loop, g_p, g_v, w)
    var_p = float(np.trapezoid(np.abs(h_p) ** 2 * spec, w))
    var_v = float(np.trapezoid(np.abs(h_v) ** 2 * spec, w))
    return math.sqrt(var_p), math.sqrt(var_v)


PEAK_QUANTILE = 0.99  # (F5): the random part is judged at this quantile of its largest sample


def peak_factor(n_steps: int, quantile: float = PEAK_QUANTILE) -> float:
    """(F5): the largest |Z| of n samples of a unit Gaussian at the given quantile: P(max |Z| < k) =
    (2 Phi(k) - 1)^n, so 1 - Phi(k) = (1 - quantile^(1/n)) / 2 (~4.4 for 800 steps at 0.99, where the
    expected largest, sqrt(2 ln n), is 3.7)."""
    n = max(n_steps, 1)
    tail = -math.expm1(math.log(quantile) / n) / 2.0
    return NormalDist().inv_cdf(1.0 - tail)


def axis_errors(
    loop: AxisLoop,
    g_p: float,
    g_v: float,
    axis: int,
    dist: FlownDisturbance,
    vehicle: VehicleModel,
    n_steps: int,
) -> tuple[float, float]:
    """(F3)-(F5): the expected peak (position, velocity) error of one axis under ``dist`` with the loop
    at the secant gains (g_p, g_v)."""
    det = envelope_feasibility(loop, g_p, g_v, paper_components(axis, dist.paper_scale))
    slope = vehicle.drag_slope_per_s(axis, dist.wind_ned_mps[axis])
    gust_accel = slope * dist.gust_sigma_mps * GUST_SIGMA_FACTOR[axis]
    s_p, s_v = gust_sigma_error(loop, g_p, g_v, gust_accel, GUST_TAU_S[axis])
    k = peak_factor(n_steps)
    e_p = det.e_p_m + k * math.hypot(s_p, vehicle.position_noise_m[axis])
    e_v = det.e_v_mps + k * math.hypot(s_v, vehicle.velocity_noise_mps[axis])
    return e_p, e_v


BARRIER_ITERATIONS = 25
X_MAX = 0.999  # the error fraction the barrier's gain is evaluated at, at most (it is infinite at 1)


def barrier_gain(k: float, c: float, x: float, g_max: float) -> float:
    """(F6): the secant gain of one backstepping level with the barrier at the error fraction x = |e| / h
    of a symmetric envelope: K + c / (1 - x^2) (kernel/axis.py step 2), capped at the gain ceiling."""
    xx = min(abs(x), X_MAX)
    return min(k + c / (1.0 - xx * xx), g_max)


def barrier_errors(
    gains: AxisGains,
    axis: int,
    dist: FlownDisturbance,
    vehicle: VehicleModel,
    n_steps: int,
    half_widths: tuple[float, float],
) -> tuple[float, float]:
    """(F7): the peak errors (position, velocity) where the barrier settles: the fixed point of
    x = e(G(x)) / h, the errors the loop leaves at the secant gains the barrier takes at those errors
    (under-relaxed iteration from the nominal gains, the step of a level halved whenever its residual
    changes sign: G is steep near the bound; e falls as G rises, so the fixed point is unique). At or
    beyond the envelope the gains are at the ceiling."""
    h_p, h_v = half_widths
    x = [0.0, 0.0]
    step = [0.5, 0.5]  # under-relaxation per level, halved whenever its residual changes sign
    last = [0.0, 0.0]
    e = (0.0, 0.0)
    for _ in range(BARRIER_ITERATIONS):
        g_p = barrier_gain(gains.k_p, gains.c_p, x[0], gains.gmax_p)
        g_v = barrier_gain(gains.k_v, gains.c_v, x[1], gains.gmax_v)
        e = axis_errors(gains.loop, g_p, g_v, axis, dist, vehicle, n_steps)
        for j, h in enumerate((h_p, h_v)):
            r = (e[j] / h if h > 0 else 1.0) - x[j]
            if r * last[j] < 0.0:
                step[j] *= 0.5
            last[j] = r
            x[j] = max(x[j] + step[j] * r, 0.0)
    return e


# --- the acceleration budget ----------------------------------------------------------------------------


def disturbance_accel_peak(axis: int, dist: FlownDisturbance, vehicle: VehicleModel, n_steps: int) -> float:
    """The largest acceleration the disturbance asks of one axis: the paper's sines (sum of amplitudes),
    the steady wind's drag (F1) and the gusts' peak (F5)."""
    paper = sum(a for a, _, _ in paper_components(axis, dist.paper_scale))
    w = dist.wind_ned_mps[axis]
    wind = vehicle.drag_accel_mps2(axis, w)
    gust = (
        vehicle.drag_slope_per_s(axis, w)
        * dist.gust_sigma_mps
        * GUST_SIGMA_FACTOR[axis]
        * peak_factor(n_steps)
    )
    return paper + wind + gust


def accel_needed(
    ref_peak_xy_mps2: float, ref_peak_z_mps2: float, dist: FlownDisturbance, vehicle: VehicleModel, n: int
) -> tuple[float, float, float]:
    """(horizontal, up, down) acceleration the reference and the disturbance may need at once."""
    dx, dy, dz = (disturbance_accel_peak(i, dist, vehicle, n) for i in range(3))
    xy = ref_peak_xy_mps2 + math.hypot(dx, dy)
    z = ref_peak_z_mps2 + dz
    return xy, z, z


# --- the verdict ----------------------------------------------------------------------------------------


MARGINAL_BAND = 0.10  # (F8): within this fraction of the half-width of the bound, either side: "marginal"


def _classify(half: float, e_barrier: float, saturated: str) -> tuple[str, str]:
    if saturated:
        return NOT_KEEPABLE, saturated
    if e_barrier >= (1.0 + MARGINAL_BAND) * half:
        return NOT_KEEPABLE, "even the barrier at the gain ceiling leaves errors beyond the envelope"
    if e_barrier > (1.0 - MARGINAL_BAND) * half:
        return MARGINAL, f"within {100 * MARGINAL_BAND:g} % of the bound: the outcome is not certain"
    return KEEPABLE, ""


def _saturation(needed: tuple[float, float, float], avail: tuple[float, float, float]) -> tuple[str, ...]:
    """Per axis, why its acceleration is out of reach ('' where it is within the limits)."""
    xy = (
        f"needs {needed[0]:.2f} m/s^2 horizontally, the tilt limit allows {avail[0]:.2f}"
        if needed[0] > avail[0]
        else ""
    )
    z = ""
    if needed[1] > avail[1] or needed[2] > avail[2]:
        z = f"needs {needed[1]:.2f} m/s^2 vertically, the thrust limits allow {min(avail[1:]):.2f}"
    return xy, xy, z


def feasibility(
    axes: Sequence[AxisGains],
    half_widths: Sequence[float],
    dist: FlownDisturbance,
    vehicle: VehicleModel,
    *,
    n_steps: int,
    ref_peak_accel_mps2: tuple[float, float] = (0.0, 0.0),
) -> Verdict:
    """The verdict for the six channels (px..vz; ``half_widths`` in that order) of one flight: ``axes`` the
    three axes' loops and gains, ``n_steps`` the control steps of the track, ``ref_peak_accel_mps2`` the
    reference's peak (horizontal, vertical) acceleration."""
    needed = accel_needed(ref_peak_accel_mps2[0], ref_peak_accel_mps2[1], dist, vehicle, n_steps)
    avail = vehicle.accel_available_mps2()
    sat = _saturation(needed, avail)
    chans: list[ChannelVerdict | None] = [None] * 6
    for i, g in enumerate(axes):
        hw = (half_widths[i], half_widths[i + 3])
        nom = axis_errors(g.loop, g.k_p, g.k_v, i, dist, vehicle, n_steps)
        ceil = axis_errors(g.loop, g.gmax_p, g.gmax_v, i, dist, vehicle, n_steps)
        bar = barrier_errors(g, i, dist, vehicle, n_steps, hw)
        for j in range(2):
            ch = i + 3 * j
            verdict, cause = _classify(hw[j], bar[j], sat[i])
            chans[ch] = ChannelVerdict(CHANNELS[ch], hw[j], nom[j], ceil[j], bar[j], verdict, cause)
    return Verdict(dist, tuple(c for c in chans if c is not None), needed, avail)
