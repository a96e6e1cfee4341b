"""sim_bridge behaves like PX4 v1.16 SIH where benchmarks/fidelity.py measured PX4 (docs/benchmarks.md):
failsafe mode and status, arming refusals and their words, landing speeds and the land detector, the
estimate's error, and SIH's ground-truth link."""

from __future__ import annotations

import math
import socket
import statistics
import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import development as mavlink

from sim_bridge.estimator import PX4_SIH_ESTIMATE_ERROR, EstimateError, EstimateErrorConfig
from sim_bridge.frames import rotate_frd_to_ned
from sim_bridge.server import ServerConfig, SimServer
from sim_bridge.simulation import SimConfig, Simulation

NAN = math.nan
N3 = (NAN, NAN, NAN)
OFFBOARD, POSCTL, LAND = 393216, 196608, 100925440
ARMING_DENIED = "Arming denied: Resolve system health failures first\t"


def _cmd(sim: Simulation, command: int, *params: float) -> Any:
    return sim.command_long(command, list(params) + [NAN] * (7 - len(params)), 245, 190)


def _pos(sim: Simulation, p: tuple[float, float, float]) -> None:
    sim.set_position_target_local_ned(1, 3576, p, N3, N3, NAN, NAN)


def _hover(sim: Simulation, alt_m: float = 2.0, seconds: float = 8.0) -> None:
    _pos(sim, (0.0, 0.0, -alt_m))
    assert _cmd(sim, 176, 1, 6, 0).result == 0 and _cmd(sim, 400, 1).result == 0
    for _ in range(round(seconds / 0.02)):
        _pos(sim, (0.0, 0.0, -alt_m))
        sim.step(0.02)


def test_every_arming_refusal_is_px4s_one_text_and_uninit() -> None:
    # PX4 SIH: OFFBOARD without a stream, Land, Return and Position are all accepted while disarmed;
    # arming is then TEMPORARILY_REJECTED with the same words, and system_status is UNINIT (0)
    for main, sub, why in (
        (6, 0, "No offboard signal"),
        (4, 6, "Mode not suitable for arming"),
        (4, 5, "Mode not suitable for arming"),
        (3, 0, "No manual control input"),
    ):
        sim = Simulation()
        assert _cmd(sim, 176, 1, main, sub).result == 0
        assert sim.heartbeat()[1] == (sub << 24) | (main << 16) and sim.heartbeat()[2] == 0
        r = _cmd(sim, 400, 1)
        assert r.result == 1 and r.texts == [ARMING_DENIED] and not sim.armed
        assert sim.autopilot.arming_refusal == why
    sim = Simulation()  # Hold arms; the words of arming and disarming
    assert _cmd(sim, 400, 1).texts == ["Armed by external command\t"]
    assert _cmd(sim, 400, 0).texts == ["Disarmed by external command\t"]


def test_offboard_loss_over_udp_is_position_critical_with_px4s_text() -> None:
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(0.05)
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    parser = mavlink.MAVLink(None)
    sim = Simulation(SimConfig.ideal())
    _hover(sim)
    server = SimServer(
        sim,
        ServerConfig(
            bind_host="127.0.0.1",
            api_port=0,
            api_remote_port=client.getsockname()[1],
            gcs_port=None,
            speed=4.0,
        ),
    )
    server.start()
    dest = ("127.0.0.1", server.api_port)
    try:
        for _ in range(20):  # keep the offboard signal alive for a moment over the wire
            client.sendto(
                mav.set_position_target_local_ned_encode(
                    0, 1, 1, 1, 3576, 0, 0, -2.0, 0, 0, 0, 0, 0, 0, 0, 0
                ).pack(mav),
                dest,
            )
            time.sleep(0.02)
        time.sleep(0.01)  # let the reader thread hand over the last one
        with server.lock:
            t_last = server.sim.time_s
        seen: dict[str, Any] = {}
        deadline = time.monotonic() + 4.0
        while time.monotonic() < deadline and "hb" not in seen:
            try:
                data, _ = client.recvfrom(65535)
            except TimeoutError:
                continue
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "STATUSTEXT" and m.text.startswith("Failsafe"):
                    with server.lock:
                        seen["text"], seen["t_text"] = m.text, server.sim.time_s
                if m.get_type() == "HEARTBEAT" and m.custom_mode != OFFBOARD:
                    seen["hb"] = m
    finally:
        server.stop()
        client.close()
    assert seen["text"] == "Failsafe activated\t"
    # COM_OF_LOSS_T = 1 s, scaled by the speed factor like PX4_SIM_SPEED_FACTOR (4 s simulated)
    # (read when the client got to it: later, never earlier; the exact timing is tested headless)
    assert 4.0 - 0.2 <= seen["t_text"] - t_last <= 4.0 + 2.0  # t_last was read a little after the last one
    hb = seen["hb"]
    assert (hb.custom_mode, hb.system_status, hb.base_mode) == (POSCTL, 5, 209)  # Position, CRITICAL, armed


def test_landing_crawls_near_the_ground_and_the_detector_takes_its_stages() -> None:
    sim = Simulation(SimConfig.ideal())
    _hover(sim, 2.0)
    sim.drain_statustexts()
    assert _cmd(sim, 21).texts == ["Landing at current position\t"]
    speeds: dict[str, list[float]] = {"high": [], "low": []}
    t_touch = t_landed = None
    t_land = sim.time_s
    while sim.armed and sim.time_s < t_land + 15.0:
        sim.step(0.01)
        agl, vz = -sim.truth.p_ned_m[2], sim.truth.v_ned_mps[2]
        if 1.2 < agl < 1.6:
            speeds["high"].append(vz)
        elif 0.2 < agl < 0.8:
            speeds["low"].append(vz)
        if t_touch is None and sim.truth.on_ground:
            t_touch = sim.time_s
        if t_landed is None and sim.landed_state == 1:
            t_landed = sim.time_s
    # FlightTaskAuto: MPC_LAND_SPEED 0.7 m/s below MPC_LAND_ALT2, MPC_LAND_CRWL 0.3 m/s below MPC_LAND_ALT3
    assert statistics.mean(speeds["high"]) == pytest.approx(0.7, abs=0.08)
    assert statistics.mean(speeds["low"]) == pytest.approx(0.3, abs=0.05)
    assert t_touch is not None and t_landed is not None and not sim.armed
    # ground contact + maybe landed (LNDMC_TRIG_TIME / 3 each) + landed (LNDMC_TRIG_TIME)
    assert 5.0 / 3.0 <= t_landed - t_touch <= 5.0 / 3.0 + 0.3
    assert 5.5 <= t_landed - t_land <= 8.0  # PX4 SIH from 2 m: 6.8-7.5 s
    texts = [t for _, t in sim.drain_statustexts()]
    assert texts == ["Landing at current position\t", "Landing detected\t", "Disarmed by landing\t"]


def test_estimate_error_is_seeded_and_px4_like() -> None:
    cfg = PX4_SIH_ESTIMATE_ERROR
    offsets = [EstimateError(cfg, seed).z_offset_m for seed in range(40)]
    assert all(-0.4 <= z <= 0.5 for z in offsets) and max(offsets) - min(offsets) > 0.5
    assert EstimateError(cfg, 7).z_offset_m == EstimateError(cfg, 7).z_offset_m
    # on the ground (zero-velocity fusion): no velocity error; in the air: PX4's vz bias
    err = EstimateError(cfg, 3)
    for k in range(200):
        err.step(k * 0.008, in_air=False)
    assert err.velocity_mps == (0.0, 0.0, 0.0)
    vz = []
    for k in range(200, 200 + 125 * 200):
        err.step(k * 0.008, in_air=True)
        if k > 200 + 125 * 10:
            vz.append(err.velocity_mps[2])
    assert statistics.mean(vz) == pytest.approx(cfg.air_vz_bias_mps, abs=0.02)
    assert statistics.pstdev(vz) == pytest.approx(cfg.air_velocity_sigma_mps[2], rel=0.25)
    # the height wander: stationary standard deviation sigma, whatever the step
    zs = []
    for k in range(20000):
        err.step(25200 * 0.008 + k * 0.05, in_air=True)
        zs.append(err.position_m[2] - err.z_offset_m)
    assert statistics.pstdev(zs) == pytest.approx(cfg.position_sigma_m[2], rel=0.3)
    assert not EstimateErrorConfig().active and cfg.active
    with pytest.raises(ValueError, match="z_offset_range_m"):
        EstimateErrorConfig(z_offset_range_m=(0.5, -0.4))


def test_default_estimate_is_offset_and_biased_in_hover_ideal_is_not() -> None:
    sim = Simulation(SimConfig(seed=5))
    sim.step(1.0)
    z_ground = sim.local_position().z
    assert -0.45 <= z_ground <= 0.55 and abs(z_ground - sim.truth.p_ned_m[2]) > 0.01
    _hover(sim, 2.0, seconds=10.0)
    vz = []
    for _ in range(150):
        _pos(sim, (0.0, 0.0, z_ground - 2.0))
        sim.step(0.02)
        vz.append(sim.local_position().vz - sim.truth.v_ned_mps[2])
    assert statistics.mean(vz) == pytest.approx(-0.2, abs=0.07)
    ideal = Simulation(SimConfig.ideal())
    ideal.step(1.0)
    assert ideal.local_position().z == 0.0


def test_ground_truth_link_streams_hil_state_quaternion_of_the_plant() -> None:
    assert all(lc.name != "truth" for lc in ServerConfig().links())  # off by default
    truth = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    truth.bind(("127.0.0.1", 0))
    truth.settimeout(0.05)
    sim = Simulation(SimConfig.ideal())
    _hover(sim, 2.0, seconds=6.0)
    for _ in range(50):  # moving: north at ~1 m/s
        sim.set_position_target_local_ned(1, 3527, N3, (1.0, 0.0, 0.0), N3, NAN, NAN)
        sim.step(0.02)
    home = sim.home
    server = SimServer(
        sim,
        ServerConfig(
            bind_host="127.0.0.1",
            api_port=0,
            api_remote_port=9,
            gcs_port=None,
            truth_port=truth.getsockname()[1],
            speed=1.0,
        ),
    )
    parser = mavlink.MAVLink(None)
    got: list[tuple[Any, Any, float]] = []
    types: set[str] = set()
    server.start()
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.0:
            with server.lock:
                server.sim.set_position_target_local_ned(1, 3527, N3, (1.0, 0.0, 0.0), N3, NAN, NAN)
            try:
                data, _ = truth.recvfrom(65535)
            except TimeoutError:
                continue
            for m in parser.parse_buffer(data) or []:
                types.add(m.get_type())
                if m.get_type() == "HIL_STATE_QUATERNION":
                    with server.lock:
                        got.append((m, server.sim.truth, server.sim.time_s))
    finally:
        server.stop()
        truth.close()
    assert types <= {"HIL_STATE_QUATERNION", "HEARTBEAT"}  # no STATUSTEXT on the display link
    assert 40 <= len(got) <= 60  # 25 Hz
    for m, tr, t_s in got[5:]:
        assert 0.0 <= t_s - m.time_usec / 1e6 < 0.2  # compared when read: the plant may be a bit ahead
        assert m.alt / 1000.0 == pytest.approx(home.alt_amsl_m - tr.p_ned_m[2], abs=0.05)
        lag_s = t_s - m.time_usec / 1e6  # the plant moved on by ~1 m/s since
        north_m = tr.p_ned_m[0] - tr.v_ned_mps[0] * lag_s
        assert m.lat / 1e7 == pytest.approx(home.lat_deg + math.degrees(north_m / 6371000.0), abs=5e-7)
        assert (m.vx / 100.0, m.vz / 100.0) == pytest.approx((tr.v_ned_mps[0], tr.v_ned_mps[2]), abs=0.1)
        assert m.vx > 50  # cm/s: it is the moving vehicle
        assert list(m.attitude_quaternion) == pytest.approx(list(tr.q_ned_frd), abs=0.02)
        assert (m.rollspeed, m.pitchspeed, m.yawspeed) == pytest.approx(tr.w_frd_radps, abs=0.1)
        # the attitude rotates FRD into NED: the body's x axis points north while flying north level
        nose = rotate_frd_to_ned(tuple(m.attitude_quaternion), (1.0, 0.0, 0.0))
        assert nose[0] > 0.95
