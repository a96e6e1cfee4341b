"""Breaches of the envelope, counted one way everywhere (pure): the flight's result (``fly --json``), the
log's summary, ``offboard review``, ``offboard compare`` and campaign rows all report these numbers under
these keys (docs/safety.md, "Breach vocabulary").

Per control step (valid steps only: a step whose input was not finite has no error to judge):

- ``steps_outside``: control steps outside the envelope while tracking (the phase ``track``);
- ``steps_outside_takeoff``: the same during the take-off (``takeoff``);
- ``time_outside_s``: the time outside while tracking; each step stands for the interval since the
  previous control step (backward hold, the first step of a flight for 0 s), so the flight and its log
  give the same number;
- ``time_outside_share``: ``time_outside_s`` over the time tracking (``tracking_time_s``);
- ``episodes_outside``: maximal runs of consecutive tracking steps outside (a breach that starts in the
  take-off and goes on into the track is one episode of the track);
- ``outside_by_channel_s``: per envelope channel (px..vz) that left its bounds while tracking, the time
  it was outside (a step can breach several channels: these can sum to more than ``time_outside_s``).

The keys they replace are kept one release as aliases (BREACH_ALIASES, documented in docs/safety.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

TRACK, TAKEOFF = "track", "takeoff"
CHANNELS = ("px", "py", "pz", "vx", "vy", "vz")
BREACH_KEYS = (
    "steps_outside",
    "steps_outside_takeoff",
    "time_outside_s",
    "time_outside_share",
    "episodes_outside",
)
# old key -> the new key it stands for (kept one release; ``envelope_violations`` of ``fly --json`` is
# the steps outside in every phase: see docs/safety.md)
BREACH_ALIASES = {"tracking_violations": "steps_outside"}


class BreachCounter:
    """Counts the breach figures step by step (constant memory; ``add`` once per valid control step)."""

    __slots__ = (
        "_ch_time_s",
        "_prev_out",
        "_t_prev",
        "episodes",
        "steps_outside",
        "steps_outside_takeoff",
        "steps_outside_total",
        "time_outside_s",
        "tracking_steps",
        "tracking_time_s",
    )

    def __init__(self) -> None:
        self.steps_outside = 0
        self.steps_outside_takeoff = 0
        self.steps_outside_total = 0  # any phase (the old ``envelope_violations`` of fly --json)
        self.time_outside_s = 0.0
        self.tracking_steps = 0
        self.tracking_time_s = 0.0
        self.episodes = 0
        self._prev_out = False  # the previous tracking step was outside
        self._t_prev: float | None = None
        self._ch_time_s = [0.0] * 6

    def add(self, t_s: float, phase: str, inside: bool, channels: tuple[int, ...] = ()) -> None:
        """One valid control step; ``channels``: the indices (px..vz) outside their bounds, if known."""
        dt = 0.0 if self._t_prev is None else max(t_s - self._t_prev, 0.0)
        self._t_prev = t_s
        if not inside:
            self.steps_outside_total += 1
        if phase == TRACK:
            self.tracking_steps += 1
            self.tracking_time_s += dt
            if not inside:
                self.steps_outside += 1
                self.time_outside_s += dt
                for ch in channels:
                    self._ch_time_s[ch] += dt
                if not self._prev_out:
                    self.episodes += 1
            self._prev_out = not inside
        elif phase == TAKEOFF and not inside:
            self.steps_outside_takeoff += 1

    @property
    def time_outside_share(self) -> float:
        return self.time_outside_s / self.tracking_time_s if self.tracking_time_s > 0.0 else 0.0

    def by_channel(self) -> dict[str, float]:
        """``outside_by_channel_s``: the channels that were outside while tracking, and for how long."""
        return {CHANNELS[i]: round(t, 6) for i, t in enumerate(self._ch_time_s) if t > 0.0}

    def to_json(self) -> dict[str, Any]:
        """The BREACH_KEYS (times rounded to the microsecond, the share to 1e-6)."""
        return {
            "steps_outside": self.steps_outside,
            "steps_outside_takeoff": self.steps_outside_takeoff,
            "time_outside_s": round(self.time_outside_s, 6),
            "time_outside_share": round(self.time_outside_share, 6),
            "episodes_outside": self.episodes,
        }


def describe_breach(b: Mapping[str, Any]) -> str:
    """One line from a breach dict (``FlightResult.breach``): how much was outside while tracking, where."""
    by = b.get("outside_by_channel_s") or {}
    where = ", ".join(f"{k} {v:.2f} s" for k, v in by.items())
    return (
        f"{b['steps_outside']} step(s) outside the envelope while tracking, {b['time_outside_s']:.2f} s "
        f"({100 * b['time_outside_share']:.1f} % of the track) in {b['episodes_outside']} episode(s)"
        + (f": {where}" if where else "")
    )


def outside_channels(e: Any, lower: Any, upper: Any) -> tuple[int, ...]:
    """The channels (indices px..vz) whose error ``e`` (6,) is at or beyond its bounds."""
    return tuple(i for i in range(6) if not lower[i] < e[i] < upper[i])


def count_breaches(t_s: Any, phases: Any, inside: Any, channels: Any = None) -> BreachCounter:
    """The counter over a whole flight's steps (the log's ``/control/envelope`` samples, each with the
    phase it was flown in, and optionally the channels outside at each)."""
    c = BreachCounter()
    chans = channels if channels is not None else [()] * len(t_s)
    for t, ph, ins, ch in zip(t_s, phases, inside, chans, strict=True):
        c.add(float(t), str(ph), bool(ins), tuple(ch))
    return c
