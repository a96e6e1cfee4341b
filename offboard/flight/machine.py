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
from collections.abc import Callable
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


@dataclass(frozen=True)
class Act:
    """What one step did besides moving the state: at most one command, a controller reset or an envelope
    restart, and whether (and why) the phase changed. ``decide`` turns it into the Decision."""

    command: Cmd | None = None
    reset: bool = False
    restart: bool = False
    changed: bool = False
    reason: str = ""

    def __or__(self, other: Act) -> Act:
        """Both acts of one step: the later command and reason win, the flags add up."""
        return Act(
            other.command if other.command is not None else self.command,
            self.reset or other.reset,
            self.restart or other.restart,
            self.changed or other.changed,
            other.reason if other.changed else self.reason,
        )


NOTHING = Act()
NO_RESUME = "link lost; telemetry returned (resume_on_link = false)"
LINK_PHASES = frozenset({Phase.LINK_LOST, Phase.RESUME})
Step = Callable[[Observation], Act]
Guard = Callable[[Observation], "Act | None"]  # None: not this guard's case, the step goes on


class FlightMachine:
    """Pure: ``decide(obs)`` moves the state and returns what to do now. A step runs the guards (interrupts,
    reboot, telemetry, ownership, command answers) in order, then the current phase's method (``_steps``,
    keyed by phase); each returns the step's Act."""

    def __init__(self, cfg: MachineConfig) -> None:
        self.cfg = cfg
        self.state = MachineState()
        self._first_guards: tuple[Guard, ...] = (
            self._interrupted_twice,
            self._rebooted,
            self._interrupted,
            self._telemetry_lost,
        )
        self._guards: tuple[Guard, ...] = (
            self._stale_streaming,
            self._left_offboard,
            self._disarmed_in_flight,
            self._command_answer,
        )
        self._steps: dict[Phase, Step] = {
            Phase.CONNECT: self._connect,
            Phase.WAIT_POSITION: self._wait_position,
            Phase.PRESTREAM: self._prestream,
            Phase.OFFBOARD: self._offboard,
            Phase.ARM: self._arm,
            Phase.TAKEOFF: self._takeoff,
            Phase.TRACK: self._track,
            Phase.LAND: self._land_phase,
            Phase.WAIT_DISARM: self._wait_disarm,
            Phase.LINK_LOST: self._link_lost_phase,
            Phase.RESUME: self._resume,
        }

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

    # --- the step --------------------------------------------------------------------------------------

    def decide(self, obs: Observation) -> Decision:
        act = NOTHING if self.done else self._step(obs)
        st = self.state
        ph = st.phase
        reference, control = self._reference(obs)
        return Decision(
            phase=ph,
            stream=ph in STREAMING,
            control=control,
            command=act.command,
            reset_controller=act.reset,
            restart_envelope=act.restart,
            reference=reference,
            changed=act.changed,
            reason=act.reason,
        )

    def _reference(self, obs: Observation) -> tuple[str, bool]:
        """(the reference to fly, run the controller) in the phase now."""
        ph = self.state.phase
        control = ph in (Phase.TAKEOFF, Phase.TRACK)
        reference = {Phase.TAKEOFF: "takeoff", Phase.TRACK: "track"}.get(ph, "none")
        if ph is Phase.TAKEOFF and obs.t_s is not None:
            climb_s = obs.t_s - self.state.takeoff_t_s
            if climb_s < 0.0:  # the ground hold: no controller, the hold setpoint
                return "ground", False
            if climb_s >= self.cfg.takeoff_s:
                reference = "settle"
        return reference, control

    def _step(self, obs: Observation) -> Act:
        for guard in self._first_guards:
            act = guard(obs)
            if act is not None:
                return act
        if self.state.phase not in LINK_PHASES:
            for guard in self._guards:
                act = guard(obs)
                if act is not None:
                    return act
        return self._steps[self.state.phase](obs)

    # --- helpers ---------------------------------------------------------------------------------------

    def _go(self, obs: Observation, phase: Phase, reason: str = "", **kw: Any) -> Act:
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
        return Act(changed=True, reason=reason)

    def _ask(self, cmd: Cmd, **kw: Any) -> Act:
        """Issue ``cmd`` now and wait for its answer (pending)."""
        self.state = replace(self.state, pending=cmd, **kw)
        return Act(command=cmd)

    def _abort(self, obs: Observation, reason: str, hold: bool = False) -> Act:
        act = self._go(obs, Phase.ABORTED, reason, outcome_reason=reason)
        if hold and not self.state.hold_sent:
            self.state = replace(self.state, hold_sent=True)
            return act | Act(command=Cmd.HOLD)
        return act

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

    def _stale(self, obs: Observation) -> bool:
        return obs.t_s is not None and obs.telemetry_age_s > self.cfg.stale_s

    def _granted(self, obs: Observation) -> None:
        self.state = replace(self.state, granted=True, granted_t_s=self._now(obs))

    def _climb_s(self, obs: Observation) -> float:
        """Vehicle seconds since the climb started (< 0 during the ground hold)."""
        return -math.inf if obs.t_s is None else obs.t_s - self.state.takeoff_t_s

    def _start_climb(self, obs: Observation) -> Act:
        """The ground hold is over: reset the controller on the ground, for the climb (once)."""
        if not self.state.climbing and self._climb_s(obs) >= 0.0:
            self.state = replace(self.state, climbing=True)
            return Act(reset=True)
        return NOTHING

    def _land(self, obs: Observation, why: str) -> Act:
        return self._go(obs, Phase.LAND, why, land_reason=why) | self._ask(Cmd.LAND)

    # --- guards (in order; None: the step goes on) ------------------------------------------------------

    def _interrupted_twice(self, obs: Observation) -> Act | None:
        """Second interrupt: stop at once, whatever we were doing; nothing more is sent."""
        if obs.interrupts < 2:
            return None
        # never walk away from a vehicle we hold in OFFBOARD: one Hold (the runner waits, bounded)
        ours = self.state.airborne and obs.mode == "OFFBOARD"
        return self._abort(obs, "interrupted twice: stopped at once", hold=ours)

    def _rebooted(self, obs: Observation) -> Act | None:
        st = self.state
        if not obs.rebooted or st.phase in (Phase.CONNECT, Phase.WAIT_POSITION):
            return None
        return self._abort(
            obs, "vehicle rebooted (its boot time restarted from 0)", hold=st.airborne or obs.armed
        )

    def _interrupted(self, obs: Observation) -> Act | None:
        """First interrupt: airborne -> land; on the ground -> abort; landing already: go on."""
        st = self.state
        if obs.interrupts < 1 or st.interrupted:
            return None
        self.state = replace(st, interrupted=True)
        ph = st.phase
        # In ARM the arm command may already be on its way (or granted and not yet reported): land rather
        # than walk away, so a vehicle that arms after all is brought down and disarms.
        flying = st.airborne or obs.armed or ph is Phase.ARM
        if flying and ph in (Phase.ARM, Phase.TAKEOFF, Phase.TRACK, Phase.LINK_LOST, Phase.RESUME):
            return self._land(obs, "interrupted: landing")
        if ph not in (Phase.LAND, Phase.WAIT_DISARM):
            return self._abort(obs, "interrupted before takeoff")
        return None

    def _telemetry_lost(self, obs: Observation) -> Act | None:
        """Telemetry stale in the air: the link-loss policy (docs/safety.md)."""
        st = self.state
        if self._stale(obs) and st.airborne and st.phase in (Phase.TAKEOFF, Phase.TRACK, Phase.RESUME):
            return self._link_lost(obs)
        return None

    def _stale_streaming(self, obs: Observation) -> Act | None:
        st = self.state
        if st.phase not in STREAMING or not self._stale(obs):
            return None
        return self._abort(
            obs,
            f"telemetry stale: no LOCAL_POSITION_NED for {obs.telemetry_age_s:.2f} s "
            f"(limit {self.cfg.stale_s:g} s); controller stopped",
            hold=st.airborne or obs.armed,
        )

    def _left_offboard(self, obs: Observation) -> Act | None:
        """The vehicle left OFFBOARD while we owned it: stop commanding, never fight it."""
        ph = self.state.phase
        if (
            ph in OWNED
            and (ph is not Phase.ARM or self.state.airborne)
            and obs.mode
            and obs.mode != "OFFBOARD"
        ):
            return self._abort(obs, f"vehicle left OFFBOARD (now {obs.mode}): stopped commanding")
        return None

    def _disarmed_in_flight(self, obs: Observation) -> Act | None:
        if self.state.phase in (Phase.TAKEOFF, Phase.TRACK) and not obs.armed:
            return self._abort(obs, "vehicle disarmed during the flight")
        return None

    def _command_answer(self, obs: Observation) -> Act | None:
        """The pending command's answer: granted (the phase waits for the heartbeat to show it) or refused
        (abort with the vehicle's reason)."""
        st = self.state
        if st.phase is Phase.LAND and st.pending is Cmd.LAND and obs.mode == "AUTO.LAND" and not st.granted:
            # The vehicle already shows AUTO.LAND: the landing is happening whatever became of the ACK
            # (never cancel a landing with Hold because an ACK was lost).
            self._granted(obs)
            return None
        rep = obs.command
        if rep is None or st.pending is None or rep.cmd is not st.pending:
            return None
        if not rep.accepted:
            why = f"{rep.cmd.value} refused: {rep.reason}" if rep.reason else f"{rep.cmd.value} refused"
            return self._abort(obs, why, hold=rep.cmd is Cmd.LAND and (st.airborne or obs.armed))
        self._granted(obs)
        return None

    # --- phases on the ground ---------------------------------------------------------------------------

    def _connect(self, obs: Observation) -> Act:
        cfg = self.cfg
        if obs.heartbeat:
            return self._go(obs, Phase.WAIT_POSITION, "autopilot heartbeat")
        if obs.wall_s - self.state.since_wall_s > cfg.connect_timeout_s:
            return self._abort(obs, f"no PX4 heartbeat on {cfg.url} within {cfg.connect_timeout_s:g} s")
        return NOTHING

    def _wait_position(self, obs: Observation) -> Act:
        cfg = self.cfg
        if obs.position_valid and obs.t_s is not None:
            if obs.armed:
                return self._abort(obs, "vehicle is already armed: refusing to take it over")
            return self._go(obs, Phase.PRESTREAM, "valid local position")
        if obs.wall_s - self.state.since_wall_s > cfg.position_timeout_s:
            return self._abort(obs, f"no valid LOCAL_POSITION_NED within {cfg.position_timeout_s:g} s")
        return NOTHING

    def _prestream(self, obs: Observation) -> Act:
        elapsed = self._elapsed(obs)
        if elapsed < self.cfg.prestream_s:
            return NOTHING
        return self._go(obs, Phase.OFFBOARD, f"streamed setpoints for {elapsed:.2f} s") | self._ask(
            Cmd.OFFBOARD
        )

    def _offboard(self, obs: Observation) -> Act:
        st = self.state
        if st.granted and obs.mode == "OFFBOARD":
            return self._go(obs, Phase.ARM, "in OFFBOARD") | self._ask(Cmd.ARM)
        if st.granted and self._since_grant(obs) > self.cfg.mode_confirm_s:
            return self._abort(
                obs, f"OFFBOARD accepted but the vehicle still reports {obs.mode or 'no mode'}"
            )
        return NOTHING

    def _arm(self, obs: Observation) -> Act:
        st = self.state
        if st.granted and obs.armed:
            self.state = replace(st, airborne=True)
            t_arm = obs.t_s if obs.t_s is not None else math.nan
            act = self._go(obs, Phase.TAKEOFF, "armed", takeoff_t_s=t_arm + self.cfg.ground_hold_s)
            return act | self._start_climb(obs)
        if st.granted and self._since_grant(obs) > self.cfg.mode_confirm_s:
            return self._abort(obs, "arming accepted but the vehicle does not report armed")
        if obs.mode and obs.mode != "OFFBOARD":
            return self._abort(obs, f"vehicle left OFFBOARD before arming (now {obs.mode})")
        return NOTHING

    # --- phases in the air ------------------------------------------------------------------------------

    def _takeoff(self, obs: Observation) -> Act:
        act = self._start_climb(obs)
        if self._climb_s(obs) >= self.cfg.takeoff_s + self.cfg.settle_s:
            # Mid-air: the disturbance estimate and the critic's weights stay; the plan's envelopes start
            # now (their time is the trajectory's).
            act = act | self._go(obs, Phase.TRACK, "takeoff complete", track_t_s=obs.t_s) | Act(restart=True)
        return act

    def _track(self, obs: Observation) -> Act:
        cfg, st = self.cfg, self.state
        if not obs.inside:
            self.state = st = replace(st, breaches=st.breaches + 1)
            if cfg.on_breach == "land":
                return self._land(obs, "envelope breach: landing (policy on_breach = land)")
            if cfg.on_breach == "hold":
                return self._abort(obs, "envelope breach: Hold (policy on_breach = hold)", hold=True)
        if self._elapsed(obs) >= cfg.track_s:
            return self._land(obs, "trajectory complete")
        return NOTHING

    def _land_phase(self, obs: Observation) -> Act:
        st = self.state
        if st.granted:
            return self._go(obs, Phase.WAIT_DISARM, "land accepted", land_reason=st.land_reason)
        return NOTHING

    def _wait_disarm(self, obs: Observation) -> Act:
        cfg, st = self.cfg, self.state
        if not obs.armed:
            if st.interrupted:
                return self._abort(obs, "interrupted: landed and disarmed")
            if st.land_reason.startswith("envelope breach"):
                return self._abort(obs, st.land_reason.replace(": landing", ": landed and disarmed"))
            return self._go(obs, Phase.DONE, "landed and disarmed", outcome_reason="landed and disarmed")
        if (
            obs.mode
            and obs.mode not in ("AUTO.LAND", "AUTO.LOITER", "AUTO.RTL", "OFFBOARD")
            and self._elapsed(obs) > cfg.mode_confirm_s
        ):
            return self._abort(obs, f"vehicle left AUTO.LAND (now {obs.mode}) before disarming")
        if self._elapsed(obs) > cfg.land_timeout_s or obs.wall_s - st.since_wall_s > cfg.land_timeout_s:
            return self._abort(
                obs,
                f"not disarmed within {cfg.land_timeout_s:g} s of the land command",
                hold=obs.armed and obs.mode == "OFFBOARD",  # never walk away from it in OFFBOARD
            )
        return NOTHING

    # --- link loss in the air (docs/safety.md) ----------------------------------------------------------

    def _link_lost(self, obs: Observation) -> Act:
        """Telemetry stopped in the air: no controller, no setpoints, Hold."""
        st = self.state
        first = st.lost_from is None
        lost_from = st.phase if first else st.lost_from
        act = self._go(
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
        return act | self._ask(Cmd.HOLD)

    def _link_abort(self, obs: Observation, why: str) -> Act:
        """The link-loss policy gives up: the configured action, then abort."""
        cmd = LINK_LOSS_CMD[self.cfg.link_loss_action]
        act = self._go(obs, Phase.ABORTED, f"{why}; asked the vehicle to {cmd.value}", outcome_reason="")
        self.state = replace(self.state, outcome_reason=act.reason, hold_sent=True)
        return act | Act(command=cmd)

    @staticmethod
    def _resumable(obs: Observation) -> bool:
        """In Hold (ours), still in OFFBOARD, or in PX4's own offboard-loss fallback (a failsafe: its user
        intention is still OFFBOARD, docs/px4.md §6). Any other mode is a pilot's or another failsafe's."""
        return obs.mode in ("AUTO.LOITER", "OFFBOARD") or (obs.failsafe and obs.mode in ("POSCTL", "ALTCTL"))

    def _link_answer(self, obs: Observation) -> Act | None:
        """The answer to the Hold or OFFBOARD sent while the link was down or coming back."""
        st = self.state
        rep = obs.command
        if rep is None or st.pending is None or rep.cmd is not st.pending:
            return None
        if rep.accepted:
            keep = None if rep.cmd is Cmd.HOLD else st.pending
            self.state = replace(st, granted=True, granted_t_s=self._now(obs), pending=keep)
        elif rep.cmd is Cmd.OFFBOARD:
            why = f": {rep.reason}" if rep.reason else ""
            return self._abort(obs, f"telemetry returned but OFFBOARD was refused{why}", hold=True)
        else:
            self.state = replace(st, pending=None)
        return None

    def _link_lost_phase(self, obs: Observation) -> Act:
        """link_lost: wait for telemetry (Hold again if unanswered), give up after link_loss_timeout_s."""
        act = self._link_answer(obs)
        if act is not None:
            return act
        cfg, st = self.cfg, self.state
        if not self._stale(obs) and obs.position_valid:
            return self._telemetry_back(obs)
        if obs.telemetry_age_s > cfg.link_loss_timeout_s:
            return self._link_abort(
                obs,
                f"no valid position from the vehicle for {obs.telemetry_age_s:.1f} s "
                f"(link_loss_timeout_s = {cfg.link_loss_timeout_s:g})",
            )
        if st.pending is None and st.lost_holds < cfg.hold_tries and obs.mode != "AUTO.LOITER":
            # the last one went unanswered: again (the link retries each)
            return self._ask(Cmd.HOLD, lost_holds=st.lost_holds + 1)
        return NOTHING

    def _telemetry_back(self, obs: Observation) -> Act:
        cfg = self.cfg
        if not obs.armed:
            return self._abort(obs, "vehicle disarmed while the link was lost")
        if not self._resumable(obs):
            return self._abort(obs, f"telemetry returned with the vehicle in {obs.mode}: not taking it back")
        if not cfg.resume_on_link:
            if LINK_LOSS_CMD[cfg.link_loss_action] is Cmd.HOLD and obs.mode == "AUTO.LOITER":
                return self._abort(
                    obs, "link lost; telemetry returned (resume_on_link = false): left in Hold"
                )
            return self._link_abort(obs, "link lost; telemetry returned (resume_on_link = false)")
        if self.state.pending is not None:
            return NOTHING  # the Hold's answer first
        return self._go(obs, Phase.RESUME, "telemetry returned: streaming setpoints to resume in OFFBOARD")

    def _resume(self, obs: Observation) -> Act:
        """resume: stream (the runner sends hover setpoints) for prestream_s, then OFFBOARD, then go on."""
        act = self._link_answer(obs)
        if act is not None:
            return act
        cfg, st = self.cfg, self.state
        if not obs.armed:
            return self._abort(obs, "vehicle disarmed while resuming")
        if not self._resumable(obs):
            return self._abort(obs, f"vehicle in {obs.mode} while resuming: not taking it back")
        if st.pending is None and not st.granted:
            return self._ask(Cmd.OFFBOARD) if self._elapsed(obs) >= cfg.prestream_s else NOTHING
        if st.granted and obs.mode == "OFFBOARD":
            return self._resumed(obs)
        if st.granted and self._since_grant(obs) > cfg.mode_confirm_s:
            return self._abort(obs, f"OFFBOARD accepted but the vehicle still reports {obs.mode}", hold=True)
        return NOTHING

    def _resumed(self, obs: Observation) -> Act:
        """In OFFBOARD again: back to the interrupted phase, the reference going on where it stopped."""
        st = self.state
        assert st.lost_from is not None and obs.t_s is not None
        pause = obs.t_s - st.lost_t_s  # the reference waited this long: it goes on where it stopped
        back = st.lost_from
        act = self._go(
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
        return act | Act(reset=True)
