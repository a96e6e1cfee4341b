"""Issue 12 defect 8: errors of ~1e-30 (a noise-free simulation 8 ms into a hover) made lambda_min(N)'s
closed form divide by an underflowed p**3 (ZeroDivisionError in the compiled ppc / wppc step)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.control import PositionControllerConfig, make_position_controller
from offboard.control.critic import sym3_lambda_min
from offboard.control.kernel import common as kernel_common
from offboard.trajectory import Hover


@pytest.mark.parametrize("variant", ["ppc", "wppc"])
def test_tiny_errors_step_without_error_and_stay_finite(variant: str) -> None:
    ctl = make_position_controller(PositionControllerConfig(variant=variant))
    ref = Hover([0.0, 0.0, -2.0])
    p, v = np.array([0.0, 0.0, -2.0]), np.zeros(3)
    ctl.reset(0.0, p, v, ref.sample(0.0))
    t = 0.0
    for i in range(200):
        t += 0.02
        out = ctl.step(t, p + 1e-30 * (i % 3 - 1), v + 1e-30, ref.sample(t))
        assert out.valid
        assert np.all(np.isfinite(out.accel_sp_ned_mps2))
        assert math.isfinite(out.lambda_min_N)


@pytest.mark.parametrize("scale", [1e-120, 1e-60, 1e-30, 1.0, 1e60, 1e120])
def test_lambda_min_is_scale_free(scale: float) -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        m = rng.normal(size=(3, 3))
        n = m @ m.T
        n6 = np.array([n[0, 0], n[0, 1], n[0, 2], n[1, 1], n[1, 2], n[2, 2]]) * scale
        want = np.linalg.eigvalsh(n)[0] * scale
        for lam in (kernel_common.sym3_lambda_min(n6, 0), sym3_lambda_min(tuple(n6.tolist()))):  # type: ignore[arg-type]
            assert math.isfinite(lam)
            assert abs(lam - want) <= 1e-9 * np.abs(n).max() * scale


def test_lambda_min_of_zero_and_non_finite() -> None:
    assert sym3_lambda_min((0.0,) * 6) == 0.0
    assert kernel_common.sym3_lambda_min(np.zeros(6), 0) == 0.0
    assert math.isnan(sym3_lambda_min((math.inf, 0.0, 0.0, 1.0, 0.0, 1.0)))
    assert math.isnan(kernel_common.sym3_lambda_min(np.array([math.nan, 0, 0, 1, 0, 1.0]), 0))
