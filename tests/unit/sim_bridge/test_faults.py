"""The fault model of docs/faults.md: parsing, the seeded link model, and the vehicle faults run by the
headless simulation (no sockets; the loopback matrix is tests/integration/faults/)."""

from __future__ import annotations

import itertools
import math
import os
import random

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import development as mavlink

from sim_bridge.faults import FaultSpecError, LinkFaults, LinkSpec, corrupt_bytes, parse_faults
from sim_bridge.simulation import SimConfig, Simulation

ARM, TAKEOFF = 400, 22


@pytest.mark.parametrize(
    ("token", "message"),
    [
        ("bogus=1", "unknown fault 'bogus=1'"),
        ("loss=1.5", "fault 'loss=1.5': the probability must be in 0..1"),
        ("loss=x", "fault 'loss=x': the probability is not a number: 'x'"),
        ("latency=-5", "fault 'latency=-5': the delay must be >= 0 ms"),
        ("outage=10", "fault 'outage=10': expected START:DURATION"),
        ("outage=10:0", "fault 'outage=10:0': DURATION must be > 0 s"),
        ("freeze=nan:2", "fault 'freeze=nan:2': START must be finite"),
        ("mode=3:ACRO", "fault 'mode=3:ACRO': mode must be one of"),
        ("motor=3:5", "fault 'motor=3:5': INDEX must be a motor number 1-4"),
        ("reboot=2@up", "fault 'reboot=2@up': only link faults take a direction"),
        ("loss", "fault 'loss': expected loss=P"),
    ],
)
def test_a_bad_token_is_named_in_one_line(token: str, message: str) -> None:
    with pytest.raises(FaultSpecError) as err:
        parse_faults(["loss=0.1", token])
    assert str(err.value).startswith(message), str(err.value)
    assert "\n" not in str(err.value)


def test_tokens_compose_and_directions_split() -> None:
    spec = parse_faults(["loss=0.05,latency=40@down", "outage=10:2", "outage=3:1@up", "mode=5:posctl"])
    assert spec.up.loss == spec.down.loss == 0.05
    assert spec.down.latency_s == pytest.approx(0.04) and spec.up.latency_s == 0.0
    assert spec.up.outages == ((3.0, 1.0), (10.0, 2.0)) and spec.down.outages == ((10.0, 2.0),)
    assert spec.modes == ((5.0, "POSCTL"),)
    assert spec.vehicle_events() == [(5.0, "mode", "POSCTL")]
    assert not parse_faults([]) and parse_faults(["reboot=1"]).vehicle_active


def _run(spec: LinkSpec, n: int, seed: int = 3) -> list[list[tuple[float, int]]]:
    lf: LinkFaults[int] = LinkFaults(spec, seed, "api/down")
    return [lf.apply(i, 0.01 * i, 0.01 * i) for i in range(n)]


def test_the_link_model_is_seeded_and_its_rates_hold() -> None:
    spec = LinkSpec(loss=0.1, duplicate=0.05)
    a, b = _run(spec, 20000), _run(spec, 20000)
    assert a == b  # same seed and stream: the same faults
    assert a != _run(spec, 20000, seed=4)
    lost = sum(1 for d in a if not d) / len(a)
    dup = sum(1 for d in a if len(d) == 2) / len(a)
    assert 0.09 < lost < 0.11 and 0.04 < dup < 0.06


def test_latency_and_jitter_delay_in_simulated_time_and_keep_order() -> None:
    out = [d for ds in _run(LinkSpec(latency_s=0.1, jitter_s=0.05), 2000) for d in ds]
    delays = [t - 0.01 * i for t, i in out]
    assert min(delays) >= 0.1 - 1e-12 and max(delays) <= 0.15 + 0.01
    assert [t for t, _ in out] == sorted(t for t, _ in out)  # no reorder asked for: order kept


def test_reorder_swaps_an_item_with_the_next() -> None:
    out = [i for ds in _run(LinkSpec(reorder=0.3), 2000) for _, i in ds]
    assert sorted(out) == list(range(len(out))) or sorted(out) == list(range(1999))  # the last may be held
    swaps = sum(1 for x, y in itertools.pairwise(out) if x > y)
    assert 0.15 * 2000 < swaps < 0.3 * 2000


def test_outage_windows_are_on_the_fault_clock() -> None:
    lf: LinkFaults[int] = LinkFaults(LinkSpec(outages=((10.0, 2.0),)), 0, "x")
    assert lf.apply(1, 50.0, None) == [(50.0, 1)]  # before the first arming: no window
    assert lf.apply(2, 50.0, 9.99) == [(50.0, 2)]
    assert lf.apply(3, 50.0, 10.0) == [] and lf.apply(4, 50.0, 11.99) == []
    assert lf.apply(5, 50.0, 12.0) == [(50.0, 5)]


def test_a_corrupted_frame_fails_its_crc() -> None:
    tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = tx.local_position_ned_encode(1234, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3).pack(tx)
    rng = random.Random(7)
    for _ in range(300):
        bad = corrupt_bytes(frame, rng)
        assert bad != frame and len(bad) == len(frame)
        rx = mavlink.MAVLink(None)
        rx.robust_parsing = True
        msgs = rx.parse_buffer(bad) or []
        # the CRC fails, or a flipped message id names a message nobody knows (no CRC_EXTRA to check)
        kinds = [m.get_type() for m in msgs]
        assert all(k == "BAD_DATA" or k.startswith("UNKNOWN_") for k in kinds), kinds
    rx = mavlink.MAVLink(None)
    assert [m.get_type() for m in rx.parse_buffer(frame) or []] == ["LOCAL_POSITION_NED"]


def _flying(faults: list[str]) -> Simulation:
    sim = Simulation(SimConfig.ideal(faults=parse_faults(faults)))
    assert sim.fault_clock_s is None
    sim.command_long(ARM, (1.0, 0, 0, 0, 0, 0, 0))
    sim.command_long(TAKEOFF, (0, 0, 0, 0, math.nan, math.nan, math.nan))
    assert sim.fault_clock_s == 0.0
    return sim


def _until(sim: Simulation, t_s: float) -> None:
    while (sim.fault_clock_s or 0.0) < t_s - 1e-9:
        sim.step(0.02)


def test_reboot_restarts_the_boot_clock_disarmed_in_the_boot_mode() -> None:
    sim = _flying(["reboot=6"])
    _until(sim, 5.9)
    assert sim.armed and sim.time_boot_ms > 5000 and sim.truth.p_ned_m[2] < -1.5
    _until(sim, 6.2)
    assert not sim.armed and sim.mode == "AUTO.LOITER"
    assert sim.time_boot_ms < 300 and sim.local_position().time_boot_ms < 300
    assert sim.fault_log[0][1] == "reboot"
    _until(sim, 9.0)
    assert sim.truth.on_ground  # unpowered, it fell


def test_a_pilot_mode_change_is_a_user_takeover() -> None:
    sim = _flying(["mode=6:POSCTL"])
    _until(sim, 6.1)
    assert sim.armed and sim.mode == "POSCTL" and sim.autopilot.user_mode == "POSCTL"


def test_a_failed_motor_gives_no_thrust_and_the_vehicle_falls() -> None:
    sim = _flying(["motor=6:2"])
    _until(sim, 6.0)
    assert sim.truth.p_ned_m[2] < -1.5
    _until(sim, 6.5)
    assert (
        sim.truth.rotor_speed_radps[1] < 5.0 and min(sim.truth.rotor_speed_radps[i] for i in (0, 2, 3)) >= 0.0
    )
    _until(sim, 9.0)
    assert sim.truth.on_ground


def test_critical_battery_holds_then_returns() -> None:
    sim = _flying(["battery=6"])
    _until(sim, 6.1)
    assert sim.mode == "AUTO.LOITER" and sim.autopilot.failsafe
    texts = [t for _, t in sim.drain_statustexts()]
    assert "Critical battery level!" in texts
    _until(sim, 11.2)  # COM_FAIL_ACT_T = 5 s in Hold, then the action
    assert sim.mode == "AUTO.RTL"
    assert sim.autopilot.user_mode == "AUTO.TAKEOFF" or sim.autopilot.user_mode == "AUTO.LOITER"


def test_freeze_keeps_the_timestamps_and_holds_the_estimate() -> None:
    sim = _flying(["freeze=6:1"])
    _until(sim, 6.05)
    a = sim.local_position()
    _until(sim, 6.8)
    b = sim.local_position()
    assert b.time_boot_ms > a.time_boot_ms
    assert (a.x, a.y, a.z, a.vx) == (b.x, b.y, b.z, b.vx)
    _until(sim, 7.2)
    c = sim.local_position()
    assert c.time_boot_ms > b.time_boot_ms
