"""The controller as a library: a plan's controller, references and envelope restarts behind one
``step(t_s, p_ned_m, v_ned_mps)`` for code that runs its own MAVLink loop (MAVSDK, pymavlink, ROS 2), with
no sockets, threads or clocks of its own (docs/library.md).

``offboard fly`` builds the same pieces inside its runner (offboard/flight/runner.py, loop.py): the plan's
PositionControllerConfig (flight/setup.py), its references offset to where the vehicle stands when the first
step comes (flight/reference.py), the velocity made consistent with the position (control/velocity.py), and
the schedule the flight machine keeps (flight/machine.py): the controller reset at the first step (the
takeoff, on the ground, armed), the envelope time restarted when the trajectory starts after takeoff and
settle (the estimator and critic go on), the trajectory for ``track_s``. ``Controller`` keeps that schedule
on the caller's clock, which must be the vehicle's (``time_boot_ms / 1000``): the steps are correct at any
simulation speed and under jitter, as the runner's.

What stays the caller's: the link, OFFBOARD and arming before the first step, landing when ``done``, and
every failsafe decision (the runner's machine makes them; here the caller does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from offboard.config import FlightPlan, load_plan
from offboard.control import (
    VARIANTS,
    PositionController,
    PositionControllerConfig,
    StepOutput,
    make_position_controller,
)
from offboard.control.velocity import VelocityConsistency
from offboard.errors import ConfigError
from offboard.flight.reference import FlightReferences, references_at, track_duration_s
from offboard.flight.setup import controller_config
from offboard.trajectory import RefSample

TAKEOFF, SETTLE, TRACK, DONE = "takeoff", "settle", "track", "done"
PHASES = (TAKEOFF, SETTLE, TRACK, DONE)


@dataclass(frozen=True)
class ControllerStep(StepOutput):
    """One step's result: Contract 2's StepOutput (``accel_sp_ned_mps2`` is the setpoint to send, NED,
    gravity excluded; with ``pos_sp_ned_m`` set, the px4 variant's position + velocity setpoint) with its
    own copies of the arrays, plus what the runner logs beside it: the vehicle time, the phase and the
    reference flown at this step."""

    t_s: float = math.nan
    phase: str = TAKEOFF  # one of PHASES
    reference: RefSample | None = None

    @property
    def done(self) -> bool:
        """The plan is flown: land now (the controller holds the trajectory's last point meanwhile)."""
        return self.phase == DONE

    @property
    def tracking(self) -> bool:
        """A step of the trajectory itself (what ``tracking_violations`` and the rms error count)."""
        return self.phase == TRACK


def _copied(out: StepOutput, t_s: float, phase: str, ref: RefSample) -> ControllerStep:
    """The controller's output with arrays of its own (the compiled variants return views of a buffer the
    next step overwrites)."""
    res = object.__new__(ControllerStep)  # as output_of: the frozen dataclass's __init__ costs ~5 us
    res.__dict__.update({k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in vars(out).items()})
    res.__dict__.update(t_s=t_s, phase=phase, reference=ref)
    return res


def _plan_of(plan_or_path: FlightPlan | str | Path, variant: str | None) -> FlightPlan:
    plan = plan_or_path if isinstance(plan_or_path, FlightPlan) else load_plan(plan_or_path)
    if variant is None or variant == plan.controller.variant:
        return plan
    if variant not in VARIANTS:
        raise ConfigError(f"controller variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
    return replace(plan, controller=replace(plan.controller, variant=variant))


class Controller:
    """A plan's position controller with its references and envelope restarts (docs/library.md).

    ``step`` once per new LOCAL_POSITION_NED, from the first one after the vehicle is armed in OFFBOARD
    (the takeoff starts there, from where the vehicle stands); send ``accel_sp_ned_mps2`` as
    SET_POSITION_TARGET_LOCAL_NED (type_mask 3135); land when ``done``. Pure: no I/O once built.
    """

    def __init__(self, plan: FlightPlan, config: PositionControllerConfig | None = None) -> None:
        self.plan = plan
        self.config = config if config is not None else controller_config(plan)
        self.rate_hz = float(plan.controller.rate_hz)
        self.takeoff_s = float(plan.plan.takeoff_duration_s)
        self.settle_s = float(plan.plan.settle_s)
        self.track_s = float(track_duration_s(plan))
        self._controller: PositionController = make_position_controller(self.config)
        self._velocity: VelocityConsistency | None = None
        self._refs: FlightReferences | None = None
        self._takeoff_t_s = math.nan
        self._track_t_s = math.nan
        self._last_t_s = math.nan
        self._phase = TAKEOFF

    @classmethod
    def from_plan(
        cls,
        plan_or_path: FlightPlan | str | Path,
        variant: str | None = "ppc",
        *,
        config: PositionControllerConfig | None = None,
    ) -> Controller:
        """The controller of a plan file (or a loaded FlightPlan) with ``variant`` (one of ``VARIANTS``;
        None: the plan's own). ``config``: a PositionControllerConfig to fly instead of the plan's (its
        variant wins). A bad file or key is a one-line ConfigError naming file, table and key."""
        plan = _plan_of(plan_or_path, variant if config is None else config.variant)
        return cls(plan, config)

    # --- state -----------------------------------------------------------------------------------------

    @property
    def variant(self) -> str:
        return self.config.variant

    @property
    def phase(self) -> str:
        """``takeoff`` (also before the first step), ``settle``, ``track`` or ``done``."""
        return self._phase

    @property
    def done(self) -> bool:
        return self._phase == DONE

    @property
    def started(self) -> bool:
        return self._refs is not None

    @property
    def references(self) -> FlightReferences | None:
        """The takeoff and track references in the vehicle's NED frame (None before the first step)."""
        return self._refs

    @property
    def start_ned_m(self) -> np.ndarray | None:
        return None if self._refs is None else self._refs.start_ned_m.copy()

    @property
    def track_start_t_s(self) -> float:
        """Vehicle time the trajectory started at (its envelope restart); NaN before."""
        return self._track_t_s

    @property
    def duration_s(self) -> float:
        """Vehicle seconds from the first step to ``done``: takeoff, settle, trajectory."""
        return self.takeoff_s + self.settle_s + self.track_s

    # --- the schedule ----------------------------------------------------------------------------------

    def start(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray) -> None:
        """Start (or start again) a flight at vehicle time ``t_s`` from the vehicle's position: references
        offset to it, the controller reset, the takeoff begins. ``step`` calls it at the first step."""
        p = np.asarray(p_ned_m, dtype=float)
        v = np.asarray(v_ned_mps, dtype=float)
        if not math.isfinite(t_s) or not np.all(np.isfinite(p)) or not np.all(np.isfinite(v)):
            raise ValueError(
                f"Controller.start needs a finite time, position and velocity, got {t_s}, {p}, {v}"
            )
        self._refs = references_at(self.plan, p)
        self._takeoff_t_s = float(t_s)
        self._track_t_s = math.nan
        self._phase = TAKEOFF
        tau = self.config.velocity_consistency_tau_s
        self._velocity = VelocityConsistency(tau) if tau > 0 else None
        self._controller.reset(float(t_s), p, v, self._refs.takeoff.sample(0.0))
        self._last_t_s = math.nan

    def resume(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray) -> None:
        """Go on after a pause without control (a lost link, another mode meanwhile), as the runner does: the
        reference resumes where it stopped (its clock shifted by the pause), the controller is reset at the
        vehicle's position and velocity now."""
        if self._refs is None or not math.isfinite(self._last_t_s):
            self.start(t_s, p_ned_m, v_ned_mps)
            return
        pause = max(0.0, float(t_s) - self._last_t_s)
        self._takeoff_t_s += pause
        self._track_t_s += pause  # (NaN stays NaN before the trajectory started)
        p = np.asarray(p_ned_m, dtype=float)
        v = np.asarray(v_ned_mps, dtype=float)
        self._controller.reset(float(t_s), p, v, self._reference(float(t_s)))
        self._last_t_s = math.nan

    def _advance(self, t_s: float) -> None:
        """The phase at vehicle time ``t_s`` (flight/machine.py's schedule): settle after ``takeoff_s``,
        track after ``takeoff_s + settle_s`` with the envelope time restarted, done after ``track_s``."""
        if self._phase in (TAKEOFF, SETTLE):
            since = t_s - self._takeoff_t_s
            if since >= self.takeoff_s + self.settle_s:
                self._phase = TRACK
                self._track_t_s = t_s
                # mid-air: the estimate and the critic's weights stay, the plan's envelopes start now
                self._controller.restart_envelope(t_s)
            elif since >= self.takeoff_s:
                self._phase = SETTLE
        if self._phase == TRACK and t_s - self._track_t_s >= self.track_s:
            self._phase = DONE

    def _reference(self, t_s: float) -> RefSample:
        refs = self._refs
        assert refs is not None
        if self._phase in (TAKEOFF, SETTLE):
            return refs.takeoff.sample(t_s - self._takeoff_t_s)
        return refs.track.sample(t_s - self._track_t_s)  # clamped at its end once done

    # --- the step --------------------------------------------------------------------------------------

    def step(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray) -> ControllerStep:
        """One control step at vehicle time ``t_s`` (s, the vehicle's clock) from the estimate's NED position
        (m) and velocity (m/s): the setpoint to send and what it was computed from. The first step starts
        the flight (``start``). Non-finite input is survived as Contract 2 says (``valid`` False: the last
        setpoint held, then hover); irregular and repeated times too."""
        t = float(t_s)
        p = np.asarray(p_ned_m, dtype=float)
        v = np.asarray(v_ned_mps, dtype=float)
        if self._refs is None:
            self.start(t, p, v)
        if math.isfinite(t):
            self._advance(t)
            if self._velocity is not None:
                v = self._velocity.update(t, p, v)
        ref = self._reference(t)
        out = self._controller.step(t, p, v, ref)
        if out.valid:
            self._last_t_s = t
        return _copied(out, t, self._phase, ref)
