"""sim_bridge's sihsim_quadx from motor command to vertical velocity against PX4 SIH's own log: a collective
step gives 20 m/s^2 per unit (SIH_T_MAX 5 N x 4 / 1 kg) through a first-order lag of 0.047-0.048 s with no
dead time (-2..-1 ms) and linear drag 1 /s (docs/benchmarks.md "Real PX4", 2026-12-16 22:00,
benchmarks/px4_z_path.py)."""

from __future__ import annotations

import math

import pytest

from sim_bridge.params import airframe_by_name
from sim_bridge.plant import Plant

DT_S = 0.001
SIH_GAIN_MPS2 = 20.0  # per unit of collective, fitted from PX4 SIH's actuator_motors and true vz: 20.00-20.03
SIH_LAG_S = 0.048  # fitted: 0.047-0.048 (SIH_T_TAU 0.05, Euler steps of 4 ms)
SIH_DRAG_PER_S = 1.0  # SIH_KDV 1 N/(m/s) on 1 kg


def _sih_vz(t_s: float, du: float) -> float:
    """PX4 SIH's fitted response: dv/dt = -K du (1 - exp(-t / tau)) - d v from rest (NED, up is -)."""
    v, t = 0.0, 0.0
    h = 1e-4
    while t < t_s - 1e-12:
        a = -SIH_GAIN_MPS2 * du * (1.0 - math.exp(-(t + 0.5 * h) / SIH_LAG_S)) - SIH_DRAG_PER_S * v
        v += a * h
        t += h
    return v


@pytest.mark.parametrize("du", [0.05, -0.1])  # PX4 SIH's collective steps for -1 and +2 m/s^2 (0.49 -> 0.54)
def test_a_collective_step_moves_vz_like_px4_sih(du: float) -> None:
    af = airframe_by_name("sihsim_quadx")
    plant = Plant(af, p_ned_m=(0.0, 0.0, -20.0))
    u_hover = af.hover_thrust
    w_hover = af.rotor_speed_max_radps * math.sqrt(u_hover)
    plant.set_state(rotor_speed_radps=(w_hover,) * 4)
    plant.set_motor_commands(*(u_hover,) * 4)
    plant.step_n(DT_S, 50)
    assert abs(plant.vz) < 1e-9  # hovering
    plant.set_motor_commands(*(u_hover + du,) * 4)
    t = 0.0
    for t_check in (0.02, 0.05, 0.1, 0.2, 0.5):
        n = round((t_check - t) / DT_S)
        plant.step_n(DT_S, n)
        t += n * DT_S
        want = _sih_vz(t, du)
        # 15 ms more dead time would be 22-93 % off up to 0.1 s, a lag of 0.036 s 14-39 % (the w^2 rotor:
        # down steps start 5 % faster)
        assert plant.vz == pytest.approx(want, rel=0.07), (t, plant.vz, want)
