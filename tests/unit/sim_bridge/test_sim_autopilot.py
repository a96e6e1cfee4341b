"""The PX4 stand-in's rules, through the headless Simulation (Contract 3)."""

from __future__ import annotations

import math

import pytest

from sim_bridge.autopilot import custom_mode_of
from sim_bridge.params import G_MPS2
from sim_bridge.simulation import SimConfig, Simulation

NAN = math.nan
N3 = (NAN, NAN, NAN)
ACCEPTED, TEMP_REJ, DENIED, UNSUPPORTED = 0, 1, 2, 3
OFFBOARD, HOLD, POSCTL, LAND = 393216, 50593792, 196608, 100925440
ARMING_DENIED = "Arming denied: Resolve system health failures first\t"


def _acc(sim: Simulation, a: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
    sim.set_position_target_local_ned(1, 3135, N3, N3, a, NAN, NAN)


def _pos(sim: Simulation, p: tuple[float, float, float]) -> None:
    sim.set_position_target_local_ned(1, 3576, p, N3, N3, NAN, NAN)


def _cmd(sim: Simulation, command: int, *params: float) -> int:
    p = list(params) + [NAN] * (7 - len(params))
    return sim.command_long(command, p, 245, 190).result


def _fly(sim: Simulation, seconds: float, send=None, every_s: float = 0.02) -> None:  # type: ignore[no-untyped-def]
    for _ in range(round(seconds / every_s)):
        if send is not None:
            send(sim)
        sim.step(every_s)


def _airborne_offboard(alt_m: float = 3.0) -> Simulation:
    sim = Simulation(SimConfig.ideal())
    _pos(sim, (0.0, 0.0, -alt_m))
    assert _cmd(sim, 176, 1, 6, 0) == ACCEPTED
    assert _cmd(sim, 400, 1) == ACCEPTED
    _fly(sim, 8.0, lambda s: _pos(s, (0.0, 0.0, -alt_m)))
    assert sim.landed_state == 2 and abs(sim.truth.p_ned_m[2] + alt_m) < 0.1
    return sim


def test_boot_state_is_hold_on_the_ground() -> None:
    sim = Simulation()
    base, custom, status = sim.heartbeat()
    assert (base, custom, status) == (29, HOLD, 3)
    assert custom == custom_mode_of("AUTO.LOITER") == (3 << 24) | (4 << 16)
    assert sim.landed_state == 1 and not sim.armed and sim.time_s == 0.0
    sim.step(1.0)
    assert sim.time_s == pytest.approx(1.0) and sim.local_position().time_boot_ms == 1000
    assert -0.45 < sim.local_position().z < 0.55  # PX4 SIH reads -0.4..+0.5 m on the ground between boots


def test_step_takes_whole_physics_steps_and_carries_the_fraction() -> None:
    sim = Simulation()
    total = 0
    for _ in range(10):
        total += sim.step(0.0025)
    assert total == 25 and sim.time_s == pytest.approx(0.025)
    assert sim.step(-1.0) == 0 and sim.step(NAN) == 0


def test_offboard_switch_disarmed_is_accepted_but_arming_needs_the_signal() -> None:
    sim = Simulation()
    assert _cmd(sim, 176, 1, 6, 0) == ACCEPTED
    base, custom, status = sim.heartbeat()
    assert custom == OFFBOARD and base == 1 and status == 0  # no stream: UNINIT
    r = sim.command_long(400, [1] + [NAN] * 6, 245, 190)
    # PX4 1.16 SIH (measured): one STATUSTEXT for every refusal; the reason goes out as an EVENT only
    assert r.result == TEMP_REJ and r.texts == [ARMING_DENIED]
    assert sim.autopilot.arming_refusal == "No offboard signal"
    assert not sim.armed
    _acc(sim)
    assert sim.heartbeat() == (17, OFFBOARD, 3)
    assert _cmd(sim, 400, 1) == ACCEPTED and sim.armed
    assert sim.heartbeat() == (145, OFFBOARD, 4)
    assert _cmd(sim, 400, 1) == ACCEPTED  # re-arm while armed: accepted, unchanged
    texts = [t for _, t in sim.drain_statustexts()]
    assert any("Arming denied" in t for t in texts)


def test_armed_switch_to_offboard_needs_the_signal() -> None:
    sim = Simulation()
    assert _cmd(sim, 400, 1) == ACCEPTED  # in Hold
    r = sim.command_long(176, [1, 6, 0, 0, 0, 0, 0], 245, 190)
    assert r.result == TEMP_REJ and "Switching to Offboard is currently not available" in r.texts
    assert sim.heartbeat()[1] == HOLD
    _acc(sim)
    assert _cmd(sim, 176, 129, 6, 0) == ACCEPTED and sim.heartbeat()[1] == OFFBOARD


def test_set_mode_message_semantics() -> None:
    sim = Simulation()
    assert sim.set_mode(1, OFFBOARD).result == ACCEPTED and sim.mode == "OFFBOARD"
    assert sim.set_mode(1, POSCTL).result == ACCEPTED and sim.mode == "POSCTL"
    assert sim.heartbeat()[0] == 81
    assert sim.set_mode(1, (4 << 24) | (4 << 16)).result == TEMP_REJ  # Mission: not emulated
    assert sim.set_mode(1, 99 << 16).result == TEMP_REJ  # unknown main mode


def test_arming_refusals_and_arm_param_rules() -> None:
    sim = Simulation()
    assert _cmd(sim, 176, 1, 4, 6) == ACCEPTED  # Land
    r = sim.command_long(400, [1] + [NAN] * 6)
    assert r.result == TEMP_REJ and r.texts == [ARMING_DENIED]
    assert sim.autopilot.arming_refusal == "Mode not suitable for arming"
    assert _cmd(sim, 176, 1, 4, 3) == ACCEPTED  # Hold
    assert _cmd(sim, 400, 2) == UNSUPPORTED
    assert _cmd(sim, 400, NAN) == UNSUPPORTED
    assert _cmd(sim, 400, 0.5) == ACCEPTED and sim.armed  # lroundf(0.5) = 1
    assert _cmd(sim, 400, 0) == ACCEPTED and not sim.armed  # landed: disarm allowed
    # COMMAND_LONG with param5/param6 = INT32_MAX is denied
    assert sim.command_long(400, [1, NAN, NAN, NAN, 2147483647, 2147483647, NAN]).result == DENIED
    assert _cmd(sim, 31000) == UNSUPPORTED


def test_disarm_in_air_refused_unless_forced() -> None:
    sim = _airborne_offboard()
    r = sim.command_long(400, [0] + [NAN] * 6)
    assert r.result == TEMP_REJ and r.texts == ["Disarming denied: not landed"] and sim.armed
    assert _cmd(sim, 400, 0, 21196) == ACCEPTED and not sim.armed
    _fly(sim, 2.0)
    assert sim.truth.on_ground and sim.truth.p_ned_m[2] == 0.0


def test_offboard_loss_falls_back_after_com_of_loss_t_and_resumes() -> None:
    sim = _airborne_offboard()
    t_last = sim.time_s
    _pos(sim, (0.0, 0.0, -3.0))
    t_switch = None
    while sim.time_s < t_last + 3.0:
        sim.step(0.001)
        if sim.mode != "OFFBOARD":
            t_switch = sim.time_s
            break
    assert t_switch is not None
    assert 1.0 < t_switch - t_last <= 1.0 + 0.011  # COM_OF_LOSS_T, checked at the 125 Hz control rate
    _base, custom, status = sim.heartbeat()
    assert custom == POSCTL and status == 5  # Position, CRITICAL
    assert any("Failsafe" in t for _, t in sim.drain_statustexts())
    _fly(sim, 2.0)
    assert abs(sim.truth.p_ned_m[2] + 3.0) < 0.3  # Position mode holds
    # the stream comes back: OFFBOARD resumes by itself (the user intention never changed)
    _fly(sim, 0.1, lambda s: _pos(s, (0.0, 0.0, -3.0)))
    assert sim.mode == "OFFBOARD" and sim.heartbeat()[2] == 4


def test_offboard_loss_action_land_and_speed_scaling() -> None:
    sim = Simulation(SimConfig.ideal(params={"COM_OBL_RC_ACT": 4}, speed_factor=5.0))
    assert sim.params["COM_OF_LOSS_T"] == pytest.approx(5.0)  # scaled like PX4_SIM_SPEED_FACTOR
    _pos(sim, (0.0, 0.0, -3.0))
    _cmd(sim, 176, 1, 6, 0)
    _cmd(sim, 400, 1)
    _fly(sim, 8.0, lambda s: _pos(s, (0.0, 0.0, -3.0)), every_s=0.5)  # a sparse stream still counts
    assert sim.mode == "OFFBOARD"
    _fly(sim, 5.2)
    assert sim.mode == "AUTO.LAND" and sim.landed_state == 4


def test_auto_disarm_when_never_taken_off() -> None:
    sim = Simulation()
    assert _cmd(sim, 400, 1) == ACCEPTED
    sim.step(10.9)  # COM_SPOOLUP_TIME 1 s + COM_DISARM_PRFLT 10 s
    assert sim.armed
    sim.step(0.2)
    assert not sim.armed and sim.heartbeat()[2] == 3


def test_takeoff_hold_land_and_auto_disarm() -> None:
    sim = Simulation(SimConfig.ideal())
    r = sim.command_long(22, [NAN] * 7)
    assert r.result == ACCEPTED and any("takeoff altitude" in t for t in r.texts)
    assert _cmd(sim, 400, 1) == ACCEPTED
    states = set()
    for _ in range(600):
        sim.step(0.02)
        states.add(sim.landed_state)
        if sim.mode == "AUTO.LOITER":
            break
    assert sim.mode == "AUTO.LOITER" and 3 in states  # TAKEOFF reported during the climb
    _fly(sim, 3.0)
    assert sim.truth.p_ned_m[2] == pytest.approx(-2.5, abs=0.15)  # MIS_TAKEOFF_ALT
    assert _cmd(sim, 21) == ACCEPTED and sim.heartbeat()[1] == LAND
    t_landed = None
    for _ in range(1000):
        sim.step(0.01)
        if t_landed is None and sim.landed_state == 1:
            t_landed = sim.time_s
        if not sim.armed:
            break
    assert t_landed is not None and not sim.armed
    assert 2.0 <= sim.time_s - t_landed <= 2.1  # COM_DISARM_LAND
    assert sim.mode == "AUTO.LOITER" and sim.heartbeat()[2] == 3  # back to the last armable mode


def test_acceleration_setpoint_becomes_tilt_and_thrust_like_px4() -> None:
    sim = _airborne_offboard()
    ap = sim.autopilot
    # horizontal: body z = normalize(-ax, -ay, g), collective = hover / cos(tilt)
    _fly(sim, 1.0, lambda s: _acc(s, (2.0, 0.0, 0.0)))
    tilt = math.acos(1.0 - 2.0 * (ap.q_sp[1] ** 2 + ap.q_sp[2] ** 2))
    assert tilt == pytest.approx(math.atan2(2.0, G_MPS2), abs=1e-6)
    assert ap.thrust_sp == pytest.approx(0.5 / math.cos(tilt), rel=1e-6)
    assert sim.truth.a_ned_mps2[0] > 1.5  # the plant follows (drag takes a little)
    # tilt limit MPC_TILTMAX_AIR = 45 deg
    _fly(sim, 0.2, lambda s: _acc(s, (30.0, 0.0, 0.0)))
    tilt = math.acos(1.0 - 2.0 * (ap.q_sp[1] ** 2 + ap.q_sp[2] ** 2))
    assert tilt == pytest.approx(math.radians(45.0), abs=1e-6)
    # vertical with MPC_ACC_DECOUPLE = 1: no tilt, collective = hover - az * hover / g
    _fly(sim, 0.5, lambda s: _acc(s, (0.0, 0.0, -2.0)))
    assert ap.q_sp[1] == pytest.approx(0.0, abs=1e-9) and ap.q_sp[2] == pytest.approx(0.0, abs=1e-9)
    assert ap.thrust_sp == pytest.approx(0.5 + 2.0 * 0.5 / G_MPS2, rel=1e-9)
    # the minimum thrust
    _fly(sim, 0.05, lambda s: _acc(s, (0.0, 0.0, 50.0)))
    assert ap.thrust_sp == pytest.approx(0.12)


def test_saturated_thrust_keeps_px4s_horizontal_margin() -> None:
    # PositionControl::_velocityControl: vertical thrust is limited to sqrt(thr_max^2 - min(|t_xy|, 0.3)^2)
    # so 0.3 of horizontal thrust survives a saturated climb; then xy gets what is left.
    sim = _airborne_offboard()
    ap = sim.autopilot
    _fly(sim, 0.1, lambda s: _acc(s, (3.0, 0.0, -9.5)))
    tx, ty, tz = ap.thrust_ned
    assert math.hypot(tx, ty, tz) == pytest.approx(1.0, rel=1e-9)  # saturated at MPC_THR_MAX
    assert math.hypot(tx, ty) == pytest.approx(0.3, rel=1e-9)
    assert tz == pytest.approx(-math.sqrt(1.0 - 0.3**2), rel=1e-9)


def test_acceleration_only_takeoff_needs_an_upward_request() -> None:
    sim = Simulation(SimConfig.ideal())
    _acc(sim)
    _cmd(sim, 176, 1, 6, 0)
    assert _cmd(sim, 400, 1) == ACCEPTED
    _fly(sim, 3.0, _acc)  # a = 0 on the ground: stays down, idle
    assert sim.truth.on_ground and sim.landed_state == 1
    _fly(sim, 2.0, lambda s: _acc(s, (0.0, 0.0, -1.0)))
    assert sim.truth.p_ned_m[2] < -0.5 and sim.landed_state == 2


def test_hover_under_acceleration_setpoints_holds_altitude_rate() -> None:
    sim = _airborne_offboard()
    _fly(sim, 3.0, _acc)
    v = sim.truth.v_ned_mps
    assert max(abs(c) for c in v) < 0.2  # a = 0: hover thrust = weight, nothing drifts much


def test_setpoint_frames_and_invalid_input() -> None:
    sim = _airborne_offboard()
    sim.drain_statustexts()
    sim.set_position_target_local_ned(4, 3576, (0, 0, -3), N3, N3, NAN, NAN)  # LOCAL_ENU
    sim.set_position_target_local_ned(1, 4095, N3, N3, N3, NAN, NAN)  # everything ignored
    sim.set_position_target_local_ned(1, 3576 - 7 + 0, (NAN, NAN, NAN), N3, N3, NAN, NAN)  # all NaN
    sim.set_position_target_local_ned(1, 3135 | 512, N3, N3, (1, 0, 0), NAN, NAN)  # FORCE
    texts = [t for _, t in sim.drain_statustexts()]
    assert "SET_POSITION_TARGET_LOCAL_NED coordinate frame 4 unsupported" in texts
    assert texts.count("SET_POSITION_TARGET_LOCAL_NED invalid") == 2
    assert any("force" in t for t in texts)
    assert sim.mode == "OFFBOARD"
    # infinite fields: the message keeps the signal alive but the vehicle stops and holds
    _fly(sim, 2.0, lambda s: s.set_position_target_local_ned(1, 3576, (math.inf, 0, -3), N3, N3, NAN, NAN))
    assert sim.mode == "OFFBOARD" and max(abs(c) for c in sim.truth.v_ned_mps) < 0.3


def test_body_ned_velocity_is_rotated_by_yaw() -> None:
    sim = _airborne_offboard()
    _fly(sim, 4.0, lambda s: s.set_position_target_local_ned(1, 2552, (0, 0, -3), N3, N3, math.pi / 2, NAN))
    # heading east: body-forward 1 m/s is +east
    _fly(sim, 4.0, lambda s: s.set_position_target_local_ned(8, 1479, N3, (1.0, 0.0, 0.0), N3, NAN, 0.0))
    v = sim.truth.v_ned_mps
    assert v[1] == pytest.approx(1.0, abs=0.1) and abs(v[0]) < 0.1


def test_position_velocity_acceleration_priority_and_feed_forward() -> None:
    sim = _airborne_offboard()
    # velocity-only: tracks the velocity
    _fly(sim, 5.0, lambda s: s.set_position_target_local_ned(1, 3527, N3, (1.0, -0.5, 0.0), N3, NAN, NAN))
    v = sim.truth.v_ned_mps
    assert v[0] == pytest.approx(1.0, abs=0.1) and v[1] == pytest.approx(-0.5, abs=0.1)
    # position + velocity + acceleration: position wins, the rest is feed-forward
    p0 = sim.truth.p_ned_m
    target = (p0[0] + 2.0, p0[1], -3.0)
    _fly(sim, 8.0, lambda s: s.set_position_target_local_ned(1, 3072, target, (0, 0, 0), (0, 0, 0), NAN, NAN))
    p = sim.truth.p_ned_m
    assert p[0] == pytest.approx(target[0], abs=0.1) and p[2] == pytest.approx(-3.0, abs=0.1)


def test_rtl_returns_home_and_lands() -> None:
    sim = Simulation(SimConfig.ideal(params={"RTL_RETURN_ALT": 5.0}))
    _pos(sim, (8.0, 0.0, -3.0))
    _cmd(sim, 176, 1, 6, 0)
    _cmd(sim, 400, 1)
    _fly(sim, 10.0, lambda s: _pos(s, (8.0, 0.0, -3.0)))
    assert _cmd(sim, 20) == ACCEPTED and sim.mode == "AUTO.RTL"
    _fly(sim, 40.0)
    p = sim.truth.p_ned_m
    assert not sim.armed and abs(p[0]) < 0.5 and p[2] == 0.0


def test_noise_and_delay_are_configurable_and_seeded() -> None:
    a = Simulation(SimConfig(seed=1))
    b = Simulation(SimConfig(seed=1))
    c = Simulation(SimConfig.ideal())
    a.step(0.5)
    b.step(0.5)
    c.step(0.5)
    assert a.local_position() == b.local_position()
    assert a.local_position().z != 0.0 and c.local_position().z == 0.0
    with pytest.raises(ValueError, match="physics_hz"):
        SimConfig(physics_hz=100.0)


def test_attitude_and_body_rate_setpoints() -> None:
    sim = _airborne_offboard()
    level = (1.0, 0.0, 0.0, 0.0)
    _fly(sim, 2.0, lambda s: s.set_attitude_target(7, level, (0.0, 0.0, 0.0), 0.5))  # MAVSDK set_attitude
    assert sim.mode == "OFFBOARD" and sim.heartbeat()[0] == 145
    assert abs(sim.truth.v_ned_mps[2]) < 0.3  # hover thrust holds altitude
    roll = (math.cos(math.radians(5.0)), math.sin(math.radians(5.0)), 0.0, 0.0)  # 10 deg right
    _fly(sim, 1.5, lambda s: s.set_attitude_target(7, roll, (0.0, 0.0, 0.0), 0.52))
    assert sim.truth.v_ned_mps[1] > 0.5  # accelerates east
    _fly(sim, 3.0, lambda s: s.set_attitude_target(128, level, (0.0, 0.0, 0.5), 0.5))  # body rates
    assert sim.heartbeat()[0] == 129  # body-rate offboard: no STABILIZE flag
    assert sim.truth.w_frd_radps[2] == pytest.approx(0.5, abs=0.05)


def test_acceleration_step_meets_inner_loop_lag() -> None:
    sim = _airborne_offboard()
    _fly(sim, 2.0, _acc)
    trace = []
    for _ in range(60):  # 0.6 s at 10 ms
        _acc(sim, (3.0, 0.0, 0.0))
        sim.step(0.01)
        trace.append(sim.truth.a_ned_mps2[0])
    assert trace[1] < 0.5 * 3.0  # 20 ms after the step: the attitude has not tilted yet
    assert max(trace[30:]) > 0.8 * 3.0  # within a few hundred ms it delivers (minus drag)
    assert all(a < 3.6 for a in trace)  # no large overshoot
