"""Pure reference trajectories with analytic first and second derivatives (Contract 1, docs/architecture.md).

Every trajectory is sampled with ``t_s`` measured from its own start. Outside ``[0, duration_s]`` a sample is
clamped: the position of the nearer end, with zero velocity and acceleration (the vehicle holds there).
Positions are relative to an origin; the flight runner wraps a plan's trajectory in ``Offset`` with the
vehicle's start position, so no reference ever uses absolute zeros.

Frames: NED, metres, seconds. ``PaperExample2`` is the paper's p_d of eq. (58) in the paper's own axes.

Plan kinds (the end of this file): every ``[trajectory] kind`` of a flight plan is one
``register(PlanKind(...))`` here: its keys (TOML type, default, check), a cross-key check, and how it
builds its trajectory from the keys' values. The plan loader (offboard.config) and the flight references
(offboard.flight.reference) read ``PLAN_KINDS`` and ``PLAN_KEYS``; a new trajectory is a class and a
registration in this file.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable, Mapping
from collections.abc import Sequence as SequenceT
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from offboard.errors import ConfigError

_ZERO3 = np.zeros(3)


@dataclass(frozen=True)
class RefSample:
    p_ned_m: np.ndarray  # (3,) reference position, NED
    v_ned_mps: np.ndarray  # (3,) its first derivative
    a_ned_mps2: np.ndarray  # (3,) its second derivative


@runtime_checkable
class Trajectory(Protocol):
    @property
    def duration_s(self) -> float:  # math.inf for open-ended (hover)
        ...

    def sample(self, t_s: float) -> RefSample: ...


def _vec3(value: Iterable[float], what: str) -> np.ndarray:
    arr = np.asarray(list(value) if not isinstance(value, np.ndarray) else value, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{what} must be 3 finite numbers, got {value!r}")
    return arr.copy()


def _positive(value: float, what: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ConfigError(f"{what} must be a positive finite number, got {value!r}")
    return v


def _given(duration_s: float | None) -> float:
    assert duration_s is not None, "a kind with needs_duration=True gets the plan's duration_s"
    return duration_s


def _rest(p: np.ndarray) -> RefSample:
    return RefSample(p.copy(), _ZERO3.copy(), _ZERO3.copy())


# --- min-jerk -------------------------------------------------------------------------------------------


def _min_jerk_profile(tau: float) -> tuple[float, float, float]:
    """s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and its first two derivatives in tau (tau in [0, 1])."""
    t2 = tau * tau
    t3 = t2 * tau
    s = t3 * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2)
    return s, ds, dds


@dataclass(frozen=True)
class _MinJerk:
    p0: np.ndarray
    p1: np.ndarray
    duration_s: float

    def sample(self, t_s: float) -> RefSample:
        if t_s <= 0.0:
            return _rest(self.p0)
        if t_s >= self.duration_s:
            return _rest(self.p1)
        T = self.duration_s
        s, ds, dds = _min_jerk_profile(t_s / T)
        d = self.p1 - self.p0
        return RefSample(self.p0 + s * d, (ds / T) * d, (dds / (T * T)) * d)


def min_jerk(p0: Iterable[float], p1: Iterable[float], duration_s: float) -> Trajectory:
    """Rest-to-rest minimum-jerk move from p0 to p1 (used for takeoff and landing)."""
    return _MinJerk(
        _vec3(p0, "min_jerk p0"), _vec3(p1, "min_jerk p1"), _positive(duration_s, "min_jerk duration_s")
    )


# peak speed of a rest-to-rest min-jerk move of length L over T seconds is 1.875 L / T
MIN_JERK_PEAK_SPEED_FACTOR = 1.875


class MinJerkWaypoints:
    """Rest-to-rest min-jerk segments through ``points_ned_m``.

    Give either ``speed_mps`` (the peak speed of every segment: T = 1.875 L / speed; zero-length segments
    are skipped) or ``segment_s`` (one duration for all segments, or one per segment).
    """

    def __init__(
        self,
        points_ned_m: SequenceT[Iterable[float]],
        speed_mps: float | None = None,
        segment_s: float | SequenceT[float] | None = None,
    ) -> None:
        pts = [_vec3(p, f"waypoint {i}") for i, p in enumerate(points_ned_m)]
        if len(pts) < 1:
            raise ConfigError("MinJerkWaypoints needs at least one point")
        if (speed_mps is None) == (segment_s is None):
            raise ConfigError("MinJerkWaypoints needs exactly one of speed_mps or segment_s")
        n_seg = len(pts) - 1
        if speed_mps is not None:
            speed = _positive(speed_mps, "speed_mps")
            durations = [
                MIN_JERK_PEAK_SPEED_FACTOR * float(np.linalg.norm(b - a)) / speed
                for a, b in itertools.pairwise(pts)
            ]
        elif isinstance(segment_s, int | float):
            durations = [_positive(segment_s, "segment_s")] * n_seg
        else:
            assert segment_s is not None
            durations = [_positive(s, f"segment_s[{i}]") for i, s in enumerate(segment_s)]
            if len(durations) != n_seg:
                raise ConfigError(f"segment_s has {len(durations)} entries for {n_seg} segments")
        self._segments = [
            _MinJerk(a, b, T) for a, b, T in zip(pts[:-1], pts[1:], durations, strict=True) if T > 0.0
        ]
        self._starts = np.cumsum([0.0] + [s.duration_s for s in self._segments])
        self._first = pts[0]
        self._last = pts[-1]
        self.duration_s = float(self._starts[-1])

    def sample(self, t_s: float) -> RefSample:
        if not self._segments or t_s <= 0.0:
            return _rest(self._first)
        if t_s >= self.duration_s:
            return _rest(self._last)
        i = int(np.searchsorted(self._starts, t_s, side="right")) - 1
        i = min(max(i, 0), len(self._segments) - 1)
        return self._segments[i].sample(t_s - float(self._starts[i]))


@dataclass(frozen=True)
class Hover:
    """Hold ``position_ned_m`` (open-ended by default)."""

    position_ned_m: np.ndarray
    duration_s: float = math.inf

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_ned_m", _vec3(self.position_ned_m, "Hover position_ned_m"))
        if not (self.duration_s > 0.0):
            raise ConfigError(f"Hover duration_s must be > 0, got {self.duration_s!r}")

    def sample(self, t_s: float) -> RefSample:
        return _rest(self.position_ned_m)


# --- periodic paths with a smooth start and stop --------------------------------------------------------


class _Phase:
    """Phase theta(t) with rate omega, ramped up from rest and back down with a min-jerk rate profile.

    Over a ramp of length Tr the rate is omega * s(t/Tr); the angle it covers is omega * Tr / 2, so the total
    duration laps * period + Tr gives exactly ``laps`` turns and starts and ends at rest.
    """

    def __init__(self, period_s: float, laps: float, ramp_s: float) -> None:
        self.omega = 2.0 * math.pi / _positive(period_s, "period_s")
        self.laps = _positive(laps, "laps")
        if not (ramp_s >= 0.0 and math.isfinite(ramp_s)):
            raise ConfigError(f"ramp_s must be >= 0, got {ramp_s!r}")
        if ramp_s > self.laps * period_s:
            raise ConfigError(
                f"ramp_s ({ramp_s:g} s) must not exceed laps * period_s ({self.laps * period_s:g} s): "
                "the ramps up and down would overlap and the reference would run backwards"
            )
        self.ramp_s = float(ramp_s)
        self.duration_s = self.laps * period_s + self.ramp_s
        self.theta_end = 2.0 * math.pi * self.laps

    def _up(self, t: float) -> tuple[float, float, float]:
        Tr, w = self.ramp_s, self.omega
        tau = t / Tr
        s, ds, _ = _min_jerk_profile(tau)
        # integral of s over [0, tau]: 2.5 tau^4 - 3 tau^5 + tau^6
        integral = tau**4 * (2.5 - 3.0 * tau + tau * tau)
        return w * Tr * integral, w * s, w * ds / Tr

    def __call__(self, t_s: float) -> tuple[float, float, float]:
        """(theta, theta', theta'') at t_s, clamped to [0, duration]."""
        if t_s <= 0.0:
            return 0.0, 0.0, 0.0
        if t_s >= self.duration_s:
            return self.theta_end, 0.0, 0.0
        Tr = self.ramp_s
        if Tr > 0.0 and t_s < Tr:
            return self._up(t_s)
        if Tr > 0.0 and t_s > self.duration_s - Tr:
            th, w, a = self._up(self.duration_s - t_s)
            return self.theta_end - th, w, -a
        return self.omega * (t_s - 0.5 * Tr), self.omega, 0.0


class Circle:
    """Horizontal circle p = c + r [cos(theta0 + dir*theta), sin(theta0 + dir*theta), 0].

    Starts on the circle at angle ``start_angle_rad`` (so the runner moves there first); ``clockwise``
    seen from above in NED (x north, y east) means increasing angle. ``ramp_s`` > 0 starts and stops at rest.
    """

    def __init__(
        self,
        center_ned_m: Iterable[float],
        radius_m: float,
        period_s: float,
        laps: float = 1.0,
        start_angle_rad: float = 0.0,
        clockwise: bool = True,
        ramp_s: float = 0.0,
    ) -> None:
        self.center_ned_m = _vec3(center_ned_m, "Circle center_ned_m")
        self.radius_m = _positive(radius_m, "Circle radius_m")
        self._phase = _Phase(period_s, laps, ramp_s)
        self._theta0 = float(start_angle_rad)
        self._dir = 1.0 if clockwise else -1.0
        self.duration_s = self._phase.duration_s

    def sample(self, t_s: float) -> RefSample:
        th, w, al = self._phase(t_s)
        ang = self._theta0 + self._dir * th
        wd, ald = self._dir * w, self._dir * al
        c, s, r = math.cos(ang), math.sin(ang), self.radius_m
        p = self.center_ned_m + np.array([r * c, r * s, 0.0])
        v = np.array([-r * s * wd, r * c * wd, 0.0])
        a = np.array([-r * c * wd * wd - r * s * ald, -r * s * wd * wd + r * c * ald, 0.0])
        return RefSample(p, v, a)


class Figure8:
    """Horizontal figure-8 (lemniscate of Gerono): p = c + [sx/2 sin(theta), sy/2 sin(2 theta), 0].

    It starts and ends at the centre (the crossing point); ``size_x_m`` and ``size_y_m`` are the full extents.
    """

    def __init__(
        self,
        center_ned_m: Iterable[float],
        size_x_m: float,
        size_y_m: float,
        period_s: float,
        laps: float = 1.0,
        ramp_s: float = 0.0,
    ) -> None:
        self.center_ned_m = _vec3(center_ned_m, "Figure8 center_ned_m")
        self._ax = 0.5 * _positive(size_x_m, "Figure8 size_x_m")
        self._ay = 0.5 * _positive(size_y_m, "Figure8 size_y_m")
        self._phase = _Phase(period_s, laps, ramp_s)
        self.duration_s = self._phase.duration_s

    def sample(self, t_s: float) -> RefSample:
        th, w, al = self._phase(t_s)
        ax, ay = self._ax, self._ay
        s1, c1 = math.sin(th), math.cos(th)
        s2, c2 = math.sin(2.0 * th), math.cos(2.0 * th)
        p = self.center_ned_m + np.array([ax * s1, ay * s2, 0.0])
        v = np.array([ax * c1 * w, 2.0 * ay * c2 * w, 0.0])
        a = np.array([-ax * s1 * w * w + ax * c1 * al, -4.0 * ay * s2 * w * w + 2.0 * ay * c2 * al, 0.0])
        return RefSample(p, v, a)


@dataclass(frozen=True)
class PaperExample2:
    """p_d of the paper's Example 2 (text above eq. (57)):
    p_d = [10 (1 - cos 0.1 pi t), 5 sin 0.2 pi t, 9 (1 - exp(-0.3 t))], starting at t = 0."""

    duration_s: float = 20.0

    def sample(self, t_s: float) -> RefSample:
        t = min(max(t_s, 0.0), self.duration_s)
        p, v, a = paper_example2_reference(t)
        if t_s < 0.0 or t_s > self.duration_s:
            return _rest(p)
        return RefSample(p, v, a)


def paper_example2_reference(t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p_d, p_d', p_d'') of Example 2 at t_s, unclamped."""
    w1, w2 = 0.1 * math.pi, 0.2 * math.pi
    e = math.exp(-0.3 * t_s)
    p = np.array([10.0 * (1.0 - math.cos(w1 * t_s)), 5.0 * math.sin(w2 * t_s), 9.0 * (1.0 - e)])
    v = np.array([10.0 * w1 * math.sin(w1 * t_s), 5.0 * w2 * math.cos(w2 * t_s), 2.7 * e])
    a = np.array([10.0 * w1 * w1 * math.cos(w1 * t_s), -5.0 * w2 * w2 * math.sin(w2 * t_s), -0.81 * e])
    return p, v, a


@dataclass(frozen=True)
class ScaledPaperExample2:
    """eq. (58) p_d with z flipped to height (NED z = -p_d,3), ``scale`` in space, ``time_scale`` > 1
    slower: how a plan flies the paper's Example 2 reference."""

    scale: float = 1.0
    time_scale: float = 1.0
    duration_s: float = 20.0

    def sample(self, t_s: float) -> RefSample:
        ts = self.time_scale
        base = PaperExample2(duration_s=self.duration_s / ts)
        s = base.sample(t_s / ts)
        flip = np.array([1.0, 1.0, -1.0]) * self.scale
        return RefSample(flip * s.p_ned_m, flip * s.v_ned_mps / ts, flip * s.a_ned_mps2 / (ts * ts))


# --- composition ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Offset:
    """``traj`` shifted by ``origin_ned_m`` (the vehicle's start position, added by the runner)."""

    traj: Trajectory
    origin_ned_m: np.ndarray
    duration_s: float = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "origin_ned_m", _vec3(self.origin_ned_m, "Offset origin_ned_m"))
        object.__setattr__(self, "duration_s", float(self.traj.duration_s))

    def sample(self, t_s: float) -> RefSample:
        s = self.traj.sample(t_s)
        return RefSample(s.p_ned_m + self.origin_ned_m, s.v_ned_mps, s.a_ned_mps2)


class Sequence:
    """Trajectories one after another in time; only the last may be open-ended.

    Each part is sampled with its own local time. Parts should join continuously (the caller's job:
    e.g. ``[min_jerk(a, b, T), Hover(b)]``); a jump is not smoothed.
    """

    def __init__(self, parts: SequenceT[Trajectory]) -> None:
        self.parts = list(parts)
        if not self.parts:
            raise ConfigError("Sequence needs at least one trajectory")
        for i, p in enumerate(self.parts[:-1]):
            if not math.isfinite(p.duration_s):
                raise ConfigError(f"Sequence part {i} is open-ended; only the last part may be")
        starts = [0.0]
        for p in self.parts[:-1]:
            starts.append(starts[-1] + float(p.duration_s))
        self._starts = starts
        self.duration_s = starts[-1] + float(self.parts[-1].duration_s)

    def sample(self, t_s: float) -> RefSample:
        if t_s <= 0.0:
            return self.parts[0].sample(t_s)
        i = len(self._starts) - 1
        while i > 0 and t_s < self._starts[i]:
            i -= 1
        return self.parts[i].sample(t_s - self._starts[i])


# --- plan kinds: [trajectory] kind -> its keys, their checks, its trajectory ------------------------------

Check = Callable[[Any], "str | None"]
"""A key's check: the value (as the plan loader gives it) -> None if valid, else what is wrong with it."""


@dataclass(frozen=True)
class PlanKey:
    """One ``[trajectory]`` key. ``toml``: the plan loader's value type ("float", "int", "vec3" or
    "points": an array of [x, y, z]); ``default``: its value when a plan leaves it out."""

    name: str
    toml: str
    default: Any
    check: Check


@dataclass(frozen=True)
class PlanKind:
    """One ``[trajectory] kind``: its keys, ``build(values, duration_s)`` (the values of every registered
    key, defaults filled in, and the plan's [plan] duration_s or None) -> its trajectory relative to the
    top of the climb, and ``check(values)`` -> None or (key, message) for what single keys cannot say."""

    name: str
    keys: tuple[PlanKey, ...]
    build: Callable[[Mapping[str, Any], float | None], Trajectory]
    check: Callable[[Mapping[str, Any]], tuple[str, str] | None] = lambda values: None
    needs_duration: bool = False  # [plan] duration_s is required (the trajectory is open-ended)


PLAN_KINDS: dict[str, PlanKind] = {}
PLAN_KEYS: dict[str, PlanKey] = {}  # every registered kind's keys; a key shared by kinds is one PlanKey


def register(kind: PlanKind) -> PlanKind:
    """Add a kind. Its keys join PLAN_KEYS in the kind's own order: a new key goes before the kind's next
    key that is already known (so the keys shared by circle and figure8 stay together), else at the end."""
    if kind.name in PLAN_KINDS:
        raise ValueError(f"trajectory kind {kind.name!r} is registered twice")
    names = list(PLAN_KEYS)
    for i, key in enumerate(kind.keys):
        known = PLAN_KEYS.get(key.name)
        if known is not None:
            if known is not key:
                raise ValueError(
                    f"trajectory key {key.name!r} is registered twice with different definitions"
                )
            continue
        later = [k.name for k in kind.keys[i + 1 :] if k.name in PLAN_KEYS]
        names.insert(names.index(later[0]) if later else len(names), key.name)
        PLAN_KEYS[key.name] = key
    ordered = {name: PLAN_KEYS[name] for name in names}
    PLAN_KEYS.clear()
    PLAN_KEYS.update(ordered)
    PLAN_KINDS[kind.name] = kind
    return kind


def _within(lo: float, hi: float, unit: str = "") -> Check:
    """Finite and in [lo, hi] (None passes: a key that is optional)."""

    def check(v: Any) -> str | None:
        if v is None or (math.isfinite(v) and lo <= v <= hi):
            return None
        return f"must be in [{lo:g}, {hi:g}]{unit}, got {v}"

    return check


def _near(v: Any) -> str | None:
    if all(math.isfinite(c) and abs(c) <= 1000.0 for c in v):
        return None
    return "components must be finite, |x| <= 1000 m"


def _points_near(v: Any) -> str | None:
    return next((msg for p in v if (msg := _near(p)) is not None), None)


def _ramp_within_laps(values: Mapping[str, Any]) -> tuple[str, str] | None:
    laps, period, ramp = values["laps"], values["period_s"], values["ramp_s"]
    if ramp <= laps * period:
        return None
    return "ramp_s", f"must not exceed laps * period_s ({laps * period:g} s), got {ramp}"


def _waypoints_check(values: Mapping[str, Any]) -> tuple[str, str] | None:
    if len(values["points_ned_m"]) < 1:
        return "points_ned_m", "needs at least one [x, y, z] point"
    if (values["speed_mps"] is None) == (values["segment_s"] is None):
        return "speed_mps", "give exactly one of speed_mps or segment_s"
    return None


CENTER = PlanKey("center_ned_m", "vec3", (0.0, 0.0, 0.0), _near)
PERIOD = PlanKey("period_s", "float", 20.0, _within(1.0, 3600.0, " s"))
LAPS = PlanKey("laps", "int", 1, _within(1, 1000))
RAMP = PlanKey("ramp_s", "float", 3.0, _within(0.0, 600.0, " s"))  # min-jerk speed-up and slow-down

register(
    PlanKind(
        "hover",
        (PlanKey("position_ned_m", "vec3", (0.0, 0.0, 0.0), _near),),
        lambda v, duration_s: Hover(np.array(v["position_ned_m"]), duration_s=_given(duration_s)),
        needs_duration=True,
    )
)
register(
    PlanKind(
        "waypoints",
        (
            PlanKey("points_ned_m", "points", (), _points_near),
            PlanKey("speed_mps", "float", None, _within(0.05, 20.0, " m/s")),
            PlanKey("segment_s", "float", None, _within(0.5, 600.0, " s")),
        ),
        lambda v, duration_s: MinJerkWaypoints(
            [list(p) for p in v["points_ned_m"]], speed_mps=v["speed_mps"], segment_s=v["segment_s"]
        ),
        check=_waypoints_check,
    )
)
register(
    PlanKind(
        "circle",
        (CENTER, PlanKey("radius_m", "float", 2.0, _within(0.1, 500.0, " m")), PERIOD, LAPS, RAMP),
        lambda v, duration_s: Circle(
            v["center_ned_m"], v["radius_m"], v["period_s"], laps=v["laps"], ramp_s=v["ramp_s"]
        ),
        check=_ramp_within_laps,
    )
)
register(
    PlanKind(
        "figure8",
        (
            CENTER,
            PlanKey("size_x_m", "float", 4.0, _within(0.1, 500.0, " m")),
            PlanKey("size_y_m", "float", 2.0, _within(0.1, 500.0, " m")),
            PERIOD,
            LAPS,
            RAMP,
        ),
        lambda v, duration_s: Figure8(
            v["center_ned_m"], v["size_x_m"], v["size_y_m"], v["period_s"], laps=v["laps"], ramp_s=v["ramp_s"]
        ),
        check=_ramp_within_laps,
    )
)
register(
    PlanKind(
        "paper_example2",
        (
            PlanKey("scale", "float", 1.0, _within(0.01, 10.0)),  # on eq. (58)'s p_d
            PlanKey("time_scale", "float", 1.0, _within(0.1, 100.0)),  # > 1 slows the reference down
        ),
        lambda v, duration_s: ScaledPaperExample2(
            scale=v["scale"],
            time_scale=v["time_scale"],
            duration_s=duration_s if duration_s is not None else 20.0,
        ),
    )
)
