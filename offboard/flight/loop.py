"""One pass of the flight loop (composition, FlightRunner's base class): a new LOCAL_POSITION_NED is one
control step on the vehicle clock, the machine decides, exactly one setpoint goes out while streaming, and
only then the log; without a new position the last setpoint is re-sent. Also how a machine command becomes
a MAVLink command. The threads and the lock around a pass are described in runner.py.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from offboard.clock import VehicleClock
from offboard.config import FlightPlan
from offboard.control import PositionController, StepOutput
from offboard.control.envelope import Envelope
from offboard.control.velocity import VelocityConsistency
from offboard.flight.failsafe import implausible
from offboard.flight.flight_log import FlightLogging
from offboard.flight.machine import Cmd, CommandReport, Decision, FlightMachine, Observation, Phase
from offboard.flight.reference import FlightReferences, ground_hold_accel, references_at
from offboard.flight.watch import VehicleWatch
from offboard.trajectory import RefSample
from offboard.transport.link import (
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_LAND,
    MAV_LANDED_STATE_IN_AIR,
    MODE_HOLD,
    MODE_OFFBOARD,
    PendingCommand,
    Telemetry,
    VehicleLink,
    set_mode_params,
)

MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_STATE_CRITICAL = 5  # HEARTBEAT system_status while a failsafe is active (docs/px4.md §6)
RECORDER_WINDOW = 0.5  # of a telemetry period after each position: the recorder writes in it (pace())

ProgressFn = Callable[[str, float, float, float], None]  # (phase, t_s, |e_p| m, margin)


@dataclass
class LoopState:
    """The control loop's state between passes (one pass at a time, under ``ControlLoop._step_lock``)."""

    machine: FlightMachine
    controller: PositionController
    vclock: VehicleClock
    t_wall0: float
    rate_hz: float
    last_seq: int = 0
    last_hb: int = -1
    pending: PendingCommand | None = None
    pending_cmd: Cmd | None = None
    last_accel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # the controller sees the estimate's velocity made consistent with its position (None: as reported)
    velocity_filter: VelocityConsistency | None = None
    # the last position/velocity setpoint for PX4's own controller (the px4 variant), None: acceleration only
    last_pos_vel: tuple[np.ndarray, np.ndarray] | None = None
    refs: FlightReferences | None = None
    t_s: float | None = None
    last_t: float | None = None
    out: StepOutput | None = None
    inside: bool = True
    p: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    phase: Phase = Phase.CONNECT
    control: bool = False
    done: bool = False
    final: tuple[Cmd, bool] | None = None  # the abort's command, sent synchronously after the loop
    error: BaseException | None = None  # raised in a pass on the link's reader thread
    input_pending: Callable[[], bool] | None = None  # the link's "bytes are waiting" poll, if it has one
    valid_now: bool = False  # the last position received was valid
    bad_run: int = 0  # invalid positions since the last valid one
    # the envelopes flown from the climb's start (the plan's [takeoff]) and from the trajectory's; () keeps
    # the controller's own
    takeoff_envelopes: tuple[Envelope, ...] = ()
    track_envelopes: tuple[Envelope, ...] = ()
    # the USDE constant of the climb and settle, and from the trajectory's start; None: the controller's
    takeoff_usde_k_s: float | None = None
    track_usde_k_s: float | None = None
    hold_steps: int = 0  # setpoints sent in the take-off's ground hold so far


class ControlLoop(FlightLogging):
    """One pass of the flight's loop, for FlightRunner (its base class): telemetry in, the machine's
    decision, the controller's step, the setpoint out, then the log. The runner owns the flight around it
    (log, connect, the waiting thread, finish) and sets the attributes declared here."""

    plan: FlightPlan
    link: VehicleLink
    speed: float
    progress: ProgressFn | None
    _loop: LoopState | None
    _step_lock: threading.Lock
    _watch: VehicleWatch

    if TYPE_CHECKING:

        @property
        def interrupts(self) -> int: ...

    def _issue(self, cmd: Cmd, armed: bool) -> PendingCommand:
        return self.link.command_async(*self._command_args(cmd, armed))

    def _on_position(self, tel: Telemetry) -> None:
        """The link's position handler: one control step on the link's reader thread."""
        loop = self._loop
        if loop is None:
            return
        with self._step_lock:
            if loop.done or tel.position_seq <= loop.last_seq:
                return
            try:
                self._step(loop, tel, True)
            except BaseException as exc:  # raised again on the runner's thread
                loop.error = exc
                loop.done = True

    def _report_progress(self, loop: LoopState) -> None:
        assert self.progress is not None
        out, control = loop.out, loop.control
        e = float(np.linalg.norm(out.e_p_m)) if (out is not None and control) else math.nan
        mg = float(out.margin) if (out is not None and control) else math.nan
        self.progress(loop.phase.value, loop.t_s if loop.t_s is not None else 0.0, e, mg)

    def _step(self, loop: LoopState, tel: Telemetry, new: bool) -> None:
        """One pass of the loop (under ``_step_lock``): a new position (``new``) is one control step and one
        setpoint; otherwise the last setpoint is re-sent. The machine decides in both cases."""
        now = time.monotonic()
        self._watch.heartbeat(tel)
        new = self._take_position(loop, tel, new)
        t_s = loop.t_s
        report = self._command_report(loop, t_s)
        d = loop.machine.decide(self._observe(loop, tel, now - loop.t_wall0, report))
        self._carry_out(loop, d, tel, t_s)
        if loop.machine.done:
            loop.done = True
            self._record_status(loop, tel, t_s)
            return
        if t_s is not None:
            self._restart(loop, d, t_s)
            if d.stream and new:
                self._control_step(loop, d, tel, t_s)
            elif d.stream:  # telemetry stalled: re-send
                self._send_setpoint(self.link, loop.last_accel, loop.last_pos_vel, tel.time_boot_ms)
                self._record_setpoint(t_s, loop.last_accel, loop.last_pos_vel)
        self._record_status(loop, tel, t_s)  # (after the setpoint: a new heartbeat is not urgent)
        if new and t_s is not None:
            self._record_telemetry(tel, t_s)
        if new and self._rec is not None:
            # The loop is idle until the next position, which may come early (telemetry jitters): the
            # recorder's window to write in ends at a fraction of a period, or when input is waiting.
            self._rec.pace(
                tel.position_mono_s + RECORDER_WINDOW / (loop.rate_hz * self.speed), loop.input_pending
            )

    def _take_position(self, loop: LoopState, tel: Telemetry, new: bool) -> bool:
        """A new LOCAL_POSITION_NED: checked (an implausible one is not a position: its age grows as in
        silence, link loss), then the loop's time, position and velocity. Returns whether it was one."""
        if not new:
            return False
        loop.last_seq = tel.position_seq
        bad = implausible(tel.position_ned_m.tolist(), tel.velocity_ned_mps.tolist())
        self._watch.position(tel, not bad)
        loop.valid_now = not bad
        if bad:  # never the controller's input
            self._note_bad_telemetry(loop, bad, tel)
            return False
        if loop.bad_run:
            self._event("info", f"valid telemetry again after {loop.bad_run} invalid position(s)", loop.t_s)
            loop.bad_run = 0
        t_s = loop.t_s = loop.vclock.update_ms(tel.time_boot_ms)
        loop.p = tel.position_ned_m
        vc = loop.velocity_filter
        loop.v = (
            tel.velocity_ned_mps if vc is None else vc.update(t_s, tel.position_ned_m, tel.velocity_ned_mps)
        )
        if self._stats["first_t"] is None:
            self._stats["first_t"] = t_s
        self._stats["last_t"] = t_s
        return True

    def _command_report(self, loop: LoopState, t_s: float | None) -> CommandReport | None:
        """The answer to the command in flight, once it came (an event either way)."""
        pending = loop.pending
        if pending is None or not pending.done():
            return None
        r = pending.result()
        assert loop.pending_cmd is not None
        report = CommandReport(loop.pending_cmd, r.accepted, r.reason)
        self._event(
            "info" if r.accepted else "error",
            f"{loop.pending_cmd.value}: {'accepted' if r.accepted else r.reason}",
            t_s,
        )
        loop.pending = None
        loop.pending_cmd = None
        return report

    def _observe(
        self, loop: LoopState, tel: Telemetry, wall_s: float, report: CommandReport | None
    ) -> Observation:
        return Observation(
            wall_s=wall_s,
            t_s=loop.t_s,
            heartbeat=tel.heartbeat_count > 0,
            position_valid=loop.valid_now,
            telemetry_age_s=self._watch.valid_age_s(),
            mode=tel.mode,
            armed=tel.armed,
            landed=tel.landed_state != MAV_LANDED_STATE_IN_AIR,
            inside=loop.inside,
            interrupts=self.interrupts,
            command=report,
            rebooted=loop.vclock.rebooted,
            failsafe=tel.armed and tel.system_status == MAV_STATE_CRITICAL,
        )

    def _carry_out(self, loop: LoopState, d: Decision, tel: Telemetry, t_s: float | None) -> None:
        """The decision's phase and command: an event each; the command issued (an abort's is left to the
        runner's thread, which waits for its ACK)."""
        loop.phase, loop.control = d.phase, d.control
        if d.changed:
            self._phase_event(d.phase, d.reason, t_s)
        if d.command is None:
            return
        self._event("info", f"command {d.command.value}", t_s)
        if loop.machine.done:
            loop.final = (d.command, tel.armed)
        else:
            loop.pending = self._issue(d.command, tel.armed)
            loop.pending_cmd = d.command

    def _restart(self, loop: LoopState, d: Decision, t_s: float) -> None:
        """A controller reset (the references built at the first one, from where the vehicle is) or an
        envelope restart, with the take-off's or the plan's envelopes."""
        controller, p = loop.controller, loop.p
        if d.reset_controller:
            if loop.refs is None:
                loop.refs = references_at(self.plan, p)
                self._event(
                    "info", f"references relative to the start position {np.round(p, 3).tolist()}", t_s
                )
            controller.reset(t_s, p, loop.v, self._reference(loop.refs, d.reference, t_s, loop.machine))
            if d.reference in ("takeoff", "settle"):
                self._fly_phase(controller, loop.takeoff_envelopes, loop.takeoff_usde_k_s)
            loop.last_t = None
        if d.restart_envelope:
            self._fly_phase(controller, loop.track_envelopes, loop.track_usde_k_s)
            controller.restart_envelope(t_s)

    @staticmethod
    def _fly_phase(
        controller: PositionController, envelopes: tuple[Envelope, ...], usde_k_s: float | None
    ) -> None:
        """The take-off's or the trajectory's envelopes and USDE constant (docs/takeoff.md)."""
        if envelopes:
            controller.set_envelopes(envelopes)
        if usde_k_s is not None:
            controller.set_usde_k(usde_k_s)

    def _setpoint(
        self, loop: LoopState, d: Decision, t_s: float
    ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray] | None, tuple[RefSample, StepOutput] | None]:
        """(acceleration, position + velocity or None, what to record) of this step: the controller's, the
        ground hold's, or zero (hover)."""
        if d.control and loop.refs is not None:
            ref = self._reference(loop.refs, d.reference, t_s, loop.machine)
            out = loop.out = loop.controller.step(t_s, loop.p, loop.v, ref)
            accel = np.asarray(out.accel_sp_ned_mps2, dtype=float)
            pos_vel = (
                None
                if out.pos_sp_ned_m is None or out.vel_sp_ned_mps is None
                else (out.pos_sp_ned_m, out.vel_sp_ned_mps)
            )
            loop.inside = bool(out.inside)
            self._note_validity(bool(out.valid), t_s, loop.p, loop.v, accel)
            return accel, pos_vel, (ref, out)
        loop.inside = True
        if d.reference == "ground":
            loop.hold_steps += 1
            return ground_hold_accel(loop.hold_steps - 1), None, None
        return np.zeros(3), None, None

    def _control_step(self, loop: LoopState, d: Decision, tel: Telemetry, t_s: float) -> None:
        """A new position while streaming: one setpoint out, then (only then) its records."""
        t_in = tel.position_mono_s
        accel, pos_vel, recorded = self._setpoint(loop, d, t_s)
        if not all(map(math.isfinite, accel.tolist())):  # (numpy's isfinite: ~15 us more in the loop)
            self._event("error", f"controller produced a non-finite setpoint {accel}; sending hover", t_s)
            accel = np.zeros(3)
        self._send_setpoint(self.link, accel, pos_vel, tel.time_boot_ms)
        t_out = time.monotonic()
        loop.last_accel, loop.last_pos_vel = accel, pos_vel
        # Recording only after the setpoint is out: the loop latency never includes the log.
        if recorded is not None:
            self._record_control(t_s, recorded[0], recorded[1], d.phase)
        self._record_setpoint(t_s, accel, pos_vel)
        last_t = loop.last_t
        dt = (t_s - last_t) if last_t is not None else 0.0
        missed = last_t is not None and dt > 1.5 / loop.rate_hz
        if missed:
            self._stats["missed"] += 1
        loop.last_t = t_s
        if self._rec is not None:  # (no message built for no log)
            self._write("/loop/timing", {"t_s": t_s, "dt_s": dt, "compute_s": t_out - t_in, "missed": missed})

    @staticmethod
    def _send_setpoint(
        link: VehicleLink,
        accel: np.ndarray,
        pos_vel: tuple[np.ndarray, np.ndarray] | None,
        time_boot_ms: int,
    ) -> None:
        """Acceleration only (our controllers), or position + velocity + acceleration feed-forward (PX4's
        own position controller flies it: the px4 variant)."""
        if pos_vel is None:
            link.send_accel_ned(accel, time_boot_ms)
        else:
            link.send_position_target_ned(pos_vel[0], pos_vel[1], accel, time_boot_ms)

    def _command_args(self, cmd: Cmd, armed: bool) -> tuple[int, list[float]]:
        if cmd is Cmd.RETURN:
            return MAV_CMD_NAV_RETURN_TO_LAUNCH, [math.nan] * 7
        if cmd is Cmd.HOLD:
            return MAV_CMD_DO_SET_MODE, set_mode_params(*MODE_HOLD, armed)
        if cmd is Cmd.LAND:
            return MAV_CMD_NAV_LAND, [math.nan] * 7
        if cmd is Cmd.ARM:
            return MAV_CMD_COMPONENT_ARM_DISARM, [1.0]
        return MAV_CMD_DO_SET_MODE, set_mode_params(*MODE_OFFBOARD, armed)

    def _reference(self, refs: FlightReferences, which: str, t_s: float, machine: FlightMachine) -> RefSample:
        st = machine.state
        if which in ("takeoff", "settle", "ground"):
            return refs.takeoff.sample(max(0.0, t_s - st.takeoff_t_s))
        return refs.track.sample(t_s - st.track_t_s)
