"""The compiled control steps (offboard/control/kernel/) compute what their one source computes as plain
Python (NUMBA_DISABLE_JIT=1), as tests/unit/sim_bridge/test_sim_kernels.py checks for sim_bridge's; they
are compiled once, and their on-disk cache is stamped by the whole kernel package."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

from offboard.control import kernel
from offboard.control.kernel import _jit

# Closed loops through every branch of the steps: a point mass pushed hard (tilt and thrust limits, kicks far
# outside the envelopes), jittered, repeated, backwards and long samples, non-finite inputs, resets; ppc with
# and without the actuator model (tau != k, tau = 0), the e_s funnel, no limits, MPC_ACC_DECOUPLE off; wppc;
# pid; and Example 1's single axis (unknown f_a, g_b(x) != 1) through chain.axis_pre / axis_post.
from tests.helpers.paths import ROOT

FLIGHTS = r"""
import json, math
import numpy as np
from offboard.control import PositionControllerConfig, make_position_controller
from offboard import paper
from offboard.trajectory import Circle

CASES = [
    ("ppc", {}),
    ("ppc", {"funnel_rate": 3.0, "funnel_inf": 0.2, "funnel_pad": 0.05}),
    ("ppc", {"actuator_tau_s": (0.0, 0.0, 0.0)}),
    ("ppc", {"actuator_tau_s": (0.15, 0.2, 0.05), "usde_k_s": 0.15, "acc_decouple": False}),
    ("ppc", {"limits_enabled": False}),
    ("wppc", {}),
    ("pid", {}),
    ("pid", {"limits_enabled": False}),
    ("pid", {"acc_decouple": False}),
]
ARRAYS = ("accel_sp_ned_mps2", "accel_raw_ned_mps2", "u_d_mps2", "u_star_mps2", "e_p_m", "e_v_mps", "lower",
          "upper", "delta_hat_mps2", "weights")
SCALARS = ("margin", "inside", "saturated", "lambda_min_N", "clip_count", "cost_rate", "valid")
result = {}
for n, (variant, overrides) in enumerate(CASES):
    ctl = make_position_controller(PositionControllerConfig(variant=variant, **overrides))
    rng = np.random.default_rng(n)
    traj = Circle([0, 0, -2], 2.0, 6.0, laps=10, ramp_s=1.0)
    p, v, t = np.array([2.0, 0.0, -2.0]), np.zeros(3), 0.0
    rows, seen = [], {"sat": 0, "hold": 0, "nonfinite": 0, "reset": 0, "outside": 0}
    for i in range(400):
        r = rng.random()
        if r < 0.03 and i > 0:
            ctl.reset(t, p, v, traj.sample(t))
            seen["reset"] += 1
        ref = traj.sample(t)
        pp, vv = p, v
        if 0.03 <= r < 0.06:
            pp = p.copy()
            pp[int(rng.integers(3))] = [math.nan, math.inf, -math.inf][int(rng.integers(3))]
            seen["nonfinite"] += 1
        elif 0.06 <= r < 0.09:
            vv = v + rng.normal(scale=8.0, size=3)
        out = ctl.step(t, pp, vv, ref)
        row = [float(x) for name in ARRAYS for x in getattr(out, name)]
        rows.append(row + [float(getattr(out, name)) for name in SCALARS])
        seen["sat"] += bool(out.saturated)
        seen["outside"] += not out.inside
        dt = [0.0, -0.004, 0.2, 0.02][int(rng.choice(4, p=[0.04, 0.02, 0.03, 0.91]))]
        if dt == 0.02:
            dt += float(rng.uniform(-0.008, 0.008))
        else:
            seen["hold"] += dt <= 0.0
        if dt > 0.0:
            v = v + dt * (out.accel_sp_ned_mps2 + np.array([1.5, -1.0, 2.0]))
            p = p + dt * v
        t += dt
    result[f"{variant} {overrides}"] = {"rows": rows, "seen": seen}
for variant in ("ppc", "wppc"):
    tr = paper.run_ex1(variant)
    cols = (tr.e, tr.lower, tr.upper, tr.u, tr.u_star, tr.delta_hat, tr.weights, tr.cost_own[:, None])
    rows = np.hstack(cols)
    result[f"ex1 {variant}"] = {"rows": rows[::10].tolist(), "seen": {"clips": tr.clips}}
print(json.dumps(result))
"""


def _fly(jit: bool) -> dict[str, dict]:  # type: ignore[type-arg]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("NUMBA_DISABLE_JIT", None)
    if not jit:
        env["NUMBA_DISABLE_JIT"] = "1"
    out = subprocess.run(
        [sys.executable, "-c", FLIGHTS], capture_output=True, text=True, env=env, cwd=ROOT, timeout=300
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)  # type: ignore[no-any-return]


def test_compiled_steps_compute_what_the_python_source_computes() -> None:
    compiled, interpreted = _fly(jit=True), _fly(jit=False)
    assert compiled.keys() == interpreted.keys() and len(compiled) == 11
    for case, run in compiled.items():
        other = interpreted[case]
        assert run["seen"] == other["seen"], case
        if not case.startswith("ex1"):
            assert all(n > 0 for name, n in run["seen"].items() if name != "sat" or "False" not in case), (
                case,
                run["seen"],
            )
        a, b = np.array(run["rows"]), np.array(other["rows"])
        assert a.shape == b.shape and a.shape[0] >= 400, case
        same = (a == b) | (np.isnan(a) & np.isnan(b))
        # no fastmath: the same arithmetic to the bit (libm-identical functions); 1e-9 leaves room for a
        # platform whose compiled exp/log round differently in the last place
        close = np.abs(a - b) <= 1e-9 * (1.0 + np.abs(b))
        assert np.all(same | close), (
            f"{case}: compiled and Python differ at rows {np.argwhere(~(same | close))[:5]}"
        )


def test_kernels_compile_once_and_cache_by_the_whole_package() -> None:
    steps = (kernel.step_kernel(), kernel.pid_kernel())
    assert all(len(k.signatures) == 1 for k in steps)
    for k in steps:  # numba's cache for these is stamped by every file of the package, not by one
        locator = k._cache._impl.locator
        assert isinstance(locator, _jit._PackageLocator)
        assert locator.get_source_stamp() == _jit.package_stamp()
    assert len(_jit.package_stamp()) == 64
