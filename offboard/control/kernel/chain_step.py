"""The flown ppc / wppc step of the quadrotor: three chain axes, PX4 limits, critic, outputs (numba, pure).

``step_kernel()`` compiles, or loads from numba's on-disk cache, the step for one explicit signature the
first time a ChainPositionController is built, so a flight never compiles on its first control step, and
an input of another type is converted by the wrapper instead of compiling a new version. Measured (2 shared
cores, load ~1.5): a cold compile takes ~8 s; a cached load ~0.4 s per process, most of it numba's own
start-up, plus ~0.3 s to import numba.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numba

from offboard.control.kernel._jit import jit
from offboard.control.kernel.axis import axis_post, axis_pre
from offboard.control.kernel.common import limit_accel, pmin, step_prologue, sym3_lambda_min
from offboard.control.kernel.layout import (
    L_ON,
    NOUT,
    NPA,
    NPRE,
    NST,
    O_ACCEL_RAW,
    O_ACCEL_SP,
    O_DELTA_HAT,
    O_E_P,
    O_E_V,
    O_LOWER,
    O_U_D,
    O_U_STAR,
    O_UPPER,
    O_WEIGHTS,
    PAX,
    Q_DH_B,
    Q_E_A,
    Q_E_B,
    Q_LO_A,
    Q_LO_B,
    Q_U_D,
    Q_U_STAR,
    Q_UP_A,
    Q_UP_B,
    S_T0,
    S_TPREV,
    SAX,
    STEP_BAD_SHAPE,
    STEP_NONFINITE,
    STEP_RESET,
    STEP_SIGNATURE,
    X_ADP,
    X_CLIPS,
    X_CMD,
    X_CMDF,
    X_FUN0,
    X_N,
    X_W,
    X_XA,
    X_XAF,
    X_XB,
    X_XBF,
)


@jit
def reset_axes(st: Any, t: float, p: Any, v: Any) -> None:
    """chain.axis_reset for the three axes, and the clock (the first step, ChainPositionController.reset)."""
    st[S_T0] = t
    st[S_TPREV] = t
    for i in range(3):
        so = SAX + i * NST
        for j in range(NST):
            st[so + j] = 0.0
        st[so + X_XA] = p[i]
        st[so + X_XB] = v[i]
        st[so + X_XAF] = p[i]
        st[so + X_XBF] = v[i]
        st[so + X_CMD] = math.nan
        st[so + X_CMDF] = math.nan
        st[so + X_FUN0] = math.nan
        st[so + X_ADP] = math.nan


def chain_step(
    t: float, p: Any, v: Any, pd: Any, vd: Any, ad: Any, par: Any, st: Any, out: Any
) -> tuple[int, float, float, int, float, bool]:
    """One ppc / wppc step of the quadrotor (ChainPositionController.step): kernel(t_s, p, v, p_d, v_d,
    a_d, par, st, out) -> (STEP_* code, margin, lambda_min_N, clip_count, cost_rate, saturated)."""
    code = step_prologue(t, p, v, pd, vd, ad, st)
    if code in (STEP_BAD_SHAPE, STEP_NONFINITE):
        return code, math.nan, math.nan, 0, math.nan, False
    if code == STEP_RESET:
        reset_axes(st, t, p, v)
    dt = t - st[S_TPREV]
    t_env = t - st[S_T0]
    pre = out[NOUT:]  # scratch after the outputs
    for i in range(3):  # quadrotor chain: x_a = p, x_b = v, p_d' = v_d, g_b = 1
        axis_pre(
            par,
            PAX + i * NPA,
            st,
            SAX + i * NST,
            pre,
            i * NPRE,
            t_env,
            dt,
            p[i],
            v[i],
            pd[i],
            vd[i],
            vd[i],
            ad[i],
            1.0,
        )
    raw0 = pre[Q_U_D] + pre[Q_U_STAR]  # u = u_d + u*, eq. (6)
    raw1 = pre[NPRE + Q_U_D] + pre[NPRE + Q_U_STAR]
    raw2 = pre[2 * NPRE + Q_U_D] + pre[2 * NPRE + Q_U_STAR]
    if par[L_ON] != 0.0:
        a0, a1, a2, sat = limit_accel(raw0, raw1, raw2, par)
    else:
        a0, a1, a2, sat = raw0, raw1, raw2, False
    learn = not sat  # anti-windup: no learning on saturated steps
    cost = 0.0
    cost += axis_post(par, PAX, st, SAX, pre, 0, dt, p[0], v[0], a0, 1.0, learn)
    cost += axis_post(par, PAX + NPA, st, SAX + NST, pre, NPRE, dt, p[1], v[1], a1, 1.0, learn)
    cost += axis_post(par, PAX + 2 * NPA, st, SAX + 2 * NST, pre, 2 * NPRE, dt, p[2], v[2], a2, 1.0, learn)
    if dt > 0.0:
        st[S_TPREV] = t
    out[O_ACCEL_SP], out[O_ACCEL_SP + 1], out[O_ACCEL_SP + 2] = a0, a1, a2
    out[O_ACCEL_RAW], out[O_ACCEL_RAW + 1], out[O_ACCEL_RAW + 2] = raw0, raw1, raw2
    m = 1.0
    lam = 0.0
    clips = 0
    for i in range(3):
        qo = i * NPRE
        so = SAX + i * NST
        out[O_U_D + i] = pre[qo + Q_U_D]
        out[O_U_STAR + i] = pre[qo + Q_U_STAR]
        out[O_E_P + i] = pre[qo + Q_E_A]
        out[O_E_V + i] = pre[qo + Q_E_B]
        out[O_LOWER + i] = pre[qo + Q_LO_A]
        out[O_LOWER + 3 + i] = pre[qo + Q_LO_B]
        out[O_UPPER + i] = pre[qo + Q_UP_A]
        out[O_UPPER + 3 + i] = pre[qo + Q_UP_B]
        out[O_DELTA_HAT + i] = pre[qo + Q_DH_B]
        out[O_WEIGHTS + 3 * i] = st[so + X_W]
        out[O_WEIGHTS + 3 * i + 1] = st[so + X_W + 1]
        out[O_WEIGHTS + 3 * i + 2] = st[so + X_W + 2]
        # margin: distance to the nearer bound / width, minimum over the 6 channels
        e, lo, up = pre[qo + Q_E_A], pre[qo + Q_LO_A], pre[qo + Q_UP_A]
        mi = (e - lo if e - lo < up - e else up - e) / (up - lo)
        if mi < m:
            m = mi
        e, lo, up = pre[qo + Q_E_B], pre[qo + Q_LO_B], pre[qo + Q_UP_B]
        mi = (e - lo if e - lo < up - e else up - e) / (up - lo)
        if mi < m:
            m = mi
        li = sym3_lambda_min(st, so + X_N)  # lambda_min(N), the excitation measure of eq. (44)
        lam = li if i == 0 else pmin(lam, li)
        clips += int(st[so + X_CLIPS])
    return code, m, lam, clips, cost, sat


@functools.cache
def step_kernel() -> Callable[..., tuple[int, float, float, int, float, bool]]:
    """The compiled 3-axis step for STEP_SIGNATURE (compiled, or loaded from numba's cache, on first call):
    kernel(t_s, p, v, p_d, v_d, a_d, par, st, out) -> (STEP_* code, margin, lambda_min_N, clip_count,
    cost_rate, saturated); every array float64, C-contiguous, 1-d, out of length OUT_SIZE."""
    return numba.njit(STEP_SIGNATURE, cache=True)(chain_step)
