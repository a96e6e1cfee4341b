"""The kernels' shared pieces: min/max as Python has them, the first-order low-pass (the one copy), the
steps' input checks, the barrier cost, PX4's acceleration limits and the smallest eigenvalue of the
critic's N (numba, pure; plain Python under NUMBA_DISABLE_JIT=1)."""

from __future__ import annotations

import math
from typing import Any

from offboard.control.kernel._jit import jit
from offboard.control.kernel.layout import (
    L_DECOUPLE,
    L_G,
    L_HOVER,
    L_THR_MAX,
    L_THR_MIN,
    L_TILT,
    L_XY_MARG,
    S_TPREV,
    STEP_BAD_SHAPE,
    STEP_NONFINITE,
    STEP_OK,
    STEP_RESET,
)

_TWO_PI_3 = 2.0 * math.pi / 3.0


@jit
def pmin(a: float, b: float) -> float:
    """Python's min(a, b), to the same operand on ties and nan."""
    return b if b < a else a


@jit
def pmax(a: float, b: float) -> float:
    """Python's max(a, b)."""
    return b if b > a else a


def first_order_hold(x: Any, x_prev: Any, y_prev: Any, tau: float, phi: float, dt: float) -> Any:
    """The exact step of the low-pass tau y' + y = x over a sample of length dt > 0, x taken linear between
    the samples x_prev, x (first-order hold), phi = exp(-dt / tau): eq. (7) (usde.py), the command filter
    and PID's derivative filter. The one copy: plain Python on floats or numpy arrays, ``foh`` compiled."""
    return x - tau * (1.0 - phi) * (x - x_prev) / dt + phi * (y_prev - x_prev)


def zero_order_hold(y_prev: Any, x: Any, phi: float) -> Any:
    """The exact step of the same low-pass with x held constant over the sample (zero-order hold): eq. (8),
    the USDE's filtered input. Plain Python on floats or numpy arrays, ``zoh`` compiled."""
    return y_prev + (1.0 - phi) * (x - y_prev)


foh = jit(first_order_hold)
zoh = jit(zero_order_hold)


@jit
def step_prologue(t: float, p: Any, v: Any, pd: Any, vd: Any, ad: Any, st: Any) -> int:
    """Both steps' checks before any state is touched: STEP_BAD_SHAPE (a vector not of length 3),
    STEP_NONFINITE (output.finite_inputs: one sum, NaN and inf propagate into it), STEP_RESET (first step:
    the clock st[S_TPREV] is nan; the caller resets its state), else STEP_OK."""
    if p.size != 3 or v.size != 3 or pd.size != 3 or vd.size != 3 or ad.size != 3:
        return STEP_BAD_SHAPE
    r = pd[0] + pd[1] + pd[2] + vd[0] + vd[1] + vd[2] + ad[0] + ad[1] + ad[2]
    if not math.isfinite(t + (p[0] + p[1] + p[2]) + (v[0] + v[1] + v[2]) + r):
        return STEP_NONFINITE
    if st[S_TPREV] != st[S_TPREV]:
        return STEP_RESET
    return STEP_OK


@jit
def barrier(e: float, tl: float, tu: float, clip_frac: float) -> tuple[float, float]:
    """The two-sided barrier b(e) >= 0 (envelope.py, docs/method.md §3), e clipped inside: (value, clips)."""
    d = clip_frac * (tu + tl)
    c = 0.0
    if e > tu - d:
        e, c = tu - d, 1.0
    elif e < d - tl:
        e, c = d - tl, 1.0
    return -math.log1p(-e / tu) - math.log1p(e / tl) - e * (1.0 / tu - 1.0 / tl), c


@jit
def limit_accel(ax: float, ay: float, az: float, par: Any) -> tuple[float, float, float, bool]:
    """The setpoint PX4 would not alter: tilt limit, minimum and maximum collective thrust with the
    horizontal margin, as in PositionControl::_accelerationControl / _velocityControl. NED, gravity excluded;
    par: the controller-level block (L_*). Returns (ax, ay, az, saturated)."""
    g, th = par[L_G], par[L_HOVER]
    decouple = par[L_DECOUPLE] != 0.0
    ax0, ay0, az0 = ax, ay, az
    zs = g if decouple else g - az
    if zs <= 1e-6:  # asked for more than free fall: the thrust cannot point down
        zs = 1e-6
    axy = math.hypot(ax, ay)
    xy_max = math.tan(par[L_TILT]) * zs
    if axy > xy_max:  # limitTilt
        sc = xy_max / axy
        ax, ay, axy = ax * sc, ay * sc, xy_max
    norm = math.sqrt(axy * axy + zs * zs)
    bzx, bzy, bzz = -ax / norm, -ay / norm, zs / norm
    collective = pmin((az * th / g - th) / bzz, -par[L_THR_MIN])
    tx, ty, tz = bzx * collective, bzy * collective, bzz * collective
    # prioritise vertical thrust while keeping a horizontal margin (MPC_THR_XY_MARG)
    thr_max = par[L_THR_MAX]
    txy = math.hypot(tx, ty)
    alloc = pmin(txy, par[L_XY_MARG])
    tz = pmax(tz, -math.sqrt(pmax(thr_max * thr_max - alloc * alloc, 0.0)))
    txy_max = math.sqrt(pmax(thr_max * thr_max - tz * tz, 0.0))
    if txy > txy_max:
        sc = txy_max / txy
        tx, ty = tx * sc, ty * sc
    if decouple:
        ax, ay = -g * tx / tz, -g * ty / tz
    else:
        ax, ay = tx * g / th, ty * g / th
    az = g * (tz / th + 1.0)
    sat = abs(ax - ax0) + abs(ay - ay0) + abs(az - az0) > 1e-9 * (1.0 + abs(ax0) + abs(ay0) + abs(az0))
    if not sat:
        return ax0, ay0, az0, False
    return ax, ay, az, True


@jit
def sym3_lambda_min(st: Any, n: int) -> float:
    """lambda_min(N), eq. (44): smallest eigenvalue of the symmetric 3x3 N at st[n:n+6] (closed form).

    N is scaled by its largest entry first: with errors of ~1e-30 (a noise-free hover) N's entries are
    ~1e-120 and the closed form's p**3 underflowed to 0 (ZeroDivisionError, issue 12 defect 8)."""
    a, b, c, d, e, f = st[n], st[n + 1], st[n + 2], st[n + 3], st[n + 4], st[n + 5]
    s = pmax(pmax(pmax(abs(a), abs(b)), pmax(abs(c), abs(d))), pmax(abs(e), abs(f)))
    if not s > 0.0:
        return 0.0 if s == 0.0 else math.nan
    if s == math.inf:
        return math.nan
    a, b, c, d, e, f = a / s, b / s, c / s, d / s, e / s, f / s
    p1 = b * b + c * c + e * e
    q = (a + d + f) / 3.0
    if p1 <= 1e-24:  # off-diagonals below 1e-12 of the largest entry: lambda_min moves by less than that
        return pmin(pmin(a, d), f) * s
    aq, dq, fq = a - q, d - q, f - q
    p2 = aq * aq + dq * dq + fq * fq + 2.0 * p1
    p = math.sqrt(p2 / 6.0)  # p2 >= 2 p1 > 2e-24: p**3 cannot underflow
    det = aq * (dq * fq - e * e) - b * (b * fq - e * c) + c * (b * e - dq * c)
    r = det / (2.0 * p * p * p)
    r = -1.0 if r < -1.0 else (1.0 if r > 1.0 else r)
    return (q + 2.0 * p * math.cos(math.acos(r) / 3.0 + _TWO_PI_3)) * s
