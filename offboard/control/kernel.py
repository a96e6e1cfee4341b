"""The flown ppc / wppc step, compiled with numba: the three chain axes, PX4 limits, critic, outputs (pure).

This is the code that flies. The readable reference implementation of the same step is in controller.py
(``axis_pre``, ``axis_post``, ``limit_accel``, ``ReferenceChainController``) and critic.py
(``axis_weight_step``, ``sym3_lambda_min``); the module docstring of controller.py derives every step and
tests/unit/control/test_flown_matches_reference.py checks this kernel against those functions and against
the usde/envelope/critic reference functions (to 1e-12). The statements here are the reference's, one for
one and in the same order of floating-point operations, so the two agree to the last bit or nearly.

Everything lives in float64 arrays, laid out by the index constants below:
- ``par`` (parameters, never written by the kernel): ``NPL`` controller-level values (PX4 acceleration
  limits, ``L_*``), then 3 axis blocks of ``NPA`` values (``P_*``) at ``PAX + i * NPA``, i = x, y, z.
- ``st`` (state, written by the step): ``NSC`` controller-level values (``S_T0``, ``S_TPREV``), then 3 axis
  blocks of ``NST`` values (``X_*``, the fields of controller.AxisState in order) at ``SAX + i * NST``.
  Integer counts (clips) are stored as float64 (exact below 2**53); nan marks "not initialised" as in
  AxisState.
- ``pre`` (scratch of one step, the fields of controller.AxisPre in order, ``Q_*``), ``NPRE`` per axis.
- ``out`` (``NOUT`` values, ``O_*``): the StepOutput's array fields, sliced into the StepOutput by the
  wrapper; the scratch ``pre`` of the three axes follows them. The scalar fields are returned in a tuple.
CLIP_FRAC and FF_LEAD_MAX are passed in ``par`` (``P_CLIP``, ``P_FFMAX``), not read as globals of another
module: numba's cache is keyed on this file only and would keep a stale constant.

The pid variant (PX4-style cascade, baselines.pid_step) has a kernel of its own at the end of this file,
with the same signature and output layout.

Compilation: ``step_kernel()`` (``pid_kernel()``) compiles, or loads from numba's on-disk cache, the step
for one explicit signature the first time a ChainPositionController (PidPositionController) is built, so a
flight never compiles on its first control step, and an input of another type is converted by the wrapper
instead of compiling a new version. Measured (2 shared cores, load ~1.5): a cold compile takes ~8 s
(chain) and ~1.5 s (pid); a cached load ~0.4 s per process, most of it numba's own start-up, plus ~0.3 s
to import numba. ``axis_pre_flown`` / ``axis_post_flown`` / ``limit_accel_flown`` / ``sym3_lambda_min_flown``
run the same inner functions on their own (tests, offline tools); they compile lazily on first use.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numba
from numba import types

FF_LEAD_MAX = 2.0  # bound on the feed-forward lead tau x_bd'' of eq. (A5) (a jump in x_bd' is one spike)
_TWO_PI_3 = 2.0 * math.pi / 3.0

# --- par: controller-level block (PX4 acceleration limits, controller.AccelLimits) -----------------------
L_ON = 0  # 1.0: limits enabled
L_TILT = 1  # tilt_max_rad
L_HOVER = 2  # hover_thrust
L_THR_MIN = 3
L_THR_MAX = 4
L_XY_MARG = 5  # thr_xy_margin
L_G = 6  # g_mps2
L_DECOUPLE = 7  # 1.0: MPC_ACC_DECOUPLE
NPL = 8
PAX = NPL  # first axis block

# --- par: one axis block (controller.AxisParams) ----------------------------------------------------------
P_EA_LLOW = 0  # envelope of e_a: l_low, l_up, th0, thinf, a (eq. (3)-(5))
P_EA_LUP = 1
P_EA_TH0 = 2
P_EA_THINF = 3
P_EA_A = 4
P_EB_LLOW = 5  # envelope of e_b
P_EB_LUP = 6
P_EB_TH0 = 7
P_EB_THINF = 8
P_EB_A = 9
P_K_A = 10
P_K_B = 11
P_K_USDE = 12
P_TAU_CMD = 13
P_C_A = 14
P_C_B = 15
P_RHO = 16
P_Q_A = 17
P_Q_S = 18
P_R = 19
P_QC = 20
P_ELL = 21
P_UPS = 22
P_W_LO = 23  # 3 values
P_W_HI = 26  # 3 values
P_KNOWN = 29  # 1.0: known chain (f_a = 0)
P_B = 30
P_LEARN_DT_MAX = 31
P_FUN_A = 32
P_FUN_INF = 33
P_FUN_PAD = 34
P_GDT_MAX = 35
P_DT_NOM = 36
P_TAU_ACT = 37
P_GMAX_A = 38
P_GMAX_B = 39
P_CLIP = 40  # envelope.CLIP_FRAC
P_FFMAX = 41  # FF_LEAD_MAX
NPA = 42

# --- st: controller-level block, then one axis block (controller.AxisState, in order) --------------------
S_T0 = 0  # time of the reset (envelopes run on t - t0)
S_TPREV = 1  # time of the last sample with dt > 0 (nan: never reset)
NSC = 2
SAX = NSC
X_XA = 0
X_XB = 1
X_XAF = 2
X_XBF = 3
X_UF = 4
X_GU = 5
X_CMD = 6
X_CMDF = 7
X_N = 8  # 6 values (n00, n01, n02, n11, n12, n22)
X_S = 14  # 3 values
X_W = 17  # 3 values
X_CLIPS = 20
X_FUN0 = 21
X_AM = 22
X_ADP = 23
NST = 24

# --- pre: one axis (controller.AxisPre, in order) --------------------------------------------------------
Q_E_A = 0
Q_E_B = 1
Q_E_S = 2
Q_DE_A = 3
Q_XB_REF_DOT = 4
Q_DH_B = 5
Q_U_D = 6
Q_U_STAR = 7
Q_LO_A = 8
Q_UP_A = 9
Q_LO_B = 10
Q_UP_B = 11
Q_XAF = 12
Q_XBF = 13
Q_UF = 14
Q_CMD = 15
Q_CMDF = 16
Q_CLIPS = 17
Q_FUN0 = 18
Q_AM = 19
Q_ADP = 20
NPRE = 21

# --- out: the StepOutput fields ----------------------------------------------------------------------------
O_ACCEL_SP = 0  # (3,) each
O_ACCEL_RAW = 3
O_U_D = 6
O_U_STAR = 9
O_E_P = 12
O_E_V = 15
O_LOWER = 18  # (6,) [lo_a x3, lo_b x3]
O_UPPER = 24  # (6,)
O_DELTA_HAT = 30  # (3,)
O_WEIGHTS = 33  # (9,) W of x, y, z
NOUT = 42  # the scalar fields (margin, lambda_min_N, clip_count, cost_rate, saturated) are returned

# step return codes
STEP_OK = 1
STEP_RESET = 2  # ok, and the state was reset first (first step, or after reset at a nan time)
STEP_NONFINITE = 0  # non-finite input: nothing written, the wrapper returns the held setpoint
STEP_BAD_SHAPE = -1  # an input vector is not of length 3


@numba.njit(cache=True)
def _pmin(a: float, b: float) -> float:
    """Python's min(a, b), to the same operand on ties and nan."""
    return b if b < a else a


@numba.njit(cache=True)
def _pmax(a: float, b: float) -> float:
    """Python's max(a, b)."""
    return b if b > a else a


@numba.njit(cache=True)
def _pre(
    par: Any,
    po: int,
    st: Any,
    so: int,
    pre: Any,
    qo: int,
    t_env: float,
    dt: float,
    xa: float,
    xb: float,
    xad: float,
    xad_dot: float,
    xbd: float,
    xbd_dot: float,
    g_b: float,
) -> None:
    """controller.axis_pre: steps 1-4 of controller's docstring up to u = u_d + u* (before limiting)."""
    te = t_env if t_env > 0.0 else 0.0
    th0, thinf = par[po + P_EA_TH0], par[po + P_EA_THINF]
    th_a = (th0 - thinf) * math.exp(-par[po + P_EA_A] * te) + thinf  # eq. (4)-(5)
    th0, thinf = par[po + P_EB_TH0], par[po + P_EB_THINF]
    th_b = (th0 - thinf) * math.exp(-par[po + P_EB_A] * te) + thinf
    tl_a, tu_a = par[po + P_EA_LLOW] * th_a, par[po + P_EA_LUP] * th_a  # eq. (3)
    tl_b, tu_b = par[po + P_EB_LLOW] * th_b, par[po + P_EB_LUP] * th_b
    e_a = xa - xad
    e_b = xb - xbd
    clip_frac = par[po + P_CLIP]
    clips = st[so + X_CLIPS]
    k = par[po + P_K_USDE]
    h = dt if dt > 0.0 else par[po + P_DT_NOM]
    st_xa, st_xb, st_xaf, st_xbf = st[so + X_XA], st[so + X_XB], st[so + X_XAF], st[so + X_XBF]
    st_uf, st_cmd, st_cmdf, st_adp = st[so + X_UF], st[so + X_CMD], st[so + X_CMDF], st[so + X_ADP]
    # 1. USDE, eq. (7)-(9), exact discretisation, with the actuator model (A1)-(A3)
    am = st[so + X_AM]
    phi = 1.0
    if dt > 0.0:
        phi = math.exp(-dt / k)
        xbf = xb - k * (1.0 - phi) * (xb - st_xb) / dt + phi * (st_xbf - st_xb)  # eq. (7), first-order hold
        gu = st[so + X_GU]
        uf = st_uf + (1.0 - phi) * (gu - st_uf)  # eq. (8), zero-order hold
        tau = par[po + P_TAU_ACT]
        if tau > 0.0:
            c = am - gu  # applied g u = gu + c exp(-s/tau) over the step, eq. (A1)
            pa = math.exp(-dt / tau)
            if abs(tau - k) > 1e-6 * k:  # eq. (A3)
                uf += c * tau * (pa - phi) / (tau - k)
            else:  # the limit tau -> k
                uf += c * dt / k * phi
            am = gu + c * pa  # eq. (A2)
        else:
            am = gu
        dh_b = (xb - xbf) / k - uf  # eq. (9)
    else:
        xbf, uf = st_xbf, st_uf
        dh_b = (st_xb - xbf) / k - uf
    b_cpl = par[po + P_B]
    if par[po + P_KNOWN] != 0.0:
        xaf = st_xaf
        fa_hat = 0.0
    else:
        if dt > 0.0:
            xaf = xa - k * (1.0 - phi) * (xa - st_xa) / dt + phi * (st_xaf - st_xa)
            dh_a = (xa - xaf) / k
        else:
            xaf = st_xaf
            dh_a = (st_xa - xaf) / k
        fa_hat = dh_a - b_cpl * xb
    de_a = fa_hat + b_cpl * xb - xad_dot
    # 2. level 1: virtual velocity (backstepping, paper-notes 2.2), barrier, exact-rate sampling
    gdt_max = par[po + P_GDT_MAX]
    gcap = par[po + P_GMAX_A] * h
    if gcap < gdt_max:
        gdt_max = gcap
    r_a = -par[po + P_K_A] * e_a
    c_a = par[po + P_C_A]
    if c_a > 0.0:
        d = clip_frac * (tu_a + tl_a)
        if e_a > tu_a - d or e_a < d - tl_a:  # outside: the barrier is infinite; fastest allowed decay
            clips += 1.0
            r_a = -gdt_max / h * e_a
        else:
            grad = e_a / (tu_a * (tu_a - e_a)) + e_a / (tl_a * (tl_a + e_a))
            r_a -= c_a * grad / (1.0 / (tu_a * tu_a) + 1.0 / (tl_a * tl_a))
    if e_a != 0.0:  # exact rate: decay e_a by exp(-G h) over the held sample, capped
        gdt = -r_a / e_a * h
        if gdt >= 1e-6:
            r_a = -(1.0 - math.exp(-(gdt if gdt < gdt_max else gdt_max))) / h * e_a
    cmd = (xad_dot - fa_hat + r_a) / b_cpl - xbd
    pinned = 0  # +1 / -1: cmd held at the upper / lower edge of the e_b envelope
    rho = par[po + P_RHO]
    if rho >= 0.0:
        w = rho * (tu_b + tl_b)
        lo, hi = w - tl_b, tu_b - w
        if cmd < lo:
            cmd, pinned = lo, -1
        elif cmd > hi:
            cmd, pinned = hi, 1
    # command filter (exact, first-order hold): dcmd -> cmd'
    tau_cmd = par[po + P_TAU_CMD]
    if st_cmdf != st_cmdf:  # nan: first step after reset
        cmdf, dcmd = cmd, 0.0
    elif dt > 0.0:
        fphi = math.exp(-dt / tau_cmd)
        cmdf = cmd - tau_cmd * (1.0 - fphi) * (cmd - st_cmd) / dt + fphi * (st_cmdf - st_cmd)
        dcmd = (cmd - cmdf) / tau_cmd
    else:
        cmd, cmdf = st_cmd, st_cmdf
        dcmd = (cmd - cmdf) / tau_cmd
    xb_ref_dot = xbd_dot + dcmd
    # 3. level 2, eq. (20), barrier on the e_b envelope re-centred on cmd, funnel
    e_s = e_b - cmd
    gdt_max = par[po + P_GDT_MAX]
    gcap = par[po + P_GMAX_B] * h
    if gcap < gdt_max:
        gdt_max = gcap
    r_b = -par[po + P_K_B] * e_s
    fun0 = st[so + X_FUN0]
    c_b = par[po + P_C_B]
    if c_b > 0.0:
        tl2, tu2 = cmd + tl_b, tu_b - cmd
        fun_a = par[po + P_FUN_A]
        if fun_a > 0.0:
            fun_inf = par[po + P_FUN_INF]
            if fun0 != fun0:
                fun0 = _pmax(abs(e_s) + par[po + P_FUN_PAD], fun_inf)
            rho_s = (fun0 - fun_inf) * math.exp(-fun_a * te) + fun_inf
            if pinned > 0 and rho_s < tl2:  # e_b must not lag below a command pinned at the top
                tl2 = rho_s
            elif pinned < 0 and rho_s < tu2:
                tu2 = rho_s
        d = clip_frac * (tu2 + tl2)
        if e_s > tu2 - d or e_s < d - tl2:
            clips += 1.0
            r_b = -gdt_max / h * e_s
        else:
            grad = e_s / (tu2 * (tu2 - e_s)) + e_s / (tl2 * (tl2 + e_s))
            r_b -= c_b * grad / (1.0 / (tu2 * tu2) + 1.0 / (tl2 * tl2))
    if e_s != 0.0:
        gdt = -r_b / e_s * h
        if gdt >= 1e-6:
            r_b = -(1.0 - math.exp(-(gdt if gdt < gdt_max else gdt_max))) / h * e_s
    # feed-forward through the actuator model, eq. (A5): the reference acceleration led by tau
    lead = 0.0
    tau_act = par[po + P_TAU_ACT]
    if tau_act > 0.0 and dt > 0.0 and st_adp == st_adp:
        lead = tau_act * (xbd_dot - st_adp) / dt
        ffmax = par[po + P_FFMAX]
        if lead > ffmax:
            lead = ffmax
        elif lead < -ffmax:
            lead = -ffmax
    u_d = (xb_ref_dot + lead - dh_b + r_b) / g_b  # eq. (20) with G = g_b^-1, and (A5)
    # 4. optimal term, eq. (35)
    u_star = -0.5 * g_b / par[po + P_R] * (st[so + X_W + 1] * e_a + 2.0 * st[so + X_W + 2] * e_s)
    pre[qo + Q_E_A] = e_a
    pre[qo + Q_E_B] = e_b
    pre[qo + Q_E_S] = e_s
    pre[qo + Q_DE_A] = de_a
    pre[qo + Q_XB_REF_DOT] = xb_ref_dot
    pre[qo + Q_DH_B] = dh_b
    pre[qo + Q_U_D] = u_d
    pre[qo + Q_U_STAR] = u_star
    pre[qo + Q_LO_A] = -tl_a
    pre[qo + Q_UP_A] = tu_a
    pre[qo + Q_LO_B] = -tl_b
    pre[qo + Q_UP_B] = tu_b
    pre[qo + Q_XAF] = xaf
    pre[qo + Q_XBF] = xbf
    pre[qo + Q_UF] = uf
    pre[qo + Q_CMD] = cmd
    pre[qo + Q_CMDF] = cmdf
    pre[qo + Q_CLIPS] = clips
    pre[qo + Q_FUN0] = fun0
    pre[qo + Q_AM] = am
    pre[qo + Q_ADP] = xbd_dot if dt > 0.0 else st_adp


@numba.njit(cache=True)
def _barrier(e: float, tl: float, tu: float, clip_frac: float) -> tuple[float, float]:
    """envelope.barrier: b(e) >= 0 with e clipped inside; returns (value, clips)."""
    d = clip_frac * (tu + tl)
    c = 0.0
    if e > tu - d:
        e, c = tu - d, 1.0
    elif e < d - tl:
        e, c = d - tl, 1.0
    return -math.log1p(-e / tu) - math.log1p(e / tl) - e * (1.0 / tu - 1.0 / tl), c


@numba.njit(cache=True)
def _weight_step(
    st: Any,
    so: int,
    p0: float,
    p1: float,
    p2: float,
    psi: float,
    dt_s: float,
    ell: float,
    ups: float,
    par: Any,
    po: int,
) -> None:
    """critic.axis_weight_step, in place on st: the normalised, bounded weight law (36)-(42)."""
    if not dt_s > 0.0:
        return
    inv_m2 = 1.0 / (1.0 + p0 * p0 + p1 * p1 + p2 * p2)  # normalisation 1/m^2 on Phi Phi' and Phi psi
    decay = math.exp(-ell * dt_s)
    gain = (1.0 - decay) / ell * inv_m2
    q0, q1, q2 = gain * p0, gain * p1, gain * p2
    n = so + X_N
    n00 = decay * st[n] + q0 * p0  # eq. (37), exact over the step
    n01 = decay * st[n + 1] + q0 * p1
    n02 = decay * st[n + 2] + q0 * p2
    n11 = decay * st[n + 3] + q1 * p1
    n12 = decay * st[n + 4] + q1 * p2
    n22 = decay * st[n + 5] + q2 * p2
    s = so + X_S
    s0 = decay * st[s] + q0 * psi
    s1 = decay * st[s + 1] + q1 * psi
    s2 = decay * st[s + 2] + q2 * psi
    w = so + X_W
    w0, w1, w2 = st[w], st[w + 1], st[w + 2]
    h = ups * _pmin(dt_s, ell / ups)  # keep h Ups lambda_max(N) < 1
    P0 = n00 * w0 + n01 * w1 + n02 * w2 + s0  # eq. (38)
    P1 = n01 * w0 + n11 * w1 + n12 * w2 + s1
    P2 = n02 * w0 + n12 * w1 + n22 * w2 + s2
    lo, hi = po + P_W_LO, po + P_W_HI
    st[w] = _pmin(_pmax(w0 - h * P0, par[lo]), par[hi])  # eq. (42) + projection onto the box
    st[w + 1] = _pmin(_pmax(w1 - h * P1, par[lo + 1]), par[hi + 1])
    st[w + 2] = _pmin(_pmax(w2 - h * P2, par[lo + 2]), par[hi + 2])
    st[n], st[n + 1], st[n + 2], st[n + 3], st[n + 4], st[n + 5] = n00, n01, n02, n11, n12, n22
    st[s], st[s + 1], st[s + 2] = s0, s1, s2


@numba.njit(cache=True)
def _post(
    par: Any,
    po: int,
    st: Any,
    so: int,
    pre: Any,
    qo: int,
    dt: float,
    xa: float,
    xb: float,
    u_applied: float,
    g_b: float,
    learn: bool,
) -> float:
    """controller.axis_post: critic update with the applied input, in place on st; returns psi."""
    gu = g_b * u_applied
    e_a, e_s, u_star = pre[qo + Q_E_A], pre[qo + Q_E_S], pre[qo + Q_U_STAR]
    psi = par[po + P_Q_A] * e_a * e_a + par[po + P_Q_S] * e_s * e_s + par[po + P_R] * u_star * u_star
    clips = pre[qo + Q_CLIPS]
    qc = par[po + P_QC]
    if qc > 0.0:  # two-sided barrier b >= 0 in place of r_c (24) (paper-notes 3)
        clip_frac = par[po + P_CLIP]
        b, c = _barrier(e_a, -pre[qo + Q_LO_A], pre[qo + Q_UP_A], clip_frac)
        clips += c
        bb, c = _barrier(pre[qo + Q_E_B], -pre[qo + Q_LO_B], pre[qo + Q_UP_B], clip_frac)
        clips += c
        b += bb
        psi += qc * b  # eq. (22)-(23) with the barrier cost
    full = dt > 0.0 or st[so + X_CMDF] != st[so + X_CMDF]  # else hold: keep the sample the filters describe
    if learn and 0.0 < dt <= par[po + P_LEARN_DT_MAX]:
        tau = par[po + P_TAU_ACT]  # the modelled applied g u, averaged over the coming step, eq. (A4)
        ga = gu + (pre[qo + Q_AM] - gu) * tau / dt * -math.expm1(-dt / tau) if tau > 0.0 else gu
        de_s = pre[qo + Q_DH_B] + ga - pre[qo + Q_XB_REF_DOT]  # estimated e_s'
        de_a = pre[qo + Q_DE_A]
        # Phi = dsigma e', sigma = [e_a^2, e_a e_s, e_s^2], eq. (36)
        _weight_step(
            st,
            so,
            2.0 * e_a * de_a,
            de_a * e_s + e_a * de_s,
            2.0 * e_s * de_s,
            psi,
            dt,
            par[po + P_ELL],
            par[po + P_UPS],
            par,
            po,
        )
    if full:
        st[so + X_XA] = xa
        st[so + X_XB] = xb
        st[so + X_XAF] = pre[qo + Q_XAF]
        st[so + X_XBF] = pre[qo + Q_XBF]
        st[so + X_UF] = pre[qo + Q_UF]
        st[so + X_AM] = pre[qo + Q_AM]
        st[so + X_ADP] = pre[qo + Q_ADP]
    st[so + X_GU] = gu
    st[so + X_CMD] = pre[qo + Q_CMD]
    st[so + X_CMDF] = pre[qo + Q_CMDF]
    st[so + X_CLIPS] = clips
    st[so + X_FUN0] = pre[qo + Q_FUN0]
    return psi


@numba.njit(cache=True)
def _limit_accel(ax: float, ay: float, az: float, par: Any) -> tuple[float, float, float, bool]:
    """controller.limit_accel: PX4's tilt and thrust limits (PositionControl::_accelerationControl)."""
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
    collective = _pmin((az * th / g - th) / bzz, -par[L_THR_MIN])
    tx, ty, tz = bzx * collective, bzy * collective, bzz * collective
    # prioritise vertical thrust while keeping a horizontal margin (MPC_THR_XY_MARG)
    thr_max = par[L_THR_MAX]
    txy = math.hypot(tx, ty)
    alloc = _pmin(txy, par[L_XY_MARG])
    tz = _pmax(tz, -math.sqrt(_pmax(thr_max * thr_max - alloc * alloc, 0.0)))
    txy_max = math.sqrt(_pmax(thr_max * thr_max - tz * tz, 0.0))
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


@numba.njit(cache=True)
def _sym3_lambda_min(st: Any, n: int) -> float:
    """critic.sym3_lambda_min: smallest eigenvalue of the symmetric 3x3 N at st[n:n+6] (closed form)."""
    a, b, c, d, e, f = st[n], st[n + 1], st[n + 2], st[n + 3], st[n + 4], st[n + 5]
    p1 = b * b + c * c + e * e
    q = (a + d + f) / 3.0
    if p1 <= 1e-300:
        return _pmin(_pmin(a, d), f)
    aq, dq, fq = a - q, d - q, f - q
    p2 = aq * aq + dq * dq + fq * fq + 2.0 * p1
    if p2 <= 0.0:
        return q
    p = math.sqrt(p2 / 6.0)
    det = aq * (dq * fq - e * e) - b * (b * fq - e * c) + c * (b * e - dq * c)
    r = det / (2.0 * p * p * p)
    r = -1.0 if r < -1.0 else (1.0 if r > 1.0 else r)
    return q + 2.0 * p * math.cos(math.acos(r) / 3.0 + _TWO_PI_3)


@numba.njit(cache=True)
def _reset_axes(st: Any, t: float, p: Any, v: Any) -> None:
    """controller.axis_reset for the three axes, and the clock (ChainPositionController.reset)."""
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


def _chain_step(
    t: float, p: Any, v: Any, pd: Any, vd: Any, ad: Any, par: Any, st: Any, out: Any
) -> tuple[int, float, float, int, float, bool]:
    """One ppc / wppc step of the quadrotor (ChainPositionController.step); see the module docstring."""
    if p.size != 3 or v.size != 3 or pd.size != 3 or vd.size != 3 or ad.size != 3:
        return STEP_BAD_SHAPE, math.nan, math.nan, 0, math.nan, False
    total = t + (p[0] + p[1] + p[2]) + (v[0] + v[1] + v[2]) + (pd[0] + pd[1] + pd[2])
    total = total + (vd[0] + vd[1] + vd[2]) + (ad[0] + ad[1] + ad[2])
    if not math.isfinite(total):  # one sum: NaN and inf propagate into it
        return STEP_NONFINITE, math.nan, math.nan, 0, math.nan, False
    code = STEP_OK
    if st[S_TPREV] != st[S_TPREV]:
        _reset_axes(st, t, p, v)
        code = STEP_RESET
    dt = t - st[S_TPREV]
    t_env = t - st[S_T0]
    pre = out[NOUT:]  # scratch after the outputs
    for i in range(3):  # quadrotor chain: x_a = p, x_b = v, p_d' = v_d, g_b = 1
        _pre(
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
        a0, a1, a2, sat = _limit_accel(raw0, raw1, raw2, par)
    else:
        a0, a1, a2, sat = raw0, raw1, raw2, False
    learn = not sat  # anti-windup: no learning on saturated steps
    cost = 0.0
    cost += _post(par, PAX, st, SAX, pre, 0, dt, p[0], v[0], a0, 1.0, learn)
    cost += _post(par, PAX + NPA, st, SAX + NST, pre, NPRE, dt, p[1], v[1], a1, 1.0, learn)
    cost += _post(par, PAX + 2 * NPA, st, SAX + 2 * NST, pre, 2 * NPRE, dt, p[2], v[2], a2, 1.0, learn)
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
        li = _sym3_lambda_min(st, so + X_N)  # lambda_min(N), the excitation measure of eq. (44)
        lam = li if i == 0 else _pmin(lam, li)
        clips += int(st[so + X_CLIPS])
    return code, m, lam, clips, cost, sat


_VEC = types.Array(types.float64, 1, "C")
_RESULT = types.Tuple((types.int64, types.float64, types.float64, types.int64, types.float64, types.boolean))
STEP_SIGNATURE = _RESULT(types.float64, _VEC, _VEC, _VEC, _VEC, _VEC, _VEC, _VEC, _VEC)
OUT_SIZE = NOUT + 3 * NPRE  # the out buffer the step needs: outputs, then the scratch of the three axes


@functools.cache
def step_kernel() -> Callable[..., tuple[int, float, float, int, float, bool]]:
    """The compiled 3-axis step for STEP_SIGNATURE (compiled, or loaded from numba's cache, on first call):
    kernel(t_s, p, v, p_d, v_d, a_d, par, st, out) -> (STEP_* code, margin, lambda_min_N, clip_count,
    cost_rate, saturated); every array float64, C-contiguous, 1-d, out of length OUT_SIZE."""
    return numba.njit(STEP_SIGNATURE, cache=True)(_chain_step)


# --- pid: the PX4-style cascade (baselines.pid_step, PidPositionController.step) -------------------------
# par: the limits block (L_*), then one block at PAX (D_*); st: S_T0, S_TPREV, then one block at SAX (Y_*);
# out: the chain's O_* layout (u_star and delta_hat zero, no weights).
D_KP = 0  # (3,) MPC_XY_P, MPC_XY_P, MPC_Z_P
D_KVP = 3  # (3,) MPC_*_VEL_P_ACC
D_KVI = 6  # (3,) MPC_*_VEL_I_ACC
D_KVD = 9  # (3,) MPC_*_VEL_D_ACC
D_XY_VEL_MAX = 12
D_Z_VEL_UP = 13
D_Z_VEL_DN = 14
D_VDOT_TAU = 15  # vel_dot_filter_s
D_G = 16  # g_mps2 (bound on the vertical integrator)
D_ENV = 17  # 6 envelopes (px, py, pz, vx, vy, vz) of 5 values: l_low, l_up, th0, thinf, a
NPD = D_ENV + 30
Y_VEL_INT = 0  # (3,) velocity integrator, m/s^2
Y_V_PREV = 3  # (3,)
Y_VF = 6  # (3,) filter state of the velocity-derivative estimate
Y_VEL_DOT = 9  # (3,)
NSY = 12


def _pid_step(
    t: float, p: Any, v: Any, pd: Any, vd: Any, ad: Any, par: Any, st: Any, out: Any
) -> tuple[int, float, float, int, float, bool]:
    """One pid step; returns (STEP_* code, margin, nan, 0, nan, saturated). The cost rate e'e is left to
    the wrapper (numpy's dot, whose rounding the reference has: J_own stays the same to the last digit)."""
    if p.size != 3 or v.size != 3 or pd.size != 3 or vd.size != 3 or ad.size != 3:
        return STEP_BAD_SHAPE, math.nan, math.nan, 0, math.nan, False
    r = pd[0] + pd[1] + pd[2] + vd[0] + vd[1] + vd[2] + ad[0] + ad[1] + ad[2]
    if not math.isfinite(t + (p[0] + p[1] + p[2]) + (v[0] + v[1] + v[2]) + r):  # controller.finite_inputs
        return STEP_NONFINITE, math.nan, math.nan, 0, math.nan, False
    q, y = PAX, SAX
    code = STEP_OK
    if st[S_TPREV] != st[S_TPREV]:  # baselines.pid_reset
        st[S_T0] = t
        st[S_TPREV] = t
        for i in range(3):
            st[y + Y_VEL_INT + i] = 0.0
            st[y + Y_V_PREV + i] = v[i]
            st[y + Y_VF + i] = v[i]
            st[y + Y_VEL_DOT + i] = 0.0
        code = STEP_RESET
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
        s2 = _pmin(_pmax(s2, -par[q + D_Z_VEL_UP]), par[q + D_Z_VEL_DN])
    ve0, ve1, ve2 = s0 - v[0], s1 - v[1], s2 - v[2]
    if dt > 0.0:  # filtered derivative of v (exact first-order filter, first-order hold)
        tau = par[q + D_VDOT_TAU]
        phi = math.exp(-dt / tau)
        for i in range(3):
            vp, vf = st[y + Y_V_PREV + i], st[y + Y_VF + i]
            vf = v[i] - tau * (1.0 - phi) * (v[i] - vp) / dt + phi * (vf - vp)
            st[y + Y_VF + i] = vf
            st[y + Y_VEL_DOT + i] = (v[i] - vf) / tau
            st[y + Y_V_PREV + i] = v[i]
    # acc = a_d + P_v (vel_sp - v) + vel_int - D_v vel_dot
    kvp, kvd, vi, vdot = q + D_KVP, q + D_KVD, y + Y_VEL_INT, y + Y_VEL_DOT
    raw0 = ad[0] + par[kvp] * ve0 + st[vi] - par[kvd] * st[vdot]
    raw1 = ad[1] + par[kvp + 1] * ve1 + st[vi + 1] - par[kvd + 1] * st[vdot + 1]
    raw2 = ad[2] + par[kvp + 2] * ve2 + st[vi + 2] - par[kvd + 2] * st[vdot + 2]
    if limits:
        a0, a1, a2, sat = _limit_accel(raw0, raw1, raw2, par)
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
        st[vi + 2] = _pmax(_pmin(st[vi + 2] + par[kvi + 2] * ei2 * dt, g), -g)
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
        mi = _pmin(e - lo, up - e) / (up - lo)
        m = _pmin(m, mi) if c else mi
    return code, m, math.nan, 0, math.nan, sat


@functools.cache
def pid_kernel() -> Callable[..., tuple[int, float, float, int, float, bool]]:
    """The compiled pid step, same signature and return as step_kernel (out of length NOUT)."""
    return numba.njit(STEP_SIGNATURE, cache=True)(_pid_step)


@numba.njit(cache=True)
def axis_pre_flown(
    par: Any,
    po: int,
    st: Any,
    so: int,
    pre: Any,
    t_env: float,
    dt: float,
    xa: float,
    xb: float,
    xad: float,
    xad_dot: float,
    xbd: float,
    xbd_dot: float,
    g_b: float,
) -> None:
    """The flown axis_pre of one axis: writes the AxisPre fields into pre[0:NPRE]."""
    _pre(par, po, st, so, pre, 0, t_env, dt, xa, xb, xad, xad_dot, xbd, xbd_dot, g_b)


@numba.njit(cache=True)
def axis_post_flown(
    par: Any,
    po: int,
    st: Any,
    so: int,
    pre: Any,
    dt: float,
    xa: float,
    xb: float,
    u_applied: float,
    g_b: float,
    learn: bool,
) -> float:
    """The flown axis_post of one axis: updates st[so:so+NST] in place, returns psi."""
    return _post(par, po, st, so, pre, 0, dt, xa, xb, u_applied, g_b, learn)


@numba.njit(cache=True)
def limit_accel_flown(ax: float, ay: float, az: float, par: Any) -> tuple[float, float, float, bool]:
    """The flown limit_accel (par: a controller-level block, L_*)."""
    return _limit_accel(ax, ay, az, par)


@numba.njit(cache=True)
def sym3_lambda_min_flown(n6: Any) -> float:
    """The flown sym3_lambda_min of N = n6[0:6]."""
    return _sym3_lambda_min(n6, 0)
