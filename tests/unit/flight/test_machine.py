"""The pure flight state machine: nominal sequence, every failsafe decision, interrupts."""

from __future__ import annotations

from dataclasses import replace

import pytest

from offboard.flight.machine import (
    Cmd,
    CommandReport,
    Decision,
    FlightMachine,
    MachineConfig,
    Observation,
    Phase,
)

CFG = MachineConfig(
    prestream_s=1.0,
    takeoff_s=2.0,
    settle_s=0.5,
    track_s=3.0,
    stale_s=0.5,
    connect_timeout_s=5.0,
    position_timeout_s=5.0,
    mode_confirm_s=3.0,
    land_timeout_s=20.0,
    url="udpin://0.0.0.0:14540",
)
DT = 0.02


class Driver:
    """Feeds the machine a consistent vehicle: time advances DT per step, commands answer next step."""

    def __init__(self, cfg: MachineConfig = CFG) -> None:
        self.m = FlightMachine(cfg)
        self.obs = Observation(wall_s=0.0, t_s=None, heartbeat=True, position_valid=True, mode="AUTO.LOITER")
        self.answer: dict[Cmd, CommandReport] = {}
        self.pending: CommandReport | None = None
        self.commands: list[Cmd] = []
        self.decisions: list[Decision] = []

    def step(self, **changes: object) -> Decision:
        t = 0.0 if self.obs.t_s is None else self.obs.t_s + DT
        if "t_s" in changes:  # a given vehicle time (it stands still while no telemetry arrives)
            t = changes.pop("t_s")  # type: ignore[assignment]
        self.obs = replace(self.obs, wall_s=self.obs.wall_s + DT, t_s=t, command=self.pending, **changes)
        self.pending = None
        d = self.m.decide(self.obs)
        self.decisions.append(d)
        if d.command is not None:
            self.commands.append(d.command)
            rep = self.answer.get(d.command, CommandReport(d.command, True))
            self.pending = rep
            if rep.accepted:  # the vehicle acts on it: the heartbeat shows it at the next step
                if d.command is Cmd.OFFBOARD:
                    self.obs = replace(self.obs, mode="OFFBOARD")
                elif d.command is Cmd.ARM:
                    self.obs = replace(self.obs, armed=True, landed=False)
                elif d.command is Cmd.LAND:
                    self.obs = replace(self.obs, mode="AUTO.LAND")
                elif d.command is Cmd.HOLD:
                    self.obs = replace(self.obs, mode="AUTO.LOITER")
        return d

    def run_until(self, phase: Phase, limit: int = 5000, **changes: object) -> Decision:
        for _ in range(limit):
            d = self.step(**changes)
            if d.phase is phase or self.m.done:
                return d
        raise AssertionError(f"never reached {phase}; at {self.m.phase}")


def test_nominal_flight_runs_every_phase_in_order_and_completes() -> None:
    drv = Driver()
    seen: list[Phase] = []
    for _ in range(2000):
        d = drv.step()
        if not seen or seen[-1] is not d.phase:
            seen.append(d.phase)
        if d.phase is Phase.WAIT_DISARM and len(seen) and drv.obs.armed:
            drv.obs = replace(drv.obs, armed=False, landed=True)  # AUTO.LAND touches down and disarms
        if drv.m.done:
            break
    # CONNECT is left on the first observation (heartbeat already seen).
    assert seen == [
        Phase.WAIT_POSITION,
        Phase.PRESTREAM,
        Phase.OFFBOARD,
        Phase.ARM,
        Phase.TAKEOFF,
        Phase.TRACK,
        Phase.LAND,
        Phase.WAIT_DISARM,
        Phase.DONE,
    ]
    assert drv.commands == [Cmd.OFFBOARD, Cmd.ARM, Cmd.LAND]
    assert drv.m.completed and drv.m.reason == "landed and disarmed"


def test_prestream_lasts_at_least_the_configured_vehicle_time() -> None:
    drv = Driver()
    d = drv.run_until(Phase.PRESTREAM)
    t_start = drv.obs.t_s
    assert d.stream and not d.control
    d = drv.run_until(Phase.OFFBOARD)
    assert d.command is Cmd.OFFBOARD
    assert drv.obs.t_s is not None and t_start is not None
    assert drv.obs.t_s - t_start >= CFG.prestream_s - 1e-9


def test_streaming_and_control_flags_per_phase() -> None:
    drv = Driver()
    flags: dict[Phase, set[tuple[bool, bool]]] = {}
    for _ in range(2000):
        d = drv.step()
        flags.setdefault(d.phase, set()).add((d.stream, d.control))
        if d.phase is Phase.WAIT_DISARM:
            drv.obs = replace(drv.obs, armed=False)
        if drv.m.done:
            break
    assert flags[Phase.PRESTREAM] == {(True, False)}
    assert flags[Phase.OFFBOARD] == {(True, False)}
    assert flags[Phase.TAKEOFF] == {(True, True)}
    assert flags[Phase.TRACK] == {(True, True)}
    assert flags[Phase.LAND] <= {(False, False)}
    assert flags[Phase.WAIT_DISARM] == {(False, False)}


def test_controller_reset_at_takeoff_envelope_restart_at_track_and_takeoff_then_settle_reference() -> None:
    drv = Driver()
    resets = []
    restarts = []
    refs = []
    for _ in range(2000):
        d = drv.step()
        if d.reset_controller:
            resets.append(d.phase)
        if d.restart_envelope:
            restarts.append(d.phase)
        refs.append(d.reference)
        if d.phase is Phase.LAND:
            break
    assert resets == [Phase.TAKEOFF]  # on the ground, armed: a fresh controller
    assert restarts == [Phase.TRACK]  # mid-air: only the envelope time restarts
    assert "takeoff" in refs and "settle" in refs and "track" in refs
    assert refs.index("takeoff") < refs.index("settle") < refs.index("track")


def test_no_heartbeat_aborts_naming_the_url() -> None:
    m = FlightMachine(CFG)
    d = m.decide(Observation(wall_s=0.0))
    assert d.phase is Phase.CONNECT and not d.stream
    d = m.decide(Observation(wall_s=CFG.connect_timeout_s + 0.1))
    assert d.phase is Phase.ABORTED
    assert "udpin://0.0.0.0:14540" in m.reason and "heartbeat" in m.reason


def test_no_position_aborts() -> None:
    m = FlightMachine(CFG)
    m.decide(Observation(wall_s=0.0, heartbeat=True))
    d = m.decide(Observation(wall_s=1.0, heartbeat=True))
    assert d.phase is Phase.WAIT_POSITION
    d = m.decide(Observation(wall_s=1.0 + CFG.position_timeout_s + 0.1, heartbeat=True))
    assert d.phase is Phase.ABORTED and "LOCAL_POSITION_NED" in m.reason


def test_already_armed_vehicle_is_not_taken_over() -> None:
    drv = Driver()
    drv.obs = replace(drv.obs, armed=True)
    d = drv.run_until(Phase.PRESTREAM)
    assert d.phase is Phase.ABORTED and "already armed" in drv.m.reason
    assert drv.commands == []


def test_stale_telemetry_on_the_ground_stops_and_aborts() -> None:
    drv = Driver()
    drv.run_until(Phase.PRESTREAM)
    d = drv.step(telemetry_age_s=0.4)
    assert d.phase is Phase.PRESTREAM  # below the limit: keep going (the runner re-sends the last setpoint)
    d = drv.step(telemetry_age_s=0.6)
    assert d.phase is Phase.ABORTED and not d.stream and not d.control
    assert "stale" in drv.m.reason
    assert d.command is None  # on the ground, disarmed: nothing to hold
    assert not drv.m.completed


@pytest.mark.parametrize("phase", [Phase.TAKEOFF, Phase.TRACK])
def test_stale_telemetry_in_the_air_stops_the_controller_asks_hold_then_the_link_loss_action(
    phase: Phase,
) -> None:
    drv = Driver()
    drv.run_until(phase)
    d = drv.step(telemetry_age_s=0.4)
    assert d.phase is phase
    d = drv.step(telemetry_age_s=0.6)
    assert d.phase is Phase.LINK_LOST and not d.stream and not d.control and d.command is Cmd.HOLD
    age = 0.6
    while not drv.m.done:
        age += DT
        d = drv.step(telemetry_age_s=age, t_s=drv.obs.t_s)  # vehicle time stands still: no telemetry
        assert not d.stream and (d.command is None or drv.m.done)
    assert age == pytest.approx(CFG.link_loss_timeout_s + DT, abs=1.5 * DT)
    assert d.command is Cmd.LAND  # the default link_loss_action
    assert "no valid position from the vehicle for 5.0 s" in drv.m.reason and "land" in drv.m.reason
    assert drv.m.outcome == "aborted"


@pytest.mark.parametrize("phase", [Phase.TAKEOFF, Phase.TRACK])
def test_vehicle_leaving_offboard_stops_commanding_without_fighting(phase: Phase) -> None:
    drv = Driver()
    drv.run_until(phase)
    d = drv.step(mode="POSCTL")
    assert d.phase is Phase.ABORTED
    assert d.command is None and not d.stream  # no Hold, no OFFBOARD again, no setpoints
    assert "left OFFBOARD" in drv.m.reason and "POSCTL" in drv.m.reason
    # and it stays quiet afterwards
    for _ in range(10):
        d = drv.step()
        assert d.command is None and not d.stream


@pytest.mark.parametrize("cmd", [Cmd.OFFBOARD, Cmd.ARM])
def test_refused_command_aborts_with_the_vehicles_reason(cmd: Cmd) -> None:
    drv = Driver()
    drv.answer[cmd] = CommandReport(cmd, False, "Arming denied: Preflight Fail: ekf2 missing data")
    for _ in range(500):
        drv.step()
        if drv.m.done:
            break
    assert drv.m.phase is Phase.ABORTED
    assert drv.m.reason == f"{cmd.value} refused: Arming denied: Preflight Fail: ekf2 missing data"
    assert Cmd.LAND not in drv.commands


def test_refused_land_asks_hold() -> None:
    drv = Driver()
    drv.answer[Cmd.LAND] = CommandReport(Cmd.LAND, False, "no COMMAND_ACK after 4 tries")
    for _ in range(2000):
        drv.step()
        if drv.m.done:
            break
    assert drv.m.phase is Phase.ABORTED and "land refused" in drv.m.reason
    assert drv.commands[-1] is Cmd.HOLD


def test_offboard_accepted_but_never_shown_aborts() -> None:
    drv = Driver()
    drv.run_until(Phase.OFFBOARD)
    drv.obs = replace(drv.obs, mode="AUTO.LOITER")  # undo the simulated mode change
    d = drv.run_until(Phase.ARM, mode="AUTO.LOITER")
    assert d.phase is Phase.ABORTED and "still reports AUTO.LOITER" in drv.m.reason


def test_first_interrupt_in_flight_lands_and_waits_for_disarm_outcome_aborted() -> None:
    drv = Driver()
    drv.run_until(Phase.TRACK)
    d = drv.step(interrupts=1)
    assert d.phase is Phase.LAND and d.command is Cmd.LAND and not d.stream
    d = drv.step(interrupts=1)
    assert d.phase is Phase.WAIT_DISARM
    for _ in range(20):
        d = drv.step(interrupts=1)
        assert d.phase is Phase.WAIT_DISARM and d.command is None
    d = drv.step(interrupts=1, armed=False, landed=True)
    assert d.phase is Phase.ABORTED and drv.m.reason == "interrupted: landed and disarmed"


def test_second_interrupt_stops_at_once() -> None:
    drv = Driver()
    drv.run_until(Phase.TRACK)
    drv.step(interrupts=1)
    d = drv.step(interrupts=2)
    assert d.phase is Phase.ABORTED and d.command is None and not d.stream  # landing already: no Hold
    assert "twice" in drv.m.reason


def test_second_interrupt_while_still_in_offboard_asks_hold() -> None:
    drv = Driver()
    drv.run_until(Phase.TRACK)
    d = drv.step(interrupts=2)
    assert d.phase is Phase.ABORTED and d.command is Cmd.HOLD and not d.stream


def test_interrupt_on_the_ground_aborts_without_commands() -> None:
    drv = Driver()
    drv.run_until(Phase.PRESTREAM)
    d = drv.step(interrupts=1)
    assert d.phase is Phase.ABORTED and d.command is None and "before takeoff" in drv.m.reason


def test_disarm_in_flight_aborts() -> None:
    drv = Driver()
    drv.run_until(Phase.TRACK)
    d = drv.step(armed=False)
    assert d.phase is Phase.ABORTED and "disarmed" in drv.m.reason


@pytest.mark.parametrize(
    ("policy", "expect"), [("continue", Phase.TRACK), ("land", Phase.LAND), ("hold", Phase.ABORTED)]
)
def test_breach_policy(policy: str, expect: Phase) -> None:
    drv = Driver(replace(CFG, on_breach=policy))
    drv.run_until(Phase.TRACK)
    d = drv.step(inside=False)
    assert d.phase is expect
    assert drv.m.breaches == 1
    if policy == "hold":
        assert d.command is Cmd.HOLD
    if policy == "land":
        assert d.command is Cmd.LAND


def test_land_timeout_aborts() -> None:
    drv = Driver()
    d = drv.run_until(Phase.WAIT_DISARM)
    for _ in range(int(CFG.land_timeout_s / DT) + 5):
        d = drv.step()
        if drv.m.done:
            break
    assert d.phase is Phase.ABORTED and "not disarmed" in drv.m.reason


def test_reboot_aborts_asking_hold_first() -> None:
    drv = Driver()
    drv.run_until(Phase.TRACK)
    d = drv.step(rebooted=True)
    assert d.phase is Phase.ABORTED and "rebooted" in drv.m.reason
    assert d.command is Cmd.HOLD


def test_terminal_phase_is_sticky() -> None:
    drv = Driver()
    drv.run_until(Phase.TRACK)
    drv.step(mode="POSCTL")
    for _ in range(5):
        d = drv.step(mode="OFFBOARD", interrupts=1)
        assert d.phase is Phase.ABORTED and d.command is None and not d.changed


def test_vehicle_clock_maps_boot_time_never_goes_back_and_detects_reboots() -> None:
    from offboard.clock import VehicleClock

    c = VehicleClock()
    assert c.update_ms(5000) == 0.0  # epoch = the first stamp
    assert c.update_ms(5020) == pytest.approx(0.02)
    assert c.update_ms(5010) == pytest.approx(0.02)  # jitter between streams: never backwards
    assert not c.rebooted
    assert c.update_us(5_040_000) == pytest.approx(0.04)
    t = c.update_ms(100)  # boot time jumped back by ~5 s: the vehicle rebooted
    assert c.rebooted and t == pytest.approx(0.04)
    assert c.update_ms(120) == pytest.approx(0.06)  # and time goes on from where it was


def test_interrupt_while_the_arm_command_is_in_flight_lands_rather_than_walking_away() -> None:
    drv = Driver()
    d = drv.run_until(Phase.ARM)
    assert d.command is Cmd.ARM
    drv.pending = None  # the ACK has not come back yet
    drv.obs = replace(drv.obs, armed=False, landed=True)  # nor has the heartbeat shown it armed
    d = drv.step(interrupts=1)
    assert d.phase is Phase.LAND and d.command is Cmd.LAND
    # the vehicle never armed: it is down and disarmed, so the flight ends at once
    drv.step(interrupts=1)
    d = drv.step(interrupts=1)
    assert drv.m.phase is Phase.ABORTED and drv.m.reason == "interrupted: landed and disarmed"
    assert Cmd.HOLD not in drv.commands


def test_lost_land_ack_never_cancels_a_landing_the_vehicle_shows() -> None:
    drv = Driver()
    drv.answer[Cmd.LAND] = CommandReport(Cmd.LAND, False, "no COMMAND_ACK after 4 tries")
    drv.run_until(Phase.TRACK)
    for _ in range(2000):
        d = drv.step()
        if d.command is Cmd.LAND:
            break
    drv.obs = replace(drv.obs, mode="AUTO.LAND")  # the command went through; only its ACK was lost
    d = drv.step()
    assert d.phase is Phase.WAIT_DISARM
    assert Cmd.HOLD not in drv.commands
    d = drv.step(armed=False, landed=True)
    assert d.phase is Phase.DONE


def _lose_link(drv: Driver, steps: int) -> float:
    """Track, then ``steps`` passes with no telemetry (vehicle time stands still); returns the age."""
    age = 0.0
    t = drv.obs.t_s
    for _ in range(steps):
        age += DT
        drv.step(telemetry_age_s=age, t_s=t)
    return age


def test_link_back_within_the_timeout_resumes_in_offboard_where_the_reference_stopped() -> None:
    drv = Driver()
    drv.run_until(Phase.TRACK)
    for _ in range(10):
        drv.step()
    track_t0 = drv.m.state.track_t_s
    t_lost = drv.obs.t_s
    assert t_lost is not None
    _lose_link(drv, 100)  # 2 s without telemetry
    assert drv.m.phase is Phase.LINK_LOST and drv.commands[-1] is Cmd.HOLD
    assert drv.obs.mode == "AUTO.LOITER"  # the Driver's vehicle obeyed the Hold
    # telemetry returns 2.5 s of vehicle time later
    d = drv.step(telemetry_age_s=0.0, t_s=t_lost + 2.5)
    assert d.phase is Phase.RESUME and d.stream and not d.control
    d = drv.run_until(Phase.TRACK, telemetry_age_s=0.0)
    assert drv.commands[-1] is Cmd.OFFBOARD
    assert d.phase is Phase.TRACK and d.reset_controller
    assert drv.obs.t_s is not None
    # the reference waited: it goes on from where it stopped, the rest of the plan is flown after
    assert drv.m.state.track_t_s == pytest.approx(track_t0 + drv.obs.t_s - t_lost)
    drv.run_until(Phase.WAIT_DISARM)
    drv.step(armed=False, landed=True)
    assert drv.m.outcome == "completed" and drv.m.state.resumed == 1, drv.m.reason


@pytest.mark.parametrize(("action", "cmd"), [("hold", Cmd.HOLD), ("land", Cmd.LAND), ("return", Cmd.RETURN)])
def test_link_loss_action_when_telemetry_does_not_return(action: str, cmd: Cmd) -> None:
    drv = Driver(replace(CFG, link_loss_action=action, link_loss_timeout_s=2.0))
    drv.run_until(Phase.TRACK)
    _lose_link(drv, 150)
    assert drv.m.phase is Phase.ABORTED and drv.commands[-1] is cmd
    assert "link_loss_timeout_s = 2" in drv.m.reason and f"asked the vehicle to {cmd.value}" in drv.m.reason


def test_without_resume_on_link_the_action_follows_when_telemetry_returns() -> None:
    drv = Driver(replace(CFG, resume_on_link=False))
    drv.run_until(Phase.TRACK)
    t = drv.obs.t_s
    _lose_link(drv, 50)
    assert drv.m.phase is Phase.LINK_LOST
    d = drv.step(telemetry_age_s=0.0, t_s=t + 1.5)
    assert d.phase is Phase.ABORTED and d.command is Cmd.LAND and "resume_on_link = false" in drv.m.reason


def test_a_vehicle_in_another_mode_when_telemetry_returns_is_not_taken_back() -> None:
    drv = Driver()
    drv.run_until(Phase.TRACK)
    t = drv.obs.t_s
    _lose_link(drv, 50)
    d = drv.step(telemetry_age_s=0.0, t_s=t + 1.5, mode="POSCTL")  # a pilot (or PX4's failsafe) has it
    assert d.phase is Phase.ABORTED and d.command is None and "POSCTL" in drv.m.reason


def test_an_unanswered_hold_is_sent_again_a_bounded_number_of_times() -> None:
    drv = Driver()
    drv.answer[Cmd.HOLD] = CommandReport(Cmd.HOLD, False, "no COMMAND_ACK after 4 tries")
    drv.run_until(Phase.TRACK)
    _lose_link(drv, 300)
    assert drv.commands.count(Cmd.HOLD) == CFG.hold_tries
    assert drv.m.phase is Phase.ABORTED and drv.commands[-1] is Cmd.LAND


def test_outcome_completed_with_breach_when_the_envelope_was_not_kept() -> None:
    drv = Driver()
    drv.run_until(Phase.TRACK)
    drv.step(inside=False)
    drv.step(inside=True)
    drv.run_until(Phase.WAIT_DISARM, inside=True)
    drv.step(armed=False, landed=True)
    assert drv.m.completed and drv.m.breaches == 1
    assert drv.m.outcome == "completed_with_breach"


def test_a_late_offboard_ack_still_gets_its_full_wait_for_the_heartbeat() -> None:
    """The ACK came 2.8 s after the command (lost and re-sent), the heartbeat showed OFFBOARD 1 s after
    that: within mode_confirm_s of the ACK, so the flight goes on (it used to count from the phase's start
    and abort at 3 s: "OFFBOARD accepted but the vehicle still reports AUTO.LOITER")."""
    drv = Driver()
    drv.run_until(Phase.OFFBOARD)
    ack, drv.pending = drv.pending, None
    drv.obs = replace(drv.obs, mode="AUTO.LOITER")  # the vehicle has not switched yet
    for _ in range(140):  # 2.8 s without an answer
        assert drv.step().phase is Phase.OFFBOARD
    drv.pending = ack
    for _ in range(50):  # accepted; the heartbeat still shows the old mode for 1 s
        assert drv.step().phase is Phase.OFFBOARD
    assert drv.step(mode="OFFBOARD").phase is Phase.ARM


def test_an_accepted_offboard_never_shown_aborts_mode_confirm_s_after_the_ack() -> None:
    drv = Driver()
    drv.run_until(Phase.OFFBOARD)
    ack, drv.pending = drv.pending, None
    drv.obs = replace(drv.obs, mode="AUTO.LOITER")
    for _ in range(100):
        drv.step()
    drv.pending = ack
    t_ack = drv.obs.t_s
    d = drv.run_until(Phase.ARM)
    assert d.phase is Phase.ABORTED and "still reports AUTO.LOITER" in drv.m.reason
    assert drv.obs.t_s is not None and t_ack is not None
    assert CFG.mode_confirm_s < drv.obs.t_s - t_ack <= CFG.mode_confirm_s + 2 * DT


def test_ground_hold_streams_without_the_controller_then_resets_it_when_the_climb_starts() -> None:
    """[takeoff] ground_hold_s: after arming, the hold (reference "ground", no controller) while PX4 spools
    up and ramps; the controller is reset once, when the climb starts, and the climb's clock starts then."""
    drv = Driver(replace(CFG, ground_hold_s=1.0))
    seen: list[tuple[str, bool, bool, bool]] = []
    t_arm = t_reset = t_track = None
    for _ in range(2000):
        d = drv.step()
        if d.phase is Phase.TAKEOFF:
            assert drv.obs.t_s is not None
            t_arm = drv.obs.t_s if t_arm is None else t_arm
            seen.append((d.reference, d.stream, d.control, d.reset_controller))
            if d.reset_controller:
                t_reset = drv.obs.t_s
        if d.phase is Phase.TRACK and t_track is None:
            t_track = drv.obs.t_s
        if d.phase is Phase.LAND:
            break
    assert t_arm is not None and t_reset is not None and t_track is not None
    refs = [s[0] for s in seen]
    assert refs[0] == "ground" and refs.index("takeoff") < refs.index("settle")
    assert all(s[1] and not s[2] for s in seen if s[0] == "ground")  # streaming, no controller
    assert all(s[2] for s in seen if s[0] != "ground")
    assert [s[0] for s in seen if s[3]] == ["takeoff"]  # one reset, at the climb's start
    assert t_reset - t_arm == pytest.approx(1.0, abs=1.5 * DT)
    assert t_track - t_reset == pytest.approx(CFG.takeoff_s + CFG.settle_s, abs=1.5 * DT)
