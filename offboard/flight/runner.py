"""Wiring: vehicle link + flight machine + controller + recorder. One flight, end to end.

Loop: each new LOCAL_POSITION_NED is one control step on the vehicle clock (``time_boot_ms``); the machine
decides; while streaming, exactly one SET_POSITION_TARGET_LOCAL_NED (frame 1, type_mask 3135, acceleration
only; 3072, the reference as position + velocity + acceleration, for the px4 variant) goes out per step.
When no new position arrives within 1.5 telemetry periods (wall time) the last setpoint is re-sent, until
the stale-telemetry policy acts.

Threads: with a link that has a reader thread (MAVLink), the step runs in the link's position handler, on
that thread: recv -> decode -> machine -> controller -> encode -> send with no wake-up of another thread
(the hand-off cost most of the loop's latency). The runner's own thread waits on the link and supervises:
it steps the silence (re-send, stale telemetry), reports progress and sends the abort's synchronous Hold
(its ACK arrives through the reader thread, which must not wait for it). One pass at a time, under a lock;
the machine stays pure. With the in-process link (no threads) the runner's thread steps every pass.
Recording happens after the setpoint is out. The pass itself is ControlLoop's (loop.py), this class's base.

Landing: AUTO.LAND (MAV_CMD_NAV_LAND) after the trajectory, then wait for the vehicle to disarm itself
(PX4 auto-disarms COM_DISARM_LAND = 2 s after touchdown). This is what PX4 does best on its own (its
land detector, ground contact, disarm) and works the same on a real vehicle and on sim_bridge.

The log is always finished: normal end, abort, interrupt, SIGTERM (via ``interrupt()``) or exception.
"""

from __future__ import annotations

import gc
import logging
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from offboard.clock import VehicleClock
from offboard.config import FlightPlan
from offboard.control import PositionControllerConfig, make_position_controller
from offboard.control.output import PositionController
from offboard.control.velocity import VelocityConsistency
from offboard.errors import NoVehicle, OffboardError
from offboard.flight import records
from offboard.flight.flight_log import StepHook
from offboard.flight.loop import ControlLoop, LoopState, ProgressFn
from offboard.flight.machine import CMD_MODE, Cmd, FlightMachine, MachineConfig, Observation, Phase
from offboard.flight.records import ErrorStats, FlightResult, Recorder
from offboard.flight.reference import track_duration_s
from offboard.flight.setup import controller_config
from offboard.flight.watch import VehicleWatch
from offboard.transport.link import (
    MAV_CMD_REQUEST_MESSAGE,
    MSG_LOCAL_POSITION_NED,
    PositionHandler,
    Telemetry,
    VehicleLink,
)

log = logging.getLogger(__name__)

AIRBORNE = frozenset({Phase.TAKEOFF, Phase.TRACK, Phase.LINK_LOST, Phase.RESUME})
SWITCH_INTERVAL_S = 2e-4  # the interpreter's thread switch interval while flying (default 5 ms)


class FlightRunner(ControlLoop):
    def __init__(
        self,
        plan: FlightPlan,
        link: VehicleLink,
        *,
        log_path: Path | None = None,
        speed: float = 1.0,
        progress: ProgressFn | None = None,
        connection: str = "",
        record_raw: bool = True,
        controller_cfg: PositionControllerConfig | None = None,
        on_step: StepHook | None = None,
        controller_factory: Callable[[PositionControllerConfig], Any] | None = None,
    ) -> None:
        """``controller_cfg``: the plan's controller config when the caller built it already (``offboard
        fly`` does, before anything starts); otherwise the runner builds it. ``on_step``: see StepHook."""
        self.plan = plan
        self.controller_cfg = controller_cfg
        self.on_step = on_step
        self.controller_factory = controller_factory  # the controller of cfg (identify wraps the plan's)
        self.link = link
        self.log_path = log_path
        self.speed = max(1e-3, float(speed))
        self.progress = progress
        self.connection = connection or link.url
        self.record_raw = record_raw
        self._interrupts = 0
        self._invalid_run = 0  # consecutive control steps with non-finite controller input
        self._autopilot_version = ""
        self._scheduling = ""  # the control thread's scheduling, as the link reports it
        self._rec: Recorder | None = None
        self._machine: FlightMachine | None = None
        self._lock = threading.Lock()
        self._step_lock = threading.Lock()  # one loop pass at a time (reader thread or this one)
        self._loop: LoopState | None = None
        self._watch = VehicleWatch(link, self.speed)  # telemetry ages (link loss), the state left in

    # called from signal handlers or other threads
    def interrupt(self) -> None:
        with self._lock:
            self._interrupts += 1

    @property
    def phase(self) -> Phase | None:
        """The flight's phase now (None before the flight machine exists); any thread."""
        m = self._machine
        return m.phase if m is not None else None

    @property
    def interrupts(self) -> int:
        with self._lock:
            return self._interrupts

    @property
    def recorder(self) -> Recorder | None:
        """The flight's log once it is open (``open_log``, or ``run`` itself), None before that or without
        one. Other threads may write to it while the flight runs (the ground truth does: its ``write`` only
        enqueues); finishing it is the runner's."""
        return self._rec

    def _open_recorder(self) -> None:
        if self.log_path is None:
            return
        from offboard.recording import Recorder as McapRecorder
        from offboard.recording import host_info

        meta = {
            "run": {**records.run_info(self.plan, self.connection), **host_info()},
            "config": self.plan.flatten(),
        }
        rec: Recorder = McapRecorder(self.log_path, meta, self.plan.source)
        self._rec = rec
        if self.record_raw:

            def raw(
                direction: str, buf: bytes, msgid: int, sysid: int, compid: int, seq: int, name: str
            ) -> None:
                rec.mavlink(direction, time.time_ns(), buf, msgid, sysid, compid, seq, name=name)

            self.link.raw_hook = raw

    def open_log(self) -> None:
        """Open the flight log now, before connecting: a path that cannot be written (or already holds a
        log) raises LogError here, as the user's error, rather than aborting a flight. ``run`` opens it
        itself when this was not called."""
        if self._rec is None:
            self._open_recorder()

    # --- run -----------------------------------------------------------------------------------------------

    def run(self) -> FlightResult:
        # Threads hand the GIL over within 0.2 ms instead of 5 ms: the recorder's writer thread must never
        # hold the control loop up for a whole switch interval.
        old_switch = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        # Everything alive before the flight (modules, pymavlink's dialect, numpy: ~50k objects) is never
        # scanned again: a full collection in flight costs what the flight allocated, not ~13 ms.
        gc.freeze()
        try:
            return self._run()
        finally:
            gc.unfreeze()
            sys.setswitchinterval(old_switch)

    def _run(self) -> FlightResult:
        t_wall0 = time.monotonic()
        self._stats: dict[str, Any] = {
            "err": ErrorStats(),
            "viol": 0,
            "track_viol": 0,
            "bad_telemetry": 0,
            "first_t": None,
            "last_t": None,
            "missed": 0,
            "invalid": 0,
        }
        reason = ""
        outcome = "aborted"
        try:
            self.open_log()
            self.link.text_hook = self._on_text
            self._fly(t_wall0)
            m = self._machine
            assert m is not None
            outcome = m.outcome
            if m.completed:  # the violations the log shows while tracking decide, not the machine's count
                outcome = "completed_with_breach" if self._stats["track_viol"] else "completed"
            reason = m.reason
        except OffboardError as exc:
            reason = str(exc)
            self._event("error", reason)
            self._hold_if_ours()
        except BaseException as exc:
            reason = f"internal error: {type(exc).__name__}: {exc}"
            self._event("fatal", reason)
            self._hold_if_ours()
            self._finish(outcome, reason)
            raise
        return self._finish(outcome, reason)

    def _hold_if_ours(self) -> None:
        loop = self._loop
        if loop is not None and loop.phase in AIRBORNE:
            self._watch.hold_if_offboard(self._command_args(Cmd.HOLD, True), loop.rate_hz, self._event)

    def _finish(self, outcome: str, reason: str) -> FlightResult:
        st = self._stats
        path: str | None = None
        result = records.result_of(outcome, reason, st)
        result.vehicle_left = self._watch.left()
        if outcome == "aborted":
            self._event("error", f"aborted: {reason}; left: {result.vehicle_left}")
        elif outcome == "completed_with_breach":
            n = result.tracking_violations
            self._event("warning", f"envelope not kept: {n} violations while tracking")
        try:
            self.link.close()
        except Exception:  # closing must never lose the log
            log.exception("closing the link failed")
        if self._rec is not None:
            summary = result.to_json_dict()
            summary.pop("log")
            summary["missed_steps"] = st["missed"]
            summary["invalid_steps"] = st["invalid"]
            summary["autopilot_version"] = self._autopilot_version
            if self._scheduling:
                summary["control_thread"] = self._scheduling
            summary["dropped"] = self._rec.dropped
            path = str(self._rec.finish(summary))
            if self._rec.error:  # the log is incomplete: say so with the result, not only in the logging
                result.extra["log_error"] = self._rec.error
        elif self.log_path is not None:
            path = None
        result.log = path
        return result

    def _on_text(self, severity: int, text: str) -> None:
        self._event(records.SEVERITY_LEVEL.get(severity, "info"), f"vehicle: {text}")

    def _read_parameters(self) -> None:
        """The vehicle's parameters into the log, once (offboard/transport/params.py): a vehicle that does not
        answer costs a few seconds at most and a warning; the flight goes on."""
        read = getattr(self.link, "read_parameters", None)
        if read is None:
            return
        params = read(cancel=lambda: self.interrupts > 0)
        self._event("info" if params.complete else "warning", params.describe())
        if params.answered:
            self._write("/vehicle/parameters", params.record())

    def _fly(self, t_wall0: float) -> None:
        """Connect, hand-shake, then step the loop until the machine is done (the stages below)."""
        plan = self.plan
        machine = self._machine = FlightMachine(self._machine_config())
        cfg = self.controller_cfg if self.controller_cfg is not None else controller_config(plan)
        controller = self._make_controller(cfg)
        self._phase_event(Phase.CONNECT, "connecting", None)
        tel = self._connect(machine)
        self._handshake(tel)
        loop = self._loop = LoopState(
            machine=machine,
            controller=controller,
            vclock=VehicleClock(),
            t_wall0=t_wall0,
            rate_hz=plan.controller.rate_hz,
            input_pending=getattr(self.link, "input_pending", None),
            takeoff_envelopes=plan.takeoff.envelopes,
            track_envelopes=tuple(cfg.envelopes),
            takeoff_usde_k_s=plan.takeoff.usde_k_s,
            track_usde_k_s=cfg.usde_k_s if plan.takeoff.usde_k_s is not None else None,
            velocity_filter=(
                VelocityConsistency(cfg.velocity_consistency_tau_s)
                if cfg.velocity_consistency_tau_s > 0
                else None
            ),
        )
        self._supervise(loop)
        if loop.error is not None:
            raise loop.error
        if loop.final is not None:  # the abort's Hold: sent now, synchronously (its ACK comes via the reader)
            self._send_final(loop)

    def _machine_config(self) -> MachineConfig:
        plan = self.plan
        fs = plan.failsafe
        return MachineConfig(
            prestream_s=1.0,
            ground_hold_s=plan.takeoff.ground_hold_s,
            takeoff_s=plan.plan.takeoff_duration_s,
            settle_s=plan.plan.settle_s,
            track_s=track_duration_s(plan),
            stale_s=fs.stale_telemetry_s,
            connect_timeout_s=fs.connect_timeout_s,
            position_timeout_s=fs.position_timeout_s,
            land_timeout_s=fs.land_timeout_s,
            on_breach=fs.on_breach,
            url=self.connection,
            link_loss_timeout_s=fs.link_loss_timeout_s,
            resume_on_link=fs.resume_on_link,
            link_loss_action=fs.link_loss_action,
        )

    def _make_controller(self, cfg: PositionControllerConfig) -> PositionController:
        controller = (self.controller_factory or make_position_controller)(cfg)
        takeoff_k_s = self.plan.takeoff.usde_k_s
        if takeoff_k_s is not None:  # the gain ceilings of both constants now (~4 s the first
            controller.set_usde_k(takeoff_k_s)  # time), never in flight at the climb's start
            controller.set_usde_k(cfg.usde_k_s)
        return controller

    def _connect(self, machine: FlightMachine) -> Telemetry:
        """The vehicle's first heartbeat, waited for in short slices (Ctrl-C while waiting stops at once)."""
        timeout_s = self.plan.failsafe.connect_timeout_s
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                return self.link.open(max(0.01, min(0.25, deadline - time.monotonic())))
            except NoVehicle:
                if self.interrupts:
                    raise OffboardError(
                        f"interrupted while waiting for a vehicle on {self.connection}"
                    ) from None
                if time.monotonic() >= deadline:
                    machine.decide(Observation(wall_s=timeout_s + 1.0))  # CONNECT -> ABORTED
                    raise NoVehicle(
                        f"no PX4 autopilot heartbeat on {self.connection} within {timeout_s:g} s"
                    ) from None

    def _handshake(self, tel: Telemetry) -> None:
        """What a ground station asks first: the autopilot's version, its parameters, the position rate."""
        link = self.link
        self._event("info", f"autopilot heartbeat from sysid {tel.sysid} ({tel.mode})")
        self._scheduling = str(getattr(link, "scheduling", ""))
        if self._scheduling:
            self._event("info", f"control step on the link's reader thread, scheduling {self._scheduling}")
        ver = link.command(MAV_CMD_REQUEST_MESSAGE, [148.0])  # AUTOPILOT_VERSION (as MAVSDK and QGC ask)
        self._autopilot_version = str(getattr(link, "autopilot_version", "")) if ver.accepted else ""
        if self._autopilot_version:
            self._event("info", f"autopilot version {self._autopilot_version}")
        self._read_parameters()
        rate = self.plan.controller.rate_hz
        res = link.set_message_interval(MSG_LOCAL_POSITION_NED, rate)
        if not res.accepted:
            self._event("warning", f"SET_MESSAGE_INTERVAL LOCAL_POSITION_NED {rate:g} Hz: {res.reason}")

    def _supervise(self, loop: LoopState) -> None:
        """Step the loop until done. A link with a reader thread steps the loop on that thread (recv ->
        decode -> step -> send, no hand-off); this thread then only supervises: silence (re-send, stale
        telemetry), progress, and the abort's synchronous command. A link without one (in-process) is
        stepped from here."""
        link = self.link
        period_wall_s = 1.0 / loop.rate_hz / self.speed
        set_handler: Callable[[PositionHandler | None], None] | None = getattr(
            link, "set_position_handler", None
        )
        if set_handler is not None:
            set_handler(self._on_position)
        last_progress = 0.0
        try:
            while True:
                seen = loop.last_seq
                tel = link.wait_position(seen, 1.5 * period_wall_s)
                with self._step_lock:
                    if loop.done:
                        break
                    if tel.position_seq > loop.last_seq:
                        self._step(loop, tel, True)  # not stepped by the reader thread (or there is none)
                    elif loop.last_seq == seen:
                        self._step(loop, tel, False)  # no new position within 1.5 periods
                    if loop.done:
                        break
                if self.progress is not None:
                    now = time.monotonic()
                    if now - last_progress > 0.2:
                        last_progress = now
                        self._report_progress(loop)
        finally:
            if set_handler is not None:
                set_handler(None)

    def _send_final(self, loop: LoopState) -> None:
        """The abort's Hold (or Land), sent synchronously; warn when the vehicle does not show its mode."""
        assert loop.final is not None
        cmd, armed = loop.final
        r = self.link.command(*self._command_args(cmd, armed))
        self._event(
            "info" if r.accepted else "error",
            f"{cmd.value}: {'accepted' if r.accepted else r.reason}",
            loop.t_s,
        )
        if r.accepted and not self._watch.await_mode(CMD_MODE[cmd], loop.rate_hz):
            self._event("warning", f"{cmd.value} accepted but the vehicle does not show {CMD_MODE[cmd]}")
