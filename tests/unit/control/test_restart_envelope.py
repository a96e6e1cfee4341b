"""restart_envelope: a new trajectory segment mid-air restarts the envelope time, and nothing else.

The flight machine calls it at the start of TRACK (the controller was reset at takeoff, on the ground):
the envelopes of eq. (4)-(5) run on the trajectory's time from there, while the USDE's disturbance
estimate, the critic's weights and the filters go on from where they were.
"""

from __future__ import annotations

import numpy as np
import pytest

from offboard.control import PositionControllerConfig, make_position_controller
from offboard.trajectory import Circle

TRAJ = Circle([0, 0, -2], 2.0, 10.0, laps=3, ramp_s=2.0)
DIST = np.array([0.4, -0.3, 0.2])  # constant unknown disturbance, m/s^2


def _fly(ctl, t0: float, p: np.ndarray, v: np.ndarray, n: int):
    out = None
    t = t0
    for _ in range(n):
        out = ctl.step(t, p, v, TRAJ.sample(t))
        v = v + 0.02 * (out.accel_sp_ned_mps2 + DIST)
        p = p + 0.02 * v
        t += 0.02
    return out, t, p, v


@pytest.mark.parametrize("variant", ["ppc", "wppc", "paper", "pid"])
def test_restart_envelope_restarts_the_bounds_and_keeps_what_was_learnt(variant: str) -> None:
    cfg = PositionControllerConfig(variant=variant, actuator_tau_s=0.0)  # the point mass has no lag
    a, b = make_position_controller(cfg), make_position_controller(cfg)
    p0, v0 = np.array([2.0, 0.0, -2.0]), np.zeros(3)
    for c in (a, b):
        c.reset(0.0, p0, v0, TRAJ.sample(0.0))
    _, t, p, v = _fly(a, 0.0, p0, v0, 250)  # 5 s: the envelopes have shrunk
    _fly(b, 0.0, p0, v0, 250)
    b.restart_envelope(t)
    ya = a.step(t, p, v, TRAJ.sample(t))
    yb = b.step(t, p, v, TRAJ.sample(t))
    # b's bounds are those at envelope time 0 (th0), a's have shrunk; eq. (4): th(0) = th0
    th0 = np.array([e.th0 for e in cfg.envelopes])
    assert np.allclose(yb.upper, th0 * np.array([e.l_up for e in cfg.envelopes]), atol=1e-9)
    assert np.all(yb.upper > ya.upper + 0.1)
    assert np.all(yb.lower < ya.lower - 0.1)
    # ... and nothing learnt was dropped: the same estimate and weights as without the restart
    assert np.array_equal(yb.delta_hat_mps2, ya.delta_hat_mps2)
    # (this step's weight update sees the new envelope in its cost: one step's difference, no more)
    if ya.weights.size:
        assert np.allclose(yb.weights, ya.weights, rtol=0.0, atol=1e-3 * float(np.max(np.abs(ya.weights))))
        assert np.max(np.abs(ya.weights)) > 0.0
    assert np.array_equal(yb.e_p_m, ya.e_p_m)
    if variant in ("ppc", "wppc"):
        assert np.allclose(yb.delta_hat_mps2, DIST, atol=0.05)  # the estimate had converged
    # a reset, in contrast, drops the estimate (a full reset starts the USDE from zero)
    b.reset(t, p, v, TRAJ.sample(t))
    yr = b.step(t + 0.02, p + 0.02 * v, v, TRAJ.sample(t + 0.02))
    if variant in ("ppc", "wppc"):
        assert np.max(np.abs(yr.delta_hat_mps2 - DIST)) > 0.1


@pytest.mark.parametrize("variant", ["ppc", "wppc", "paper", "pid", "px4"])
def test_set_envelopes_switches_the_bounds_and_keeps_what_was_learnt(variant: str) -> None:
    """The take-off's envelope, then the plan's (offboard/flight/loop.py): set_envelopes changes the bounds
    from the next step on and nothing else (estimate, weights, envelope time)."""
    from offboard.config import constant_envelope

    cfg = PositionControllerConfig(variant=variant, actuator_tau_s=0.0)
    a, b = make_position_controller(cfg), make_position_controller(cfg)
    p0, v0 = np.array([2.0, 0.0, -2.0]), np.zeros(3)
    for c in (a, b):
        c.reset(0.0, p0, v0, TRAJ.sample(0.0))
    _, t, p, v = _fly(a, 0.0, p0, v0, 100)
    _fly(b, 0.0, p0, v0, 100)
    tight = (constant_envelope(0.3),) * 3 + (constant_envelope(0.8),) * 3
    b.set_envelopes(tight)
    ya = a.step(t, p, v, TRAJ.sample(t))
    yb = b.step(t, p, v, TRAJ.sample(t))
    assert np.allclose(yb.upper, [0.3] * 3 + [0.8] * 3) and np.allclose(yb.lower, [-0.3] * 3 + [-0.8] * 3)
    assert not np.allclose(ya.upper, yb.upper)
    assert np.array_equal(yb.delta_hat_mps2, ya.delta_hat_mps2)
    assert np.array_equal(yb.e_p_m, ya.e_p_m)
    b.set_envelopes(cfg.envelopes)  # back: the same bounds as the controller that never switched
    ya = a.step(t + 0.02, p, v, TRAJ.sample(t + 0.02))
    yb = b.step(t + 0.02, p, v, TRAJ.sample(t + 0.02))
    assert np.allclose(yb.upper, ya.upper) and np.allclose(yb.lower, ya.lower)


@pytest.mark.parametrize("variant", ["ppc", "wppc"])
def test_set_usde_k_keeps_the_estimate_continuous_and_then_estimates_with_the_new_constant(
    variant: str,
) -> None:
    """The take-off's faster USDE, then the plan's (offboard/flight/loop.py): at the switch the filter
    state is rescaled so that delta_hat does not jump; afterwards the estimate converges as before."""
    cfg = PositionControllerConfig(variant=variant, actuator_tau_s=0.0)
    a, b = make_position_controller(cfg), make_position_controller(cfg)
    p0, v0 = np.array([2.0, 0.0, -2.0]), np.zeros(3)
    for c in (a, b):
        c.reset(0.0, p0, v0, TRAJ.sample(0.0))
    _, t, p, v = _fly(a, 0.0, p0, v0, 30)  # still converging: x - xf is far from 0
    _fly(b, 0.0, p0, v0, 30)
    a.step(t, p, v, TRAJ.sample(t))
    b.step(t, p, v, TRAJ.sample(t))
    b.set_usde_k(cfg.usde_k_s / 2.0)
    assert b.cfg.usde_k_s == cfg.usde_k_s / 2.0
    # the same sample again (dt = 0: no filter update): the estimate the filters hold, old k and new k
    before = a.step(t, p, v, TRAJ.sample(t)).delta_hat_mps2
    after = b.step(t, p, v, TRAJ.sample(t)).delta_hat_mps2
    assert np.max(np.abs(before)) > 0.1 and np.allclose(after, before, atol=1e-9)
    out, *_ = _fly(b, t + 0.02, p, v, 150)
    assert np.allclose(out.delta_hat_mps2, DIST, atol=0.05)
