"""sim_bridge's compiled inner loops (sim_bridge/kernels.py): compiled before the first step, never again
during a flight, and the same arithmetic as the code run as plain Python (NUMBA_DISABLE_JIT=1)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from sim_bridge import kernels as K
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import ROOT

NAN = math.nan

# A flight through every compiled path: take-off (spool-up, ramp-up, integrators), acceleration, position
# and body-rate offboard, landing and auto-disarm, with wind + gusts + the paper's disturbance, estimator
# noise and delay, loop rates that do not divide evenly, and step sizes that split the control batches.
FLIGHT = r"""
import json, math
from sim_bridge.simulation import SimConfig, Simulation
NAN = math.nan
N3 = (NAN, NAN, NAN)
sim = Simulation(SimConfig(disturbance="wind+gusts+paper", wind_ned_mps=(1.0, -2.0, 0.0), seed=4,
                           estimator_delay_s=0.013, sensor_rate_hz=200.0, rate_hz=400.0))
rows = []
def record():
    t, a, lp = sim.truth, sim.autopilot, sim.local_position()
    rows.append([sim.time_s, *t.p_ned_m, *t.v_ned_mps, *t.q_ned_frd, *t.w_frd_radps, *t.rotor_speed_radps,
                 *t.a_ned_mps2, float(t.on_ground), *a.rate_sp, *a.torque_sp, *a.motors, a.thrust_sp,
                 lp.x, lp.y, lp.z, lp.vx, lp.vy, lp.vz, float(sim.armed), float(sim.landed_state)])
sim.command_long(400, (1, NAN, NAN, NAN, NAN, NAN, NAN))
sim.command_long(22, (0, 0, 0, NAN, NAN, NAN, NAN))
for j in range(600):
    sim.step(0.0037 + 0.0011 * (j % 7))
    record()
for k in range(100):
    sim.set_position_target_local_ned(1, 3135, N3, N3, (0.8 * math.sin(0.1 * k), 0.5, -0.3), NAN, 0.4)
    if k == 2:
        sim.command_long(176, (1, 6, 0, 0, 0, 0, 0))
    sim.step(0.02)
    record()
for k in range(100):
    sim.set_attitude_target(128 | 4, (1, 0, 0, 0), (0.3, -0.2, 0.0), 0.52)
    sim.step(0.01)
    record()
for k in range(100):
    sim.set_position_target_local_ned(1, 3576, (2.0, 1.0, -3.0), N3, N3, 0.5, NAN)
    sim.step(0.02)
    record()
sim.command_long(21, (0, 0, 0, NAN, NAN, NAN, NAN))
for k in range(600):
    sim.step(0.02)
    record()
print(json.dumps({"rows": rows, "texts": [t for _, t in sim.drain_statustexts()]}))
"""


def _fly(jit: bool) -> dict[str, list]:  # type: ignore[type-arg]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("NUMBA_DISABLE_JIT", None)
    if not jit:
        env["NUMBA_DISABLE_JIT"] = "1"
    out = subprocess.run(
        [sys.executable, "-c", FLIGHT], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)  # type: ignore[no-any-return]


def test_compiled_kernels_compute_what_the_python_code_computes() -> None:
    compiled, interpreted = _fly(jit=True), _fly(jit=False)
    assert compiled["texts"] == interpreted["texts"]
    assert "Takeoff complete, holding" in compiled["texts"] and "Disarmed by landing\t" in compiled["texts"]
    a, b = np.array(compiled["rows"]), np.array(interpreted["rows"])
    assert a.shape == b.shape and a.shape[0] == 1500
    # the flight did fly: airborne above 2 m, then back on the ground, disarmed
    assert a[:, 3].min() < -2.0 and a[-1, 21] == 1.0 and a[-1, -2] == 0.0
    # no fastmath: the compiled code is the Python code's arithmetic to the bit (libm-identical functions);
    # 1e-9 leaves room for a platform whose compiled sin/cos round differently in the last place
    assert np.max(np.abs(a - b)) <= 1e-9


def test_kernels_are_compiled_once_before_the_first_step() -> None:
    sim = Simulation(SimConfig(disturbance="gusts"))
    kernels = (K.plant_steps, K.set_motor_commands, K.attitude_update, K.rate_update, K.advance)
    assert all(len(k.signatures) == 1 for k in kernels)  # compiled (or loaded) at import, eagerly
    n3 = (NAN, NAN, NAN)
    sim.set_position_target_local_ned(1, 3576, (0.0, 0.0, -2.0), n3, n3, NAN, NAN)
    sim.command_long(176, (1, 6, 0, 0, 0, 0, 0))
    sim.command_long(400, (1, NAN, NAN, NAN, NAN, NAN, NAN))
    for _ in range(100):
        sim.set_position_target_local_ned(1, 3576, (0.0, 0.0, -2.0), n3, n3, NAN, NAN)
        sim.step(0.02)
    sim.plant.step(0.001)
    sim.plant.set_motor_commands(0, 1, 0.5, 0.25)  # ints convert; nothing new is compiled
    assert not sim.truth.on_ground
    assert all(len(k.signatures) == 1 for k in kernels)
    # an argument of another type is refused, not compiled mid-flight
    with pytest.raises(TypeError):
        K.plant_steps(sim.plant.x.astype(np.float32), sim.plant.pp, 0.001, 1)
