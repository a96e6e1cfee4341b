"""The pid variant's step: PX4's mc_pos_control cascade (PositionControl.cpp) on the layout's arrays (numba).

vel_sp = v_d + P (p_d - p), limited (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN);
acc = a_d + P_v (vel_sp - v) + vel_int - D_v vel_dot;  vel_int += I_v (vel_sp - v) dt with PX4's
anti-windup: tracking anti-windup horizontally (gain 2 / P_v), stop integrating vertically when the thrust
is saturated in the error's direction, |vel_int_z| <= g. vel_dot is the derivative of the measured velocity
through a first-order filter (PX4 uses the estimator's vel_dot). A cold compile takes ~1.5 s.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numba

from offboard.control.kernel.common import foh, limit_accel, pmax, pmin, step_prologue
from offboard.control.kernel.layout import (
    D_ENV,
    D_G,
    D_KP,
    D_KVD,
    D_KVI,
    D_KVP,
    D_VDOT_TAU,
    D_XY_VEL_MAX,
    D_Z_VEL_DN,
    D_Z_VEL_UP,
    L_ON,
    O_ACCEL_RAW,
    O_ACCEL_SP,
    O_DELTA_HAT,
    O_E_P,
    O_E_V,
    O_LOWER,
    O_U_D,
    O_U_STAR,
    O_UPPER,
    PAX,
    S_T0,
    S_TPREV,
    SAX,
    STEP_BAD_SHAPE,
    STEP_NONFINITE,
    STEP_RESET,
    STEP_SIGNATURE,
    Y_V_PREV,
    Y_VEL_DOT,
    Y_VEL_INT,
    Y_VF,
)


def pid_step(
    t: float, p: Any, v: Any, pd: Any, vd: Any, ad: Any, par: Any, st: Any, out: Any
) -> tuple[int, float, float, int, float, bool]:
    """One pid step; returns (STEP_* code, margin, nan, 0, nan, saturated). The cost rate e'e is left to
    the wrapper (numpy's dot, whose rounding the reference has: J_own stays the same to the last digit)."""
    code = step_prologue(t, p, v, pd, vd, ad, st)
    if code in (STEP_BAD_SHAPE, STEP_NONFINITE):
        return code, math.nan, math.nan, 0, math.nan, False
    q, y = PAX, SAX
    if code == STEP_RESET:  # first step: reset
        st[S_T0] = t
        st[S_TPREV] = t
        for i in range(3):
            st[y + Y_VEL_INT + i] = 0.0
            st[y + Y_V_PREV + i] = v[i]
            st[y + Y_VF + i] = v[i]
            st[y + Y_VEL_DOT + i] = 0.0
    dt = t - st[S_TPREV]
    limits = par[L_ON] != 0.0
    # vel_sp = v_d + P (p_d - p), limited (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN, only when flying with limits)
    e0, e1, e2 = p[0] - pd[0], p[1] - pd[1], p[2] - pd[2]
    s0 = vd[0] - par[q + D_KP] * e0
    s1 = vd[1] - par[q + D_KP + 1] * e1
    s2 = vd[2] - par[q + D_KP + 2] * e2
    if limits:
        hxy = math.hypot(s0, s1)
        vmax = par[q + D_XY_VEL_MAX]
        if hxy > vmax:
            sc = vmax / hxy
            s0, s1 = s0 * sc, s1 * sc
        s2 = pmin(pmax(s2, -par[q + D_Z_VEL_UP]), par[q + D_Z_VEL_DN])
    ve0, ve1, ve2 = s0 - v[0], s1 - v[1], s2 - v[2]
    if dt > 0.0:  # filtered derivative of v (exact first-order filter, first-order hold)
        tau = par[q + D_VDOT_TAU]
        phi = math.exp(-dt / tau)
        for i in range(3):
            vp, vf = st[y + Y_V_PREV + i], st[y + Y_VF + i]
            vf = foh(v[i], vp, vf, tau, phi, dt)
            st[y + Y_VF + i] = vf
            st[y + Y_VEL_DOT + i] = (v[i] - vf) / tau
            st[y + Y_V_PREV + i] = v[i]
    # acc = a_d + P_v (vel_sp - v) + vel_int - D_v vel_dot
    kvp, kvd, vi, vdot = q + D_KVP, q + D_KVD, y + Y_VEL_INT, y + Y_VEL_DOT
    raw0 = ad[0] + par[kvp] * ve0 + st[vi] - par[kvd] * st[vdot]
    raw1 = ad[1] + par[kvp + 1] * ve1 + st[vi + 1] - par[kvd + 1] * st[vdot + 1]
    raw2 = ad[2] + par[kvp + 2] * ve2 + st[vi + 2] - par[kvd + 2] * st[vdot + 2]
    if limits:
        a0, a1, a2, sat = limit_accel(raw0, raw1, raw2, par)
    else:
        a0, a1, a2, sat = raw0, raw1, raw2, False
    if dt > 0.0:
        ei0, ei1, ei2 = ve0, ve1, ve2
        if sat:
            ei0 -= (2.0 / par[kvp]) * (raw0 - a0)  # tracking anti-windup (xy)
            ei1 -= (2.0 / par[kvp + 1]) * (raw1 - a1)
            if (a2 > raw2 and ei2 < 0.0) or (a2 < raw2 and ei2 > 0.0):
                ei2 = 0.0  # vertical: stop integrating into the saturation
        kvi, g = q + D_KVI, par[q + D_G]
        st[vi] = st[vi] + par[kvi] * ei0 * dt
        st[vi + 1] = st[vi + 1] + par[kvi + 1] * ei1 * dt
        st[vi + 2] = pmax(pmin(st[vi + 2] + par[kvi + 2] * ei2 * dt, g), -g)
        st[S_TPREV] = t
    out[O_ACCEL_SP], out[O_ACCEL_SP + 1], out[O_ACCEL_SP + 2] = a0, a1, a2
    out[O_ACCEL_RAW], out[O_ACCEL_RAW + 1], out[O_ACCEL_RAW + 2] = raw0, raw1, raw2
    out[O_U_D], out[O_U_D + 1], out[O_U_D + 2] = raw0, raw1, raw2
    out[O_E_P], out[O_E_P + 1], out[O_E_P + 2] = e0, e1, e2
    for i in range(3):
        out[O_U_STAR + i] = 0.0
        out[O_DELTA_HAT + i] = 0.0
        out[O_E_V + i] = v[i] - vd[i]
    te = t - st[S_T0]
    te = te if te > 0.0 else 0.0
    m = math.inf
    for c in range(6):  # envelope.EnvelopeSet.bounds, eq. (3)-(5), and the margin
        eo = q + D_ENV + 5 * c
        th = (par[eo + 2] - par[eo + 3]) * math.exp(-par[eo + 4] * te) + par[eo + 3]
        lo, up = -par[eo] * th, par[eo + 1] * th
        out[O_LOWER + c] = lo
        out[O_UPPER + c] = up
        e = out[O_E_P + c]  # e_p then e_v: contiguous in out
        mi = pmin(e - lo, up - e) / (up - lo)
        m = pmin(m, mi) if c else mi
    return code, m, math.nan, 0, math.nan, sat


@functools.cache
def pid_kernel() -> Callable[..., tuple[int, float, float, int, float, bool]]:
    """The compiled pid step, same signature and return as step_kernel (out of length NOUT)."""
    return numba.njit(STEP_SIGNATURE, cache=True)(pid_step)
