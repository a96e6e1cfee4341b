"""The flight state machine: PURE (no I/O, no clocks of its own). The runner feeds it one Observation at a
time and carries out the Decision it returns.

Phases, in order: connect -> wait_position -> prestream (>= prestream_s of setpoints, vehicle time) ->
offboard (DO_SET_MODE OFFBOARD, wait for the heartbeat to show it) -> arm -> takeoff -> track -> land
(AUTO.LAND) -> wait_disarm -> done. Any phase can end in aborted. In the air, takeoff and track can pass
through link_lost (-> resume) and back (docs/safety.md).

Outcomes (``outcome``): "completed" (done, the envelope kept while tracking), "completed_with_breach" (done,
the envelope not kept: ``breaches`` > 0) and "aborted" (with ``reason``).

Failsafe decisions:
- telemetry stale (no new valid LOCAL_POSITION_NED for ``stale_s`` of vehicle time): on the ground, stop
  and abort (asking for Hold if armed); in the air (takeoff, track, resume), the link-loss policy: stop the
  controller and the setpoints, ask for Hold (phase link_lost). Telemetry back within
  ``link_loss_timeout_s`` and ``resume_on_link``: stream again, switch back to OFFBOARD (phase resume) and go
  on from where the reference stopped, the controller reset. Otherwise ``link_loss_action`` (hold, land,
  return) and abort; a vehicle that took another mode meanwhile (a pilot, PX4's own failsafe) is not taken
  back.
- the vehicle rebooted in flight: abort, asking for Hold first.
- the vehicle left OFFBOARD while we were commanding it (a pilot or the autopilot took over): stop
  commanding at once, send nothing more (never fight it), abort.
- a refused command: abort with the vehicle's reason. A timed-out command: abort.
- envelope breach while tracking: per policy "continue" (count only), "land", or "hold" (abort via Hold).
- first interrupt (Ctrl-C, SIGTERM): airborne -> land and wait for disarm (outcome aborted "interrupted");
  on the ground -> abort at once. A second interrupt stops at once (no more commands).
- disarmed while airborne phases are active (autopilot failsafe, kill): abort.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum
from typing import Any


class Phase(StrEnum):
    CONNECT = "connect"
    WAIT_POSITION = "wait_position"
    PRESTREAM = "prestream"
    OFFBOARD = "offboard"
    ARM = "arm"
    TAKEOFF = "takeoff"
    TRACK = "track"
    LAND = "land"
    WAIT_DISARM = "wait_disarm"
    DONE = "done"
    ABORTED = "aborted"
    LINK_LOST = "link_lost"  # in the air without telemetry: no control, the vehicle asked to hold
    RESUME = "resume"  # telemetry back: streaming again to switch back to OFFBOARD


TERMINAL = frozenset({Phase.DONE, Phase.ABORTED})
# Phases in which setpoints stream (the proof-of-life PX4 needs, and the control output once armed).
STREAMING = frozenset({Phase.PRESTREAM, Phase.OFFBOARD, Phase.ARM, Phase.TAKEOFF, Phase.TRACK, Phase.RESUME})
# Phases in which the vehicle must be in OFFBOARD because we put it there.
OWNED = frozenset({Phase.ARM, Phase.TAKEOFF, Phase.TRACK})


class Cmd(StrEnum):
    OFFBOARD = "offboard"  # DO_SET_MODE (1, 6, 0)
    ARM = "arm"  # COMPONENT_ARM_DISARM p1=1
    LAND = "land"  # NAV_LAND -> AUTO.LAND
    HOLD = "hold"  # DO_SET_MODE (1, 4, 3) AUTO.LOITER
    RETURN = "return"  # NAV_RETURN_TO_LAUNCH -> AUTO.RTL


# the mode a command puts the vehicle in (what the runner waits for after the abort's command)
CMD_MODE = {Cmd.HOLD: "AUTO.LOITER", Cmd.LAND: "AUTO.LAND", Cmd.RETURN: "AUTO.RTL", Cmd.OFFBOARD: "OFFBOARD"}
LINK_LOSS_CMD = {"hold": Cmd.HOLD, "land": Cmd.LAND, "return": Cmd.RETURN}
OUTCOMES = ("completed", "completed_with_breach", "aborted")


@dataclass(frozen=True)
class CommandReport:
    """The outcome of a command the machine asked for."""

    cmd: Cmd
    accepted: bool
    reason: str = ""  # the vehicle's words (STATUSTEXT) or "no COMMAND_ACK after N tries"


@dataclass(frozen=True)
class MachineConfig:
    prestream_s: float = 1.0
    # on the ground after arming before the climb starts (the take-off's ground hold, docs/takeoff.md): the
    # reference and the controller start when it ends; 0 climbs at once
    ground_hold_s: float = 0.0
    takeoff_s: float = 4.0
    settle_s: float = 1.0
    track_s: float = 10.0
    stale_s: float = 0.5
    connect_timeout_s: float = 10.0
    position_timeout_s: float = 15.0
    mode_confirm_s: float = 3.0  # vehicle seconds for the heartbeat to show a mode/arming we were granted
    land_timeout_s: float = 60.0
    on_breach: str = "continue"
    url: str = ""
    link_loss_timeout_s: float = 5.0  # from the last valid position; then link_loss_action
    resume_on_link: bool = True
    link_loss_action: str = "land"  # "hold" | "land" | "return"
    hold_tries: int = 3  # Hold commands sent at most while the link is lost (each one retried by the link)


@dataclass(frozen=True)
class Observation:
    wall_s: float  # monotonic seconds since the run started (connect/position timeouts)
    t_s: float | None = None  # controller time on the vehicle clock (None before any telemetry)
    heartbeat: bool = False  # a PX4 autopilot heartbeat has been seen
    position_valid: bool = False
    telemetry_age_s: float = 0.0  # vehicle-time seconds since the last new LOCAL_POSITION_NED
    mode: str = ""  # PX4 mode name from the latest heartbeat ("OFFBOARD", "AUTO.LAND", ...)
    armed: bool = False
    landed: bool = True  # landed_state ON_GROUND (or unknown and never flown)
    inside: bool = True  # the controller's last step was inside the envelope
    interrupts: int = 0  # how many interrupts (Ctrl-C/SIGTERM) so far
    command: CommandReport | None = None  # a command finished since the last observation
    rebooted: bool = False
    failsafe: bool = False  # HEARTBEAT system_status CRITICAL: a PX4 failsafe is active (docs/px4.md §6)


@dataclass(frozen=True)
class Decision:
    phase: Phase
    stream: bool  # send setpoints this step
    control: bool  # run the controller (else stream the hold/zero setpoint)
    command: Cmd | None = None  # issue this command now
    reset_controller: bool = False  # reset the controller (its estimator, critic and envelope time) now
    restart_envelope: bool = False  # restart only the envelope time now (the estimator and critic go on)
    reference: str = "none"  # "none" | "ground" | "takeoff" | "settle" | "track"
    changed: bool = False  # the phase changed at this step
    reason: str = ""  # why it changed (for events and the summary)


@dataclass(frozen=True)
class MachineState:
    phase: Phase = Phase.CONNECT
    since_t_s: float = 0.0  # vehicle time when the phase began (nan before telemetry)
    since_wall_s: float = 0.0
    pending: Cmd | None = None
    granted: bool = False  # the pending phase's command was accepted (waiting for the heartbeat)
    granted_t_s: float = math.nan  # vehicle time when that acceptance arrived
    takeoff_t_s: float = math.nan  # vehicle time the climb starts (after the ground hold)
    climbing: bool = False  # the climb has started (the controller was reset for it)
    track_t_s: float = math.nan
    airborne: bool = False  # we armed the vehicle and have been commanding it
    interrupted: bool = False
    breaches: int = 0
    outcome_reason: str = ""
    land_reason: str = ""
    hold_sent: bool = False
    lost_from: Phase | None = None  # the phase the link loss interrupted (takeoff or track)
    lost_t_s: float = math.nan  # vehicle time of the last valid position before the loss
    lost_since_t_s: float = math.nan  # the interrupted phase's since_t_s
    lost_holds: int = 0  # Hold commands sent since the loss
    link_losses: int = 0
    resumed: int = 0


class FlightMachine:
    """Pure: ``decide(obs)`` moves the state and returns what to do now."""

    def __init__(self, cfg: MachineConfig) -> None:
        self.cfg = cfg
        self.state = MachineState()
        self._changed = False
        self._reason = ""
        self._command: Cmd | None = None
        self._reset = False
        self._restart = False

    @property
    def phase(self) -> Phase:
        return self.state.phase

    @property
    def done(self) -> bool:
        return self.state.phase in TERMINAL

    @property
    def completed(self) -> bool:
        return self.state.phase is Phase.DONE

    @property
    def reason(self) -> str:
        return self.state.outcome_reason

    @property
    def breaches(self) -> int:
        return self.state.breaches

    @property
    def outcome(self) -> str:
        """ "completed", "completed_with_breach" (done, with envelope violations while tracking) or
        "aborted" (also while the flight is still going)."""
        if self.state.phase is not Phase.DONE:
            return "aborted"
        return "completed_with_breach" if self.state.breaches else "completed"

    # --- helpers ---------------------------------------------------------------------------------------

    def _go(self, obs: Observation, phase: Phase, reason: str = "", **kw: Any) -> None:
        t = obs.t_s if obs.t_s is not None else math.nan
        self.state = replace(
            self.state,
            phase=phase,
            since_t_s=t,
            since_wall_s=obs.wall_s,
            pending=None,
            granted=False,
            granted_t_s=math.nan,
            **kw,
        )
        self._changed = True
        self._reason = reason

    def _abort(self, obs: Observation, reason: str, hold: bool = False) -> None:
        self._go(obs, Phase.ABORTED, reason, outcome_reason=reason)
        if hold and not self.state.hold_sent:
            self._command = Cmd.HOLD
            self.state = replace(self.state, hold_sent=True)

    def _elapsed(self, obs: Observation) -> float:
        if obs.t_s is None or math.isnan(self.state.since_t_s):
            return 0.0
        return obs.t_s - self.state.since_t_s

    def _now(self, obs: Observation) -> float:
        return math.nan if obs.t_s is None else obs.t_s

    def _since_grant(self, obs: Observation) -> float:
        """Vehicle seconds since the pending command was accepted: the heartbeat's 1 Hz confirmation is
        waited for from the ACK, not from the phase's start, since the ACK may itself come late (lost
        and re-sent, docs/px4.md §4)."""
        if math.isnan(self.state.granted_t_s):  # accepted before any vehicle time: from the phase's start
            return self._elapsed(obs)
        return 0.0 if obs.t_s is None else obs.t_s - self.state.granted_t_s

    def _link_lost(self, obs: Observation) -> None:
        """Telemetry stopped in the air: no controller, no setpoints, Hold (docs/safety.md)."""
        st = self.state
        first = st.lost_from is None
        lost_from = st.phase if first else st.lost_from
        self._go(
            obs,
            Phase.LINK_LOST,
            f"no valid position from the vehicle for {obs.telemetry_age_s:.2f} s "
            f"(limit {self.cfg.stale_s:g} s): Hold, waiting up to {self.cfg.link_loss_timeout_s:g} s "
            "for telemetry",
            lost_from=lost_from,
            lost_t_s=st.lost_t_s if not first else (obs.t_s if obs.t_s is not None else math.nan),
            lost_since_t_s=st.lost_since_t_s if not first else st.since_t_s,
            lost_holds=1,
            link_losses=st.link_losses + 1,
        )
        self._command = Cmd.HOLD
        self.state = replace(self.state, pending=Cmd.HOLD)

    def _link_abort(self, obs: Observation, why: str) -> None:
        """The link-loss policy gives up: the configured action, then abort."""
        cmd = LINK_LOSS_CMD[self.cfg.link_loss_action]
        self._go(obs, Phase.ABORTED, f"{why}; asked the vehicle to {cmd.value}", outcome_reason="")
        self.state = replace(self.state, outcome_reason=self._reason, hold_sent=True)
        self._command = cmd

    @staticmethod
    def _resumable(obs: Observation) -> bool:
        """In Hold (ours), still in OFFBOARD, or in PX4's own offboard-loss fallback (a failsafe: its user
        intention is still OFFBOARD, docs/px4.md §6). Any other mode is a pilot's or another failsafe's."""
        return obs.mode in ("AUTO.LOITER", "OFFBOARD") or (obs.failsafe and obs.mode in ("POSCTL", "ALTCTL"))

    def _step_link(self, obs: Observation, stale: bool) -> None:
        """link_lost and resume: wait for telemetry, then resume or give up (docs/safety.md)."""
        cfg, st = self.cfg, self.state
        rep = obs.command
        if rep is not None and st.pending is not None and rep.cmd is st.pending:
            if rep.accepted:
                keep = None if rep.cmd is Cmd.HOLD else st.pending
                self.state = st = replace(st, granted=True, granted_t_s=self._now(obs), pending=keep)
            elif rep.cmd is Cmd.OFFBOARD:
                why = f": {rep.reason}" if rep.reason else ""
                self._abort(obs, f"telemetry returned but OFFBOARD was refused{why}", hold=True)
                return
            else:
                self.state = st = replace(st, pending=None)
        if st.phase is Phase.LINK_LOST:
            if stale or not obs.position_valid:
                if obs.telemetry_age_s > cfg.link_loss_timeout_s:
                    self._link_abort(
                        obs,
                        f"no valid position from the vehicle for {obs.telemetry_age_s:.1f} s "
                        f"(link_loss_timeout_s = {cfg.link_loss_timeout_s:g})",
                    )
                elif st.pending is None and st.lost_holds < cfg.hold_tries and obs.mode != "AUTO.LOITER":
                    self._command = Cmd.HOLD  # the last one went unanswered: again (the link retries each)
                    self.state = replace(st, pending=Cmd.HOLD, lost_holds=st.lost_holds + 1)
                return
            # Telemetry is back.
            if not obs.armed:
                self._abort(obs, "vehicle disarmed while the link was lost")
                return
            if not self._resumable(obs):
                self._abort(obs, f"telemetry returned with the vehicle in {obs.mode}: not taking it back")
                return
            if not cfg.resume_on_link:
                cmd = LINK_LOSS_CMD[cfg.link_loss_action]
                if cmd is Cmd.HOLD and obs.mode == "AUTO.LOITER":
                    self._abort(obs, "link lost; telemetry returned (resume_on_link = false): left in Hold")
                else:
                    self._link_abort(obs, "link lost; telemetry returned (resume_on_link = false)")
                return
            if st.pending is not None:
                return  # the Hold's answer first
            self._go(obs, Phase.RESUME, "telemetry returned: streaming setpoints to resume in OFFBOARD")
            return
        # RESUME: stream (the runner sends hover setpoints) for prestream_s, then OFFBOARD, then go on.
        if not obs.armed:
            self._abort(obs, "vehicle disarmed while resuming")
            return
        if not self._resumable(obs):
            self._abort(obs, f"vehicle in {obs.mode} while resuming: not taking it back")
            return
        if st.pending is None and not st.granted:
            if self._elapsed(obs) >= cfg.prestream_s:
                self._command = Cmd.OFFBOARD
                self.state = replace(st, pending=Cmd.OFFBOARD)
            return
        if st.granted and obs.mode == "OFFBOARD":
            assert st.lost_from is not None and obs.t_s is not None
            pause = obs.t_s - st.lost_t_s  # the reference waited this long: it goes on where it stopped
            back = st.lost_from
            self._go(
                obs,
                back,
                f"in OFFBOARD again after {pause:.2f} s without control: resuming {back.value}",
                takeoff_t_s=st.takeoff_t_s + pause,
                track_t_s=st.track_t_s + pause,
                lost_from=None,
                lost_t_s=math.nan,
                resumed=st.resumed + 1,
            )
            self.state = replace(self.state, since_t_s=st.lost_since_t_s + pause, lost_since_t_s=math.nan)
            self._reset = True
        elif st.granted and self._since_grant(obs) > cfg.mode_confirm_s:
            self._abort(obs, f"OFFBOARD accepted but the vehicle still reports {obs.mode}", hold=True)

    def _climb_s(self, obs: Observation) -> float:
        """Vehicle seconds since the climb started (< 0 during the ground hold)."""
        return -math.inf if obs.t_s is None else obs.t_s - self.state.takeoff_t_s

    def _start_climb(self, obs: Observation) -> None:
        """The ground hold is over: reset the controller on the ground, for the climb (once)."""
        if not self.state.climbing and self._climb_s(obs) >= 0.0:
            self.state = replace(self.state, climbing=True)
            self._reset = True

    def _land(self, obs: Observation, why: str) -> None:
        self._go(obs, Phase.LAND, why, land_reason=why)
        self._command = Cmd.LAND
        self.state = replace(self.state, pending=Cmd.LAND)

    # --- the step --------------------------------------------------------------------------------------

    def decide(self, obs: Observation) -> Decision:
        self._changed = False
        self._reason = ""
        self._command = None
        self._reset = False
        self._restart = False
        if not self.done:
            self._step(obs)
        st = self.state
        ph = st.phase
        stream = ph in STREAMING
        control = ph in (Phase.TAKEOFF, Phase.TRACK)
        reference = {Phase.TAKEOFF: "takeoff", Phase.TRACK: "track"}.get(ph, "none")
        if ph is Phase.TAKEOFF and obs.t_s is not None:
            climb_s = obs.t_s - st.takeoff_t_s
            if climb_s < 0.0:  # the ground hold: no controller, the hold setpoint
                reference, control = "ground", False
            elif climb_s >= self.cfg.takeoff_s:
                reference = "settle"
        return Decision(
            phase=ph,
            stream=stream,
            control=control,
            command=self._command,
            reset_controller=self._reset,
            restart_envelope=self._restart,
            reference=reference,
            changed=self._changed,
            reason=self._reason,
        )

    def _step(self, obs: Observation) -> None:
        cfg = self.cfg
        st = self.state
        ph = st.phase

        # Second interrupt: stop at once, whatever we were doing; nothing more is sent.
        if obs.interrupts >= 2:
            # never walk away from a vehicle we hold in OFFBOARD: one Hold (the runner waits, bounded)
            ours = st.airborne and obs.mode == "OFFBOARD"
            self._abort(obs, "interrupted twice: stopped at once", hold=ours)
            return
        if obs.rebooted and ph not in (Phase.CONNECT, Phase.WAIT_POSITION):
            self._abort(
                obs, "vehicle rebooted (its boot time restarted from 0)", hold=st.airborne or obs.armed
            )
            return

        # First interrupt.
        if obs.interrupts >= 1 and not st.interrupted:
            self.state = replace(self.state, interrupted=True)
            # In ARM the arm command may already be on its way (or granted and not yet reported): land
            # rather than walk away, so a vehicle that arms after all is brought down and disarms.
            flying = st.airborne or obs.armed or ph is Phase.ARM
            if flying and ph in (Phase.ARM, Phase.TAKEOFF, Phase.TRACK, Phase.LINK_LOST, Phase.RESUME):
                self._land(obs, "interrupted: landing")
                return
            if ph not in (Phase.LAND, Phase.WAIT_DISARM):
                self._abort(obs, "interrupted before takeoff")
                return

        # Telemetry stale while we depend on it: in the air, the link-loss policy.
        stale = obs.t_s is not None and obs.telemetry_age_s > cfg.stale_s
        if stale and st.airborne and ph in (Phase.TAKEOFF, Phase.TRACK, Phase.RESUME):
            self._link_lost(obs)
            return
        if ph is Phase.LINK_LOST or ph is Phase.RESUME:
            self._step_link(obs, stale)
            return
        if ph in STREAMING and stale:
            self._abort(
                obs,
                f"telemetry stale: no LOCAL_POSITION_NED for {obs.telemetry_age_s:.2f} s "
                f"(limit {cfg.stale_s:g} s); controller stopped",
                hold=st.airborne or obs.armed,
            )
            return

        # The vehicle left OFFBOARD while we owned it: stop commanding, never fight it.
        if ph in OWNED and (ph is not Phase.ARM or st.airborne) and obs.mode and obs.mode != "OFFBOARD":
            self._abort(obs, f"vehicle left OFFBOARD (now {obs.mode}): stopped commanding")
            return

        # Disarmed under us while flying.
        if ph in (Phase.TAKEOFF, Phase.TRACK) and not obs.armed:
            self._abort(obs, "vehicle disarmed during the flight")
            return

        rep = obs.command
        if ph is Phase.LAND and st.pending is Cmd.LAND and obs.mode == "AUTO.LAND" and not st.granted:
            # The vehicle already shows AUTO.LAND: the landing is happening whatever became of the ACK
            # (never cancel a landing with Hold because an ACK was lost).
            self.state = st = replace(st, granted=True, granted_t_s=self._now(obs))
            rep = None
        if rep is not None and st.pending is not None and rep.cmd is st.pending:
            if not rep.accepted:
                why = f"{rep.cmd.value} refused: {rep.reason}" if rep.reason else f"{rep.cmd.value} refused"
                if rep.cmd is Cmd.LAND and (st.airborne or obs.armed):
                    self._abort(obs, why, hold=True)
                else:
                    self._abort(obs, why)
                return
            self.state = st = replace(st, granted=True, granted_t_s=self._now(obs))

        if ph is Phase.CONNECT:
            if obs.heartbeat:
                self._go(obs, Phase.WAIT_POSITION, "autopilot heartbeat")
            elif obs.wall_s - st.since_wall_s > cfg.connect_timeout_s:
                self._abort(obs, f"no PX4 heartbeat on {cfg.url} within {cfg.connect_timeout_s:g} s")
            return

        if ph is Phase.WAIT_POSITION:
            if obs.position_valid and obs.t_s is not None:
                if obs.armed:
                    self._abort(obs, "vehicle is already armed: refusing to take it over")
                    return
                self._go(obs, Phase.PRESTREAM, "valid local position")
            elif obs.wall_s - st.since_wall_s > cfg.position_timeout_s:
                self._abort(obs, f"no valid LOCAL_POSITION_NED within {cfg.position_timeout_s:g} s")
            return

        if ph is Phase.PRESTREAM:
            if self._elapsed(obs) >= cfg.prestream_s:
                self._go(obs, Phase.OFFBOARD, f"streamed setpoints for {self._elapsed(obs):.2f} s")
                self._command = Cmd.OFFBOARD
                self.state = replace(self.state, pending=Cmd.OFFBOARD)
            return

        if ph is Phase.OFFBOARD:
            if st.granted and obs.mode == "OFFBOARD":
                self._go(obs, Phase.ARM, "in OFFBOARD")
                self._command = Cmd.ARM
                self.state = replace(self.state, pending=Cmd.ARM)
            elif st.granted and self._since_grant(obs) > cfg.mode_confirm_s:
                self._abort(obs, f"OFFBOARD accepted but the vehicle still reports {obs.mode or 'no mode'}")
            return

        if ph is Phase.ARM:
            if st.granted and obs.armed:
                self.state = replace(self.state, airborne=True)
                t_arm = obs.t_s if obs.t_s is not None else math.nan
                self._go(obs, Phase.TAKEOFF, "armed", takeoff_t_s=t_arm + cfg.ground_hold_s)
                self._start_climb(obs)
            elif st.granted and self._since_grant(obs) > cfg.mode_confirm_s:
                self._abort(obs, "arming accepted but the vehicle does not report armed")
            elif obs.mode and obs.mode != "OFFBOARD":
                self._abort(obs, f"vehicle left OFFBOARD before arming (now {obs.mode})")
            return

        if ph is Phase.TAKEOFF:
            self._start_climb(obs)
            if self._climb_s(obs) >= cfg.takeoff_s + cfg.settle_s:
                self._go(obs, Phase.TRACK, "takeoff complete", track_t_s=obs.t_s)
                # Mid-air: the disturbance estimate and the critic's weights stay; the plan's envelopes
                # start now (their time is the trajectory's).
                self._restart = True
            return

        if ph is Phase.TRACK:
            if not obs.inside:
                self.state = st = replace(st, breaches=st.breaches + 1)
                if cfg.on_breach == "land":
                    self._land(obs, "envelope breach: landing (policy on_breach = land)")
                    return
                if cfg.on_breach == "hold":
                    self._abort(obs, "envelope breach: Hold (policy on_breach = hold)", hold=True)
                    return
            if self._elapsed(obs) >= cfg.track_s:
                self._land(obs, "trajectory complete")
            return

        if ph is Phase.LAND:
            if st.granted:
                self._go(obs, Phase.WAIT_DISARM, "land accepted", land_reason=st.land_reason)
            return

        if ph is Phase.WAIT_DISARM:
            if not obs.armed:
                if st.interrupted:
                    self._abort(obs, "interrupted: landed and disarmed")
                elif st.land_reason.startswith("envelope breach"):
                    self._abort(obs, st.land_reason.replace(": landing", ": landed and disarmed"))
                else:
                    self._go(obs, Phase.DONE, "landed and disarmed", outcome_reason="landed and disarmed")
                return
            if (
                obs.mode
                and obs.mode not in ("AUTO.LAND", "AUTO.LOITER", "AUTO.RTL", "OFFBOARD")
                and self._elapsed(obs) > cfg.mode_confirm_s
            ):
                self._abort(obs, f"vehicle left AUTO.LAND (now {obs.mode}) before disarming")
                return
            if self._elapsed(obs) > cfg.land_timeout_s or obs.wall_s - st.since_wall_s > cfg.land_timeout_s:
                self._abort(
                    obs,
                    f"not disarmed within {cfg.land_timeout_s:g} s of the land command",
                    hold=obs.armed and obs.mode == "OFFBOARD",  # never walk away from it in OFFBOARD
                )
            return
