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
  take-off and goes on into the track is one episode of the track).

The keys they replace are kept one release as aliases (BREACH_ALIASES, documented in docs/safety.md).
"""

from __future__ import annotations

from typing import Any

TRACK, TAKEOFF = "track", "takeoff"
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

    def add(self, t_s: float, phase: str, inside: bool) -> None:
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
                if not self._prev_out:
                    self.episodes += 1
            self._prev_out = not inside
        elif phase == TAKEOFF and not inside:
            self.steps_outside_takeoff += 1

    @property
    def time_outside_share(self) -> float:
        return self.time_outside_s / self.tracking_time_s if self.tracking_time_s > 0.0 else 0.0

    def to_json(self) -> dict[str, Any]:
        """The BREACH_KEYS (times rounded to the microsecond, the share to 1e-6)."""
        return {
            "steps_outside": self.steps_outside,
            "steps_outside_takeoff": self.steps_outside_takeoff,
            "time_outside_s": round(self.time_outside_s, 6),
            "time_outside_share": round(self.time_outside_share, 6),
            "episodes_outside": self.episodes,
        }


def count_breaches(t_s: Any, phases: Any, inside: Any) -> BreachCounter:
    """The counter over a whole flight's steps (the log's ``/control/envelope`` samples, each with the
    phase it was flown in)."""
    c = BreachCounter()
    for t, ph, ins in zip(t_s, phases, inside, strict=True):
        c.add(float(t), str(ph), bool(ins))
    return c
