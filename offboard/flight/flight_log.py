"""The flight log side of a FlightRunner (a base class, composition): events, the per-step topics, the
counters behind the FlightResult (Contract 4, docs/architecture.md; the counters: docs/safety.md). The
messages themselves are built in records.py."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from offboard.control import StepOutput
from offboard.flight import records
from offboard.flight.breach import BreachCounter, outside_channels
from offboard.flight.machine import Phase
from offboard.flight.records import Recorder, vec
from offboard.trajectory import RefSample
from offboard.transport.link import Telemetry

log = logging.getLogger("offboard.flight.runner")

StepHook = Callable[[float, Phase, RefSample, StepOutput], None]
"""(t_s, phase, reference, controller output) after every control step; the output's arrays may be views
the next step overwrites (copy what you keep)."""


class FlightLogging:
    """What the runner writes to its log and counts; ``_rec`` is None without a log."""

    _rec: Recorder | None
    _stats: dict[str, Any]
    _invalid_run: int
    on_step: StepHook | None

    def _event(self, level: str, text: str, t_s: float | None = None) -> None:
        # For people running with -v; the CLI prints the outcome itself, so nothing here goes above INFO.
        log.log(10 if level == "debug" else 20, "%s: %s", level, text)
        if self._rec is not None:
            self._rec.event(time.time_ns(), level, text, t_s=t_s)

    def _write(self, topic: str, msg: dict[str, Any]) -> None:
        if self._rec is not None:
            self._rec.write(topic, time.time_ns(), msg)

    def _record_setpoint(
        self, t_s: float, accel: np.ndarray, pos_vel: tuple[np.ndarray, np.ndarray] | None
    ) -> None:
        if self._rec is not None:  # no message built for no log (campaign runs)
            self._write("/setpoint", records.setpoint_msg(t_s, accel, pos_vel))

    def _record_status(self, loop: Any, tel: Telemetry, t_s: float | None) -> None:
        """``/vehicle/status`` once per new heartbeat."""
        if tel.heartbeat_count == loop.last_hb:
            return
        loop.last_hb = tel.heartbeat_count
        if self._rec is not None:
            self._write("/vehicle/status", records.status_msg(tel, t_s))

    def _note_validity(
        self, valid: bool, t_s: float, p: np.ndarray, v: np.ndarray, accel: np.ndarray
    ) -> None:
        """An event when the controller's input turns non-finite (it then holds its last setpoint, or
        hover) and one when it is finite again; not one per step."""
        st = self._stats
        if not valid:
            st["invalid"] += 1
            self._invalid_run += 1
            if self._invalid_run == 1:
                self._event(
                    "warning",
                    f"non-finite controller input (position {np.asarray(p).tolist()}, velocity "
                    f"{np.asarray(v).tolist()} or the reference): holding setpoint {vec(accel)}",
                    t_s,
                )
        elif self._invalid_run:
            self._event("info", f"controller input finite again after {self._invalid_run} step(s)", t_s)
            self._invalid_run = 0

    def _note_bad_telemetry(self, loop: Any, why: str, tel: Telemetry) -> None:
        """An event when positions turn invalid (and counts), not one per message."""
        self._stats["bad_telemetry"] += 1
        loop.bad_run += 1
        if loop.bad_run == 1:
            self._event(
                "warning",
                f"invalid telemetry ({why}: position {vec(tel.position_ned_m)}, velocity "
                f"{vec(tel.velocity_ned_mps)}): not fed to the controller",
                loop.t_s,
            )

    def _phase_event(self, phase: Phase, reason: str, t_s: float | None) -> None:
        self._write("/flight/phase", {"t_s": t_s if t_s is not None else 0.0, "phase": phase.value})
        level = "error" if phase is Phase.ABORTED else "info"
        self._event(level, f"phase {phase.value}" + (f": {reason}" if reason else ""), t_s)

    def _record_telemetry(self, tel: Telemetry, t_s: float) -> None:
        if self._rec is None:
            return
        msg = records.local_position_msg(tel, t_s)
        p, q = msg["position_ned_m"], vec(tel.q_ned_frd)
        self._write("/vehicle/local_position", msg)
        self._write("/vehicle/attitude", {"t_s": t_s, "q_ned_frd": q})
        self._rec.pose(time.time_ns(), p, q, t_s=t_s)

    def _record_control(self, t_s: float, ref: RefSample, out: StepOutput, phase: Phase) -> None:
        st = self._stats
        valid = bool(out.valid)  # a held output (non-finite input) has no error to count
        if valid and not out.inside:
            st["viol"] += 1
            if phase is Phase.TRACK:
                st["track_viol"] += 1
        if valid and phase is Phase.TRACK:
            st["err"].add(out.e_p_m)
        if valid:  # the breach vocabulary (flight/breach.py)
            breach = st.get("breach")
            if breach is None:
                breach = st["breach"] = BreachCounter()
            if out.inside:
                breach.add(t_s, phase.value, True)
            else:
                e = (*out.e_p_m.tolist(), *out.e_v_mps.tolist())
                breach.add(t_s, phase.value, False, outside_channels(e, out.lower, out.upper))
        if self.on_step is not None:
            self.on_step(t_s, phase, ref, out)
        if self._rec is None:
            return
        for topic, msg in records.control_msgs(t_s, ref, out):
            self._write(topic, msg)
