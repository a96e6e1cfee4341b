"""The wind schedule for PX4 SIH (offboard/wind.py): the spec's text, the schedule's values in the FROM
convention, the campaign's conditions, and the wind felt, estimated from sim_bridge's real plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.campaign.sampling import wind_ned_mps
from offboard.wind import FeltWind, WindSpec, parse_wind_spec, rounded, spec_of_conditions, wind_message
from sim_bridge.params import AIRFRAMES
from sim_bridge.plant import Plant
from sim_bridge.wind import ConstantWind, PaperDisturbance


def test_parse_the_parts_and_refuse_bad_ones() -> None:
    assert parse_wind_spec("none") == WindSpec()
    assert not parse_wind_spec("none").active
    s = parse_wind_spec("wind=3,-1.5+gusts=0.5+paper=0.2", seed=7)
    assert s == WindSpec((3.0, -1.5), 0.5, 0.2, 7) and s.active
    assert parse_wind_spec("wind=3").wind_from_ne_mps == (3.0, 0.0)
    assert parse_wind_spec("gusts").gust_sigma_mps == 1.0
    assert parse_wind_spec("paper").paper_scale == 1.0
    for bad, what in [
        ("wind", "expected wind=N,E"),
        ("wind=3,1,0", "expected wind=N,E"),
        ("wind=40,0", "within"),
        ("wind=a,1", "not a finite number"),
        ("gusts=-1", "gust sigma"),
        ("storm", "unknown disturbance part 'storm'"),
    ]:
        with pytest.raises(ValueError, match=what):
            parse_wind_spec(bad)


def test_steady_wind_is_given_as_it_blows_from() -> None:
    sched = parse_wind_spec("wind=3,1.5").schedule(1.0, 1.0)
    for t in (0.0, 1.0, 30.0):
        assert sched.wind_from(t) == pytest.approx((3.0, 1.5))
    air, acc = sched.sample(5.0)
    assert air == pytest.approx((-3.0, -1.5, 0.0)) and acc == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(("mass_kg", "kdv"), [(1.0, 1.0), (1.2, 0.8)])
def test_paper_dv_becomes_the_wind_of_the_same_drag_force(mass_kg: float, kdv: float) -> None:
    sched = parse_wind_spec("paper=0.5").schedule(mass_kg, kdv)
    dv = PaperDisturbance(scale=0.5)
    for t in np.linspace(0.0, 20.0, 41):
        _, a = dv.sample(float(t))
        n, e = sched.wind_from(float(t))
        # drag -KDV * (v + wind_from) at v = 0 is the force m d_v: wind_from = -m d_v / KDV (horizontal)
        assert -kdv * n == pytest.approx(mass_kg * a[0], abs=1e-12)
        assert -kdv * e == pytest.approx(mass_kg * a[1], abs=1e-12)


def test_gusts_are_seeded_horizontal_and_of_their_sigma() -> None:
    def series(seed: int) -> np.ndarray:
        sched = parse_wind_spec("wind=2,0+gusts=0.8", seed=seed).schedule(1.0, 1.0)
        return np.array([sched.wind_from(0.05 * i) for i in range(20000)])

    a, b, c = series(1), series(1), series(2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.mean(a[:, 0]) == pytest.approx(2.0, abs=0.25)
    assert np.std(a[:, 0]) == pytest.approx(0.8, rel=0.25)
    assert np.std(a[:, 1]) == pytest.approx(0.8, rel=0.25)


def test_campaign_conditions_keep_the_air_direction_of_sim_bridge() -> None:
    c = {
        "disturbance.wind_speed_mps": 3.0,
        "wind_dir_rad": 0.5,
        "disturbance.gust_sigma_mps": 0.4,
        "disturbance.paper_scale": 0.0,
        "sim_seed": 11.0,
    }
    spec = spec_of_conditions(c)
    air = wind_ned_mps(c)  # what sim_bridge flies: the air's velocity over ground
    assert spec.wind_from_ne_mps == pytest.approx((-air[0], -air[1]))
    assert spec.gust_sigma_mps == 0.4 and spec.seed == 11
    calm = spec_of_conditions({"wind_dir_rad": 1.0})
    assert not calm.active


def test_rounded_and_the_message() -> None:
    assert rounded((1.234, -0.004)) == (1.24, 0.0)  # 0.02 m/s steps
    m = wind_message(1.5, (3.0, 0.0), None, None, 4, 3)
    assert m["air_ned_mps"] == [-3.0, 0.0, 0.0]
    assert all(math.isnan(x) for x in m["felt_from_ne_mps"])  # type: ignore[attr-defined]


def _quat_roll(roll_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(roll_rad / 2), math.sin(roll_rad / 2), 0.0, 0.0)


@pytest.mark.parametrize("roll_deg", [0.0, 12.0])
def test_felt_wind_from_the_plants_motion(roll_deg: float) -> None:
    af = AIRFRAMES["sihsim_quadx"]
    plant = Plant(af, (0.0, 0.0, -20.0))
    q = _quat_roll(math.radians(roll_deg))
    plant.set_state(q_ned_frd=q)
    u = af.hover_thrust
    w = math.sqrt(u) * af.rotor_speed_max_radps
    plant.set_state(rotor_speed_radps=(w,) * 4)
    plant.set_motor_commands(u, u, u, u)
    wind = ConstantWind((-2.5, 1.0, 0.0))  # the air over ground: it blows FROM (2.5, -1.0)
    felt = FeltWind(af.mass_kg, af.drag_linear_n_per_mps[0])
    dt = 0.004
    for i in range(round(1.5 / dt)):
        plant.set_wind(*wind.sample(i * dt))
        plant.step(dt)
        if i % 10 == 0:  # 25 Hz, as SIH's display link
            s = plant.state()
            v = tuple(round(x, 2) for x in s.v_ned_mps)  # HIL_STATE_QUATERNION's cm/s
            felt.push(i * dt, v, s.q_ned_frd)
    est = felt.estimate()
    assert est is not None
    assert est.from_ne_mps == pytest.approx((2.5, -1.0), abs=0.1)
    assert abs(plant.state().p_ned_m[2] + 20.0) < 10.0  # it was flying all along


def test_felt_wind_needs_a_full_window_in_the_air() -> None:
    felt = FeltWind(1.0, 1.0)
    felt.push(0.0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    assert felt.estimate() is None
    level = (1.0, 0.0, 0.0, 0.0)
    on_ground, flying = FeltWind(1.0, 1.0), FeltWind(1.0, 1.0)
    for i in range(30):
        on_ground.push(0.04 * i, (0.0, 0.0, 0.0), level, 100.0)  # resting: no estimate
        flying.push(0.04 * i, (0.0, 0.0, 0.0), level, 100.0 if i == 0 else 102.0)
    assert on_ground.estimate() is None
    est = flying.estimate()
    assert est is not None and est.from_ne_mps == pytest.approx((0.0, 0.0), abs=1e-9)


def test_the_same_spec_as_sim_bridge_arguments() -> None:
    from sim_bridge.__main__ import build_parser

    args = build_parser().parse_args(parse_wind_spec("wind=3,-1+gusts=0.4+paper=0.5").sim_bridge_args())
    assert args.disturbance == ("paper", "wind", "gusts")
    assert args.wind == (-3.0, 1.0, 0.0)  # sim_bridge's --wind is the air's velocity: the opposite
    assert args.gust_sigma == 0.4 and args.paper_scale == 0.5
    calm = build_parser().parse_args(parse_wind_spec("none").sim_bridge_args())
    assert calm.disturbance == ()
