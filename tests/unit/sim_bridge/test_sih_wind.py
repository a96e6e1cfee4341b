"""PX4 SIH's wind on sim_bridge's sihsim_quadx: SIH_WIND_N/E blow FROM their direction, act through the
linear drag F = -SIH_KDV (v + wind_from), and the paper's d_v becomes the wind of the same force."""

from __future__ import annotations

import math

import pytest

from sim_bridge.params import AIRFRAMES, G_MPS2
from sim_bridge.plant import Plant
from sim_bridge.simulation import SimConfig, Simulation
from sim_bridge.wind import (
    ConstantWind,
    Disturbance,
    PaperDisturbance,
    SihWind,
    air_of_sih_wind,
    sih_wind_from,
)

AF = AIRFRAMES["sihsim_quadx"]
DT = 0.004  # SIH's step


def _hovering_plant() -> Plant:
    plant = Plant(AF, (0.0, 0.0, -10.0))
    w_hover = math.sqrt(AF.mass_kg * G_MPS2 / 4.0 / AF.motor_constant_n_s2)
    plant.set_state(rotor_speed_radps=(w_hover,) * 4)
    u = AF.hover_thrust
    plant.set_motor_commands(u, u, u, u)
    return plant


def _fly(plant: Plant, dist: Disturbance, seconds: float) -> None:
    for i in range(round(seconds / DT)):
        wind, acc = dist.sample(i * DT)
        plant.set_wind(wind, acc)
        plant.step(DT)


@pytest.mark.parametrize(("wind_n", "wind_e"), [(3.0, 0.0), (0.0, 3.0), (-2.0, 1.5)])
def test_wind_from_pushes_the_vehicle_downwind_at_kdv_times_wind(wind_n: float, wind_e: float) -> None:
    dist = SihWind(ConstantWind(air_of_sih_wind(wind_n, wind_e)), AF.mass_kg, AF.drag_linear_n_per_mps[0])
    plant = _hovering_plant()
    _fly(plant, dist, DT)
    s = plant.state()
    # the first step: F = -KDV * (0 + wind_from), a = F / m (level, at rest)
    k_over_m = AF.drag_linear_n_per_mps[0] / AF.mass_kg
    assert s.v_ned_mps[0] / DT == pytest.approx(-k_over_m * wind_n, rel=0.05, abs=1e-6)
    assert s.v_ned_mps[1] / DT == pytest.approx(-k_over_m * wind_e, rel=0.05, abs=1e-6)
    _fly(plant, dist, 8.0)  # level: the vehicle drifts with the air (time constant m / KDV = 1 s)
    s = plant.state()
    assert s.v_ned_mps[0] == pytest.approx(-wind_n, abs=0.01)
    assert s.v_ned_mps[1] == pytest.approx(-wind_e, abs=0.01)


def test_from_convention_round_trips() -> None:
    assert air_of_sih_wind(3.0, -1.0) == (-3.0, 1.0, 0.0)
    assert sih_wind_from((-3.0, 1.0, 0.5)) == (3.0, -1.0)


def test_paper_dv_as_wind_gives_the_same_horizontal_force_and_nothing_vertical() -> None:
    paper = PaperDisturbance(scale=0.7)
    as_wind = SihWind(PaperDisturbance(scale=0.7), AF.mass_kg, AF.drag_linear_n_per_mps[0])
    a, b = _hovering_plant(), _hovering_plant()
    for i in range(round(3.0 / DT)):
        t = i * DT
        w, acc = paper.sample(t)
        a.set_wind(w, (acc[0], acc[1], 0.0))  # the horizontal part only
        b.set_wind(*as_wind.sample(t))
        a.step(DT)
        b.step(DT)
    sa, sb = a.state(), b.state()
    for i in range(3):
        assert sb.p_ned_m[i] == pytest.approx(sa.p_ned_m[i], abs=1e-9)
    wind, acc = as_wind.sample(2.0)
    assert wind[2] == 0.0 and acc == (0.0, 0.0, 0.0)
    assert as_wind.wind_from(2.0) == sih_wind_from(wind)


def test_the_sihsim_airframe_flies_disturbances_as_sih_does_and_others_do_not() -> None:
    cfg = SimConfig(airframe=AF, disturbance="wind+gusts", wind_ned_mps=(1.0, 2.0, 0.5), seed=3)
    sim = Simulation(cfg)
    assert isinstance(sim.disturbance, SihWind)
    wind, acc = sim.disturbance.sample(1.0)
    assert wind[2] == 0.0 and acc == (0.0, 0.0, 0.0)
    calm = Simulation(SimConfig(airframe=AF))
    assert type(calm.disturbance) is Disturbance
    other = Simulation(SimConfig(airframe=AIRFRAMES["quad_x_2kg"], disturbance="paper"))
    assert isinstance(other.disturbance, PaperDisturbance)


def test_sih_wind_refuses_a_bad_mass() -> None:
    with pytest.raises(ValueError, match="SIH wind"):
        SihWind(Disturbance(), 0.0, 1.0)
