"""An offline vehicle slower than sim_bridge's, flown by a position controller at its control rate (pure).

Per NED axis a double integrator whose applied acceleration follows the setpoint with a first-order lag
``tau_s`` after a dead time ``dead_s``:  p' = v,  v' = a + d(t) + c_d (w(t) - v),  a' = (u(t - T_d) - a)/tau.
d(t) is the paper's d_v(t) (sim_bridge.wind.PaperDisturbance), w(t) a horizontal sinusoidal wind acting
through a linear drag c_d, plus an optional push (a constant extra acceleration over a time window, to
drive the error out of its envelope). The plant is integrated exactly over substeps with the input held;
the controller sees p and v at each control sample plus white noise (sim_bridge's default estimator
noise). Nothing of the controller's own model is used: the plant only takes its setpoints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from offboard.control import PositionController
from offboard.trajectory import RefSample
from sim_bridge.wind import PaperDisturbance


@dataclass(frozen=True)
class LaggedPlant:
    tau_s: tuple[float, float, float] = (0.25, 0.25, 0.25)
    dead_s: float = 0.04
    rate_hz: float = 50.0
    substeps: int = 10
    position_noise_m: float = 0.01  # sim_bridge's SimConfig defaults
    velocity_noise_mps: float = 0.02
    paper_scale: float = 1.0  # the paper's d_v(t), m/s^2
    wind_amp_mps: float = 3.0  # horizontal sinusoidal wind: w = amp [sin(om t), cos(om t), 0]
    wind_omega_rps: float = 1.3
    drag_per_s: float = 0.122  # linear drag / mass (sim_bridge's 0.244 N s/m on 2 kg)
    push_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    push_window_s: tuple[float, float] = (0.0, 0.0)


@dataclass
class Flown:
    t: np.ndarray  # (N,) control samples
    e_p: np.ndarray  # (N, 3) true p - p_d
    e_p_meas: np.ndarray  # (N, 3) the controller's e_p (measured)
    e_v_meas: np.ndarray  # (N, 3)
    lower: np.ndarray  # (N, 6) envelope bounds the controller reports
    upper: np.ndarray  # (N, 6)
    accel_sp: np.ndarray  # (N, 3) sent (limited)
    accel_raw: np.ndarray  # (N, 3) before the limits
    finite: bool

    def outside(self) -> np.ndarray:
        """(N,) True where a measured error is on or beyond a bound of its envelope (any channel)."""
        e = np.concatenate([self.e_p_meas, self.e_v_meas], axis=1)
        return np.any((e <= self.lower) | (e >= self.upper), axis=1)


def _hold(tau: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact substep of x = [p, v, a] with u held: x+ = Phi x + Gamma u (a' = (u - a) / tau)."""
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0 / tau]])
    m = np.zeros((4, 4))
    m[:3, :3] = a * h
    m[2, 3] = h / tau
    e = np.eye(4)
    term = np.eye(4)
    for i in range(1, 20):
        term = term @ m / i
        e = e + term
    return e[:3, :3], e[:3, 3]


def fly(
    plant: LaggedPlant,
    ctl: PositionController,
    ref_of: object,
    duration_s: float,
    seed: int,
    p0: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> Flown:
    """Fly ``ctl`` on ``plant`` for ``duration_s`` against ``ref_of(t) -> RefSample`` from rest at p0."""
    assert callable(ref_of)
    rng = np.random.default_rng(seed)
    h = 1.0 / plant.rate_hz
    hs = h / plant.substeps
    n_dead = round(plant.dead_s / hs)
    holds = [_hold(tau, hs) for tau in plant.tau_s]
    x = np.zeros((3, 3))  # rows: axes; columns: p, v, a
    x[:, 0] = p0
    queue = [np.zeros(3)] * n_dead  # setpoints in flight (dead time), oldest first
    dist = PaperDisturbance(plant.paper_scale)
    n = round(duration_s * plant.rate_hz)
    out = {k: np.zeros((n, 3)) for k in ("e_p", "e_pm", "e_vm", "sp", "raw")}
    lo, up = np.zeros((n, 6)), np.zeros((n, 6))
    t_arr = np.arange(n) * h
    u = np.zeros(3)
    finite = True
    for k in range(n):
        t = float(t_arr[k])
        ref: RefSample = ref_of(t)
        p_m = x[:, 0] + plant.position_noise_m * rng.standard_normal(3)
        v_m = x[:, 1] + plant.velocity_noise_mps * rng.standard_normal(3)
        if k == 0:
            ctl.reset(t, p_m, v_m, ref)
        o = ctl.step(t, p_m, v_m, ref)
        u = np.array(o.accel_sp_ned_mps2, dtype=float)
        out["e_p"][k] = x[:, 0] - ref.p_ned_m
        out["e_pm"][k], out["e_vm"][k] = o.e_p_m, o.e_v_mps
        out["sp"][k], out["raw"][k] = u, o.accel_raw_ned_mps2
        lo[k], up[k] = o.lower, o.upper
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))) or np.max(np.abs(x[:, 0])) > 1e3:
            finite = False
            break
        for j in range(plant.substeps):
            ts = t + j * hs
            queue.append(u)
            u_app = queue.pop(0)
            _, d = dist.sample(ts)
            w = plant.wind_amp_mps * math.sin(plant.wind_omega_rps * ts)
            wy = plant.wind_amp_mps * math.cos(plant.wind_omega_rps * ts)
            extra = np.array(d) + plant.drag_per_s * (np.array([w, wy, 0.0]) - x[:, 1])
            if plant.push_window_s[0] <= ts < plant.push_window_s[1]:
                extra = extra + np.array(plant.push_mps2)
            for i in range(3):
                phi, gam = holds[i]
                x[i] = phi @ x[i] + gam * u_app[i] + np.array([0.5 * hs * hs, hs, 0.0]) * extra[i]
    return Flown(t_arr, out["e_p"], out["e_pm"], out["e_vm"], lo, up, out["sp"], out["raw"], finite)
