"""sim_bridge's inner loops in PX4's order and with PX4's allocator scale (docs/benchmarks.md, "sim_bridge's
module pipeline and mixer against PX4 SIH's ULog")."""

from __future__ import annotations

import math

import numpy as np

from sim_bridge import kernels as K
from sim_bridge.simulation import SimConfig, Simulation

NAN = math.nan
N3 = (NAN, NAN, NAN)


def _motors_for(roll: float, pitch: float, yaw: float, thrust: float = 0.5) -> np.ndarray:
    c = np.zeros(K.C_SIZE)
    K._mix(c, thrust, roll, pitch, yaw)
    return c[K.C_MOTORS : K.C_MOTORS + 4].copy()


def test_a_unit_roll_or_pitch_torque_moves_each_motor_by_one_over_root_two() -> None:
    # PX4 SIH's actuator_motors against vehicle_torque_setpoint: 0.707 per unit roll / pitch, 1 per yaw
    s = math.sqrt(0.5)
    assert np.allclose(_motors_for(0.1, 0.0, 0.0), 0.5 + 0.1 * s * np.array([-1.0, 1.0, 1.0, -1.0]))
    assert np.allclose(_motors_for(0.0, 0.1, 0.0), 0.5 + 0.1 * s * np.array([1.0, -1.0, 1.0, -1.0]))
    assert np.allclose(_motors_for(0.0, 0.0, 0.05), 0.5 + 0.05 * np.array([1.0, 1.0, -1.0, -1.0]))


def test_a_new_thrust_reaches_the_motors_two_loop_ticks_after_the_position_loop() -> None:
    sim = Simulation(SimConfig.ideal(airframe="sihsim_quadx"))
    hover = (0.0, 0.0, -2.0)
    sim.set_position_target_local_ned(1, 3576, hover, N3, N3, NAN, NAN)
    assert sim.command_long(176, (1, 6, 0, NAN, NAN, NAN, NAN)).result == 0
    assert sim.command_long(400, (1, NAN, NAN, NAN, NAN, NAN, NAN)).result == 0
    for _ in range(400):  # 8 s: climb and settle
        sim.set_position_target_local_ned(1, 3576, hover, N3, N3, NAN, NAN)
        sim.step(0.02)
    apl = sim.autopilot
    thrust0, motors0 = apl.thrust_sp, sum(apl.motors) / 4.0
    sim.set_position_target_local_ned(1, 3135, N3, N3, (0.0, 0.0, -3.0), NAN, NAN)
    t_pos = t_motor = None
    for _ in range(40):  # 1 ms at a time
        sim.step(sim.dt_s)
        if t_pos is None and apl.thrust_sp > thrust0 + 0.1:
            t_pos = sim.time_s
        if t_motor is None and sum(apl.motors) / 4.0 > motors0 + 0.1:
            t_motor = sim.time_s
    assert t_pos is not None and t_motor is not None
    # rate loop (4 ms later) still flies the thrust the attitude loop passed on before; the next one flies it
    assert abs((t_motor - t_pos) - 2.0 / sim.config.rate_hz) < 0.5 * sim.dt_s
