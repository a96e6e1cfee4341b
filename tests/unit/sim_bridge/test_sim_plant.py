"""sim_bridge plant and disturbances against analytic results."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from sim_bridge.params import AIRFRAMES, G_MPS2, Airframe
from sim_bridge.plant import Plant, yaw_of
from sim_bridge.wind import ConstantWind, Gusts, PaperDisturbance, make_disturbance, parse_disturbance

DT = 0.001
AF = AIRFRAMES["quad_x_2kg"]
NO_DRAG = replace(
    AF,
    drag_linear_n_per_mps=(0.0, 0.0, 0.0),
    drag_quadratic_n_per_mps2=(0.0, 0.0, 0.0),
    rot_damping_nm_per_radps=0.0,
)


def _run(plant: Plant, seconds: float) -> None:
    for _ in range(round(seconds / DT)):
        plant.step(DT)


def test_hover_thrust_equals_weight_and_hover_holds() -> None:
    assert AF.hover_thrust == pytest.approx(0.5, abs=1e-6)
    plant = Plant(AF, (0.0, 0.0, -10.0))
    w_hover = math.sqrt(AF.mass_kg * G_MPS2 / 4.0 / AF.motor_constant_n_s2)
    plant.set_state(rotor_speed_radps=(w_hover,) * 4)
    plant.set_motor_commands(0.5, 0.5, 0.5, 0.5)
    assert sum(plant.rotor_thrusts_n()) == pytest.approx(AF.mass_kg * G_MPS2, rel=1e-6)
    _run(plant, 10.0)
    s = plant.state()
    assert abs(s.p_ned_m[2] + 10.0) < 1e-4
    assert max(abs(v) for v in s.v_ned_mps) < 1e-4
    assert max(abs(w) for w in s.w_frd_radps) < 1e-9


def test_free_fall_is_exact() -> None:
    plant = Plant(NO_DRAG, (0.0, 0.0, -100.0))
    plant.set_state(v_ned_mps=(3.0, -1.0, 0.0))
    _run(plant, 2.0)
    s = plant.state()
    assert s.p_ned_m[2] == pytest.approx(-100.0 + 0.5 * G_MPS2 * 4.0, abs=1e-9)
    assert s.v_ned_mps[2] == pytest.approx(G_MPS2 * 2.0, abs=1e-9)
    assert s.p_ned_m[0] == pytest.approx(6.0, abs=1e-9)
    assert s.p_ned_m[1] == pytest.approx(-2.0, abs=1e-9)


def test_ballistic_energy_conserved_without_drag() -> None:
    plant = Plant(NO_DRAG, (0.0, 0.0, -50.0))
    plant.set_state(v_ned_mps=(4.0, 2.0, -8.0))

    def energy() -> float:
        return plant.kinetic_energy_j() - NO_DRAG.mass_kg * G_MPS2 * plant.pz

    e0 = energy()
    _run(plant, 3.0)
    assert energy() == pytest.approx(e0, rel=1e-9)


def test_drag_terminal_velocity() -> None:
    plant = Plant(AF, (0.0, 0.0, -1e5))
    _run(plant, 30.0)
    c1, c2 = AF.drag_linear_n_per_mps[2], AF.drag_quadratic_n_per_mps2[2]
    mg = AF.mass_kg * G_MPS2
    v_t = (-c1 + math.sqrt(c1 * c1 + 4.0 * c2 * mg)) / (2.0 * c2)  # c1 v + c2 v^2 = m g
    assert plant.vz == pytest.approx(v_t, rel=1e-4)
    assert 10.0 < v_t < 25.0


def test_wind_drag_pushes_along_the_wind() -> None:
    plant = Plant(AF, (0.0, 0.0, -1e4))
    plant.set_wind((5.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    _run(plant, 0.01)
    c1, c2 = AF.drag_linear_n_per_mps[0], AF.drag_quadratic_n_per_mps2[0]
    assert plant.ax == pytest.approx((c1 * 5.0 + c2 * 25.0) / AF.mass_kg, rel=1e-2)


def test_yaw_from_rotor_torque() -> None:
    plant = Plant(NO_DRAG, (0.0, 0.0, -100.0))
    # CCW rotors (1, 2) above hover, CW rotors (3, 4) below: same total thrust, net yaw torque
    u_hi, u_lo = 0.6, 0.4
    plant.set_motor_commands(u_hi, u_hi, u_lo, u_lo)
    t_max = AF.rotor_thrust_max_n
    plant.set_state(
        rotor_speed_radps=tuple(AF.rotor_speed_max_radps * math.sqrt(u) for u in (u_hi, u_hi, u_lo, u_lo))
    )
    tau_z = AF.moment_constant_m * t_max * (2 * u_hi - 2 * u_lo)
    alpha = tau_z / AF.izz_kgm2
    _run(plant, 0.5)
    assert plant.wz == pytest.approx(alpha * 0.5, rel=1e-6)
    assert yaw_of((plant.qw, plant.qx, plant.qy, plant.qz)) == pytest.approx(0.5 * alpha * 0.25, rel=1e-4)
    assert abs(plant.wx) < 1e-9 and abs(plant.wy) < 1e-9
    assert plant.vz == pytest.approx(0.0, abs=1e-6)  # total thrust still balances the weight


def test_roll_and_pitch_signs() -> None:
    plant = Plant(NO_DRAG, (0.0, 0.0, -100.0))
    plant.set_state(rotor_speed_radps=(AF.rotor_speed_max_radps * math.sqrt(0.5),) * 4)
    plant.set_motor_commands(0.4, 0.6, 0.6, 0.4)  # left rotors (2, 3) stronger: roll right (+)
    _run(plant, 0.1)
    assert plant.wx > 0.1 and abs(plant.wy) < 1e-6
    plant = Plant(NO_DRAG, (0.0, 0.0, -100.0))
    plant.set_state(rotor_speed_radps=(AF.rotor_speed_max_radps * math.sqrt(0.5),) * 4)
    plant.set_motor_commands(0.6, 0.4, 0.6, 0.4)  # front rotors (1, 3) stronger: nose up (+ pitch)
    _run(plant, 0.1)
    assert plant.wy > 0.1 and abs(plant.wx) < 1e-6


def test_torque_free_tumble_conserves_energy_and_momentum() -> None:
    af = replace(NO_DRAG, ixx_kgm2=0.02, iyy_kgm2=0.03, izz_kgm2=0.05)
    plant = Plant(af, (0.0, 0.0, -1e5))
    plant.set_state(w_frd_radps=(2.0, 0.3, 1.0))
    e0 = plant.kinetic_energy_j() - 0.5 * af.mass_kg * plant.vz**2
    h0 = plant.angular_momentum_ned()
    _run(plant, 10.0)
    e1 = plant.kinetic_energy_j() - 0.5 * af.mass_kg * plant.vz**2
    h1 = plant.angular_momentum_ned()
    assert e1 == pytest.approx(e0, rel=1e-4)  # explicit Euler would drift 0.5 % here
    # the world-frame angular momentum: first-order accurate, 4e-4 relative after 20 rad of tumbling
    assert max(abs(a - b) for a, b in zip(h0, h1, strict=True)) < 1e-3 * math.sqrt(sum(c * c for c in h0))


def test_motor_lag_first_order() -> None:
    plant = Plant(AF, (0.0, 0.0, -100.0))
    plant.set_motor_commands(1.0, 1.0, 1.0, 1.0)
    _run(plant, 0.02)
    assert plant.rotor[0] / AF.rotor_speed_max_radps == pytest.approx(
        1.0 - math.exp(-0.02 / AF.motor_tau_up_s), rel=1e-9
    )
    plant.set_motor_commands(0.0, 0.0, 0.0, 0.0)
    w0 = plant.rotor[0]
    _run(plant, 0.02)
    assert plant.rotor[0] / w0 == pytest.approx(math.exp(-0.02 / AF.motor_tau_down_s), rel=1e-9)


def test_ground_contact_rests_and_never_sinks() -> None:
    plant = Plant(AF, (1.0, 2.0, -1.0), yaw_rad=0.7)
    plant.set_state(q_ned_frd=(math.cos(0.2), math.sin(0.2), 0.0, 0.0))  # tilted drop
    lowest = 0.0
    for _ in range(3000):
        plant.step(DT)
        lowest = max(lowest, plant.pz)
    assert lowest == 0.0
    s = plant.state()
    assert s.on_ground and s.p_ned_m[2] == 0.0 and s.v_ned_mps == (0.0, 0.0, 0.0)
    assert abs(s.q_ned_frd[1]) < 1e-12 and abs(s.q_ned_frd[2]) < 1e-12  # levelled
    # idle rotors below the weight: it stays put
    plant.set_motor_commands(0.3, 0.3, 0.3, 0.3)
    _run(plant, 2.0)
    assert plant.pz == 0.0 and plant.on_ground
    # above the weight: it lifts off
    plant.set_motor_commands(0.7, 0.7, 0.7, 0.7)
    _run(plant, 1.0)
    assert plant.pz < -0.5 and not plant.on_ground


def test_airframe_validation() -> None:
    with pytest.raises(ValueError, match="mass_kg"):
        Airframe(mass_kg=0.0)


def test_disturbances() -> None:
    assert parse_disturbance("none") == ()
    assert parse_disturbance("wind+gusts,paper") == ("wind", "gusts", "paper")
    with pytest.raises(ValueError, match="unknown disturbance 'storm'"):
        parse_disturbance("storm")
    wind, acc = ConstantWind((1.0, 2.0, 0.0)).sample(3.0)
    assert wind == (1.0, 2.0, 0.0) and acc == (0.0, 0.0, 0.0)
    # the paper's d_v(t) (docs/method.md §1.8, Example 2)
    t = 1.3
    _, d = PaperDisturbance().sample(t)
    assert d[0] == pytest.approx(math.sin(4 * t) + math.cos(2 * t) - math.sin(t))
    assert d[1] == pytest.approx(math.cos(4 * t) + math.sin(2 * t) - math.cos(t))
    assert d[2] == pytest.approx(math.sin(3 * t) * math.cos(2 * t) - math.cos(t))
    # gusts: seeded, reproducible, with the configured standard deviation
    a, b, c = Gusts(seed=3), Gusts(seed=3), Gusts(seed=4)
    xs = [a.sample(k * 0.01)[0][0] for k in range(60000)]
    assert xs[:50] == [b.sample(k * 0.01)[0][0] for k in range(50)]
    assert xs[:50] != [c.sample(k * 0.01)[0][0] for k in range(50)]
    mean = sum(xs) / len(xs)
    std = math.sqrt(sum((x - mean) ** 2 for x in xs) / len(xs))
    assert 0.7 < std < 1.3
    # combination sums the parts
    combo = make_disturbance(("wind", "paper"), wind_ned_mps=(2.0, 0.0, 0.0))
    w, d2 = combo.sample(t)
    assert w == (2.0, 0.0, 0.0) and d2 == pytest.approx(d)
