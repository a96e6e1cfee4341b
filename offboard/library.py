"""The controller as a library: a plan's controller, references and envelope restarts behind one
``step(t_s, p_ned_m, v_ned_mps)`` for code that runs its own MAVLink loop (MAVSDK, pymavlink, ROS 2), with
no sockets, threads or clocks of its own (docs/library.md).

``offboard fly`` builds the same pieces inside its runner (offboard/flight/runner.py, loop.py): the plan's
PositionControllerConfig (flight/setup.py), its references offset to where the vehicle stands when the climb
starts (flight/reference.py), the velocity made consistent with the position (control/velocity.py), and the
schedule the flight machine keeps (flight/machine.py, docs/takeoff.md): from the first step (armed, on the
ground) the ground hold's setpoints for ``[takeoff] ground_hold_s`` (through PX4's take-off ramp), then the
controller reset on the ground under the take-off envelope, the climb and the settle, then the plan's
envelopes with their time restarted when the trajectory starts (the estimator and critic go on), the
trajectory for ``track_s``. ``Controller`` keeps that schedule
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
from offboard.control.envelope import Envelope
from offboard.control.velocity import VelocityConsistency
from offboard.errors import ConfigError
from offboard.flight.reference import FlightReferences, ground_hold_accel, references_at, track_duration_s
from offboard.flight.setup import controller_config
from offboard.trajectory import RefSample

GROUND, TAKEOFF, SETTLE, TRACK, DONE = "ground", "takeoff", "settle", "track", "done"
PHASES = (GROUND, TAKEOFF, SETTLE, TRACK, DONE)


@dataclass(frozen=True)
class ControllerStep(StepOutput):
    """One step's result: Contract 2's StepOutput (``accel_sp_ned_mps2`` is the setpoint to send, NED,
    gravity excluded; with ``pos_sp_ned_m`` set, the px4 variant's position + velocity setpoint) with its
    own copies of the arrays, plus what the runner logs beside it: the vehicle time, the phase and the
    reference flown at this step. In the ground hold the setpoint is the hold's, no controller ran (errors,
    bounds and margin NaN) and there is no reference yet."""

    t_s: float = math.nan
    phase: str = GROUND  # one of PHASES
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


def _ground_step(t_s: float, accel: np.ndarray) -> ControllerStep:
    """A step of the ground hold: its setpoint, no controller output."""
    z3, nan3, nan6 = np.zeros(3), np.full(3, math.nan), np.full(6, math.nan)
    return ControllerStep(
        accel, accel.copy(), z3, z3.copy(), nan3, nan3.copy(), nan6, nan6.copy(), math.nan, True, False,
        z3.copy(), np.zeros(0), math.nan, 0, math.nan, t_s=t_s, phase=GROUND,
    )  # fmt: skip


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
        self.ground_hold_s = float(plan.takeoff.ground_hold_s)
        self.takeoff_s = float(plan.plan.takeoff_duration_s)
        self.settle_s = float(plan.plan.settle_s)
        self.takeoff_envelopes = tuple(plan.takeoff.envelopes)  # the climb's (docs/takeoff.md)
        self.track_envelopes = tuple(self.config.envelopes)  # the plan's, from the trajectory on
        self.track_s = float(track_duration_s(plan))
        self._controller: PositionController = make_position_controller(self.config)
        # the climb's USDE constant, then the plan's from the trajectory on (docs/takeoff.md); both gain
        # ceilings computed now, as the runner does, never in flight
        self.takeoff_usde_k_s = plan.takeoff.usde_k_s
        self.track_usde_k_s = self.config.usde_k_s if self.takeoff_usde_k_s is not None else None
        if self.takeoff_usde_k_s is not None:
            self._controller.set_usde_k(self.takeoff_usde_k_s)
            self._controller.set_usde_k(self.config.usde_k_s)
        tau = self.config.velocity_consistency_tau_s  # one filter for the whole flight, as the runner's
        self._velocity = VelocityConsistency(tau) if tau > 0 else None
        self._refs: FlightReferences | None = None
        self._started = False
        self._hold_steps = 0
        self._takeoff_t_s = math.nan
        self._track_t_s = math.nan
        self._last_t_s = math.nan
        self._phase = GROUND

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
        """``ground`` (the ground hold; also before the first step), ``takeoff``, ``settle``, ``track`` or
        ``done``."""
        return self._phase

    @property
    def done(self) -> bool:
        return self._phase == DONE

    @property
    def started(self) -> bool:
        return self._started

    @property
    def references(self) -> FlightReferences | None:
        """The takeoff and track references in the vehicle's NED frame (None before the climb starts)."""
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
        """Vehicle seconds from the first step to ``done``: ground hold, climb, settle, trajectory."""
        return self.ground_hold_s + self.takeoff_s + self.settle_s + self.track_s

    # --- the schedule ----------------------------------------------------------------------------------

    def start(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray) -> None:
        """Start (or start again) a flight at vehicle time ``t_s``, armed on the ground: the ground hold
        begins (with ``ground_hold_s`` = 0 the climb at once). ``step`` calls it at the first step."""
        p = np.asarray(p_ned_m, dtype=float)
        v = np.asarray(v_ned_mps, dtype=float)
        if not math.isfinite(t_s) or not np.all(np.isfinite(p)) or not np.all(np.isfinite(v)):
            raise ValueError(f"Controller.start needs a finite time, position and velocity: {t_s}, {p}, {v}")
        self._started = True
        self._refs = None
        self._hold_steps = 0
        self._takeoff_t_s = float(t_s) + self.ground_hold_s  # the climb's start
        self._track_t_s = math.nan
        self._phase = GROUND
        self._last_t_s = math.nan

    def observe(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray) -> None:
        """A position before the flight starts (while hover setpoints stream before OFFBOARD and arming):
        the velocity filter learns the estimate's bias from it, as the runner's does from its first
        position on. Optional; ``step`` after arming is what flies."""
        if self._velocity is not None:
            self._velocity.update(
                float(t_s), np.asarray(p_ned_m, dtype=float), np.asarray(v_ned_mps, dtype=float)
            )

    def _climb(self, t_s: float, p: np.ndarray, v: np.ndarray) -> None:
        """The ground hold is over: references from where the vehicle stands, the controller reset there
        under the take-off envelope."""
        self._refs = references_at(self.plan, p)
        self._phase = TAKEOFF
        self._controller.reset(t_s, p, v, self._reference(t_s))
        self._fly_phase(self.takeoff_envelopes, self.takeoff_usde_k_s)

    def _fly_phase(self, envelopes: tuple[Envelope, ...], usde_k_s: float | None) -> None:
        """The take-off's or the trajectory's envelopes and USDE constant (as flight/loop.py's)."""
        if envelopes:
            self._controller.set_envelopes(envelopes)
        if usde_k_s is not None:
            self._controller.set_usde_k(usde_k_s)

    def resume(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray) -> None:
        """Go on after a pause without control (a lost link, another mode meanwhile), as the runner does: the
        reference resumes where it stopped (its clock shifted by the pause), the controller is reset at the
        vehicle's position and velocity now."""
        if self._refs is None or not math.isfinite(self._last_t_s):
            self.start(t_s, p_ned_m, v_ned_mps)  # (not climbing yet: the hold again)
            return
        pause = max(0.0, float(t_s) - self._last_t_s)
        self._takeoff_t_s += pause
        self._track_t_s += pause  # (NaN stays NaN before the trajectory started)
        p = np.asarray(p_ned_m, dtype=float)
        v = np.asarray(v_ned_mps, dtype=float)
        self._controller.reset(float(t_s), p, v, self._reference(float(t_s)))
        if self._phase in (TAKEOFF, SETTLE):
            self._fly_phase(self.takeoff_envelopes, self.takeoff_usde_k_s)
        self._last_t_s = math.nan

    def _advance(self, t_s: float, p: np.ndarray, v: np.ndarray) -> None:
        """The phase at vehicle time ``t_s`` (flight/machine.py's schedule): the climb after the ground hold,
        settle after ``takeoff_s``, track after ``takeoff_s + settle_s`` under the plan's envelopes with
        their time restarted, done after ``track_s``."""
        if self._phase == GROUND and t_s - self._takeoff_t_s >= 0.0 and np.all(np.isfinite(p + v)):
            self._climb(t_s, p, v)  # (a non-finite sample never anchors the references: the next one)
        if self._phase in (TAKEOFF, SETTLE):
            since = t_s - self._takeoff_t_s
            if since >= self.takeoff_s + self.settle_s:
                self._phase = TRACK
                self._track_t_s = t_s
                # mid-air: the estimate and the critic's weights stay, the plan's envelopes start now
                self._fly_phase(self.track_envelopes, self.track_usde_k_s)
                self._controller.restart_envelope(t_s)
            elif since >= self.takeoff_s:
                self._phase = SETTLE
        if self._phase == TRACK and t_s - self._track_t_s >= self.track_s:
            self._phase = DONE

    def _reference(self, t_s: float) -> RefSample:
        refs = self._refs
        assert refs is not None
        if self._phase in (TAKEOFF, SETTLE):
            return refs.takeoff.sample(max(0.0, t_s - self._takeoff_t_s))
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
        if not self._started:
            self.start(t, p, v)
        if self._velocity is not None:  # every sample, the ground hold's too (as the runner's)
            v = self._velocity.update(t, p, v)
        if math.isfinite(t):
            self._advance(t, p, v)
        if self._phase == GROUND:
            self._hold_steps += 1
            return _ground_step(t, ground_hold_accel(self._hold_steps - 1))
        ref = self._reference(t)
        out = self._controller.step(t, p, v, ref)
        if out.valid:
            self._last_t_s = t
        return _copied(out, t, self._phase, ref)
