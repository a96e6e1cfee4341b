"""One axis of the corrected chain controller (ppc / wppc), in place on the layout's arrays (numba, pure).

``axis_pre`` is steps 1-4 of docs/controller.md up to u = u_d + u* (before limiting); ``axis_post`` is the
critic update with the applied input. The chain step (chain_step.py) runs them for the three quadrotor axes;
Example 1 (offboard/paper.py) runs one axis through chain.ChainAxis.
"""

from __future__ import annotations

import math
from typing import Any

from offboard.control.kernel._jit import jit
from offboard.control.kernel.common import barrier, foh, pmax, pmin, zoh
from offboard.control.kernel.layout import (
    P_B,
    P_C_A,
    P_C_B,
    P_CLIP,
    P_DT_NOM,
    P_EA_A,
    P_EA_LLOW,
    P_EA_LUP,
    P_EA_TH0,
    P_EA_THINF,
    P_EB_A,
    P_EB_LLOW,
    P_EB_LUP,
    P_EB_TH0,
    P_EB_THINF,
    P_ELL,
    P_FFMAX,
    P_FUN_A,
    P_FUN_INF,
    P_FUN_PAD,
    P_GDT_MAX,
    P_GMAX_A,
    P_GMAX_B,
    P_K_A,
    P_K_B,
    P_K_USDE,
    P_KNOWN,
    P_LEARN_DT_MAX,
    P_Q_A,
    P_Q_S,
    P_QC,
    P_R,
    P_RHO,
    P_TAU_ACT,
    P_TAU_CMD,
    P_UPS,
    P_W_HI,
    P_W_LO,
    Q_ADP,
    Q_AM,
    Q_CLIPS,
    Q_CMD,
    Q_CMDF,
    Q_DE_A,
    Q_DH_B,
    Q_E_A,
    Q_E_B,
    Q_E_S,
    Q_FUN0,
    Q_LO_A,
    Q_LO_B,
    Q_U_D,
    Q_U_STAR,
    Q_UF,
    Q_UP_A,
    Q_UP_B,
    Q_XAF,
    Q_XB_REF_DOT,
    Q_XBF,
    X_ADP,
    X_AM,
    X_CLIPS,
    X_CMD,
    X_CMDF,
    X_FUN0,
    X_GU,
    X_N,
    X_S,
    X_UF,
    X_W,
    X_XA,
    X_XAF,
    X_XB,
    X_XBF,
)


@jit
def envelope_half_widths(par: Any, po: int, te: float) -> tuple[float, float, float, float]:
    """(th_l,a, th_u,a, th_l,b, th_u,b) at envelope time te: eq. (3) on theta(t) of eq. (4)-(5)."""
    th0, thinf = par[po + P_EA_TH0], par[po + P_EA_THINF]
    th_a = (th0 - thinf) * math.exp(-par[po + P_EA_A] * te) + thinf  # eq. (4)-(5)
    th0, thinf = par[po + P_EB_TH0], par[po + P_EB_THINF]
    th_b = (th0 - thinf) * math.exp(-par[po + P_EB_A] * te) + thinf
    tl_a, tu_a = par[po + P_EA_LLOW] * th_a, par[po + P_EA_LUP] * th_a  # eq. (3)
    tl_b, tu_b = par[po + P_EB_LLOW] * th_b, par[po + P_EB_LUP] * th_b
    return tl_a, tu_a, tl_b, tu_b


@jit
def actuator_model(
    par: Any, po: int, am: float, gu: float, uf: float, k: float, dt: float, phi: float
) -> tuple[float, float]:
    """The USDE's filtered input with the applied g u lagging the command, eq. (A1)-(A3): (uf, am) with
    am the modelled applied g u at the new sample (= gu when there is no actuator lag)."""
    tau = par[po + P_TAU_ACT]
    if not tau > 0.0:
        return uf, gu
    c = am - gu  # applied g u = gu + c exp(-s/tau) over the step, eq. (A1)
    pa = math.exp(-dt / tau)
    if abs(tau - k) > 1e-6 * k:  # eq. (A3)
        uf += c * tau * (pa - phi) / (tau - k)
    else:  # the limit tau -> k
        uf += c * dt / k * phi
    return uf, gu + c * pa  # eq. (A2)


@jit
def usde_b(
    par: Any, po: int, st: Any, so: int, xb: float, k: float, dt: float, phi: float
) -> tuple[float, float, float, float]:
    """Row b's USDE, eq. (7)-(9), exactly discretised, with the actuator model: (xbf, uf, delta_hat_b, am).
    dt <= 0 holds the filters (they still describe the last sample)."""
    st_xb, st_xbf, st_uf = st[so + X_XB], st[so + X_XBF], st[so + X_UF]
    if not dt > 0.0:
        return st_xbf, st_uf, (st_xb - st_xbf) / k - st_uf, st[so + X_AM]
    xbf = foh(xb, st_xb, st_xbf, k, phi, dt)  # eq. (7), first-order hold
    gu = st[so + X_GU]
    uf = zoh(st_uf, gu, phi)  # eq. (8), zero-order hold
    uf, am = actuator_model(par, po, st[so + X_AM], gu, uf, k, dt, phi)
    return xbf, uf, (xb - xbf) / k - uf, am  # eq. (9)


@jit
def usde_a(
    par: Any, po: int, st: Any, so: int, xa: float, xb: float, k: float, dt: float, phi: float
) -> tuple[float, float]:
    """Row a's USDE, eq. (7) and (9) with no input: (xaf, f_a_hat); f_a_hat = delta_hat_a - B x_b, and
    (st's xaf, 0) for a known chain (f_a = 0)."""
    st_xa, st_xaf = st[so + X_XA], st[so + X_XAF]
    if par[po + P_KNOWN] != 0.0:
        return st_xaf, 0.0
    if dt > 0.0:
        xaf = foh(xa, st_xa, st_xaf, k, phi, dt)
        dh_a = (xa - xaf) / k
    else:
        xaf = st_xaf
        dh_a = (st_xa - xaf) / k
    return xaf, dh_a - par[po + P_B] * xb


@jit
def level_feedback(
    e: float, tl: float, tu: float, k: float, c: float, gdt_max: float, clip_frac: float, h: float
) -> tuple[float, float, float]:
    """One backstepping level's sampled rate r = -K e - c beta(e) (docs/controller.md steps 2-3): (r,
    clipped, G) with G the secant gain applied. beta is the barrier gradient normalised to slope 1 at 0;
    outside the envelope (clipped = 1) the rate is the fastest decay allowed, gdt_max per sample. Applied
    as the exact rate -(1 - exp(-G h)) e / h of a held sample, G h capped at gdt_max."""
    r = -k * e
    clipped = 0.0
    if c > 0.0:
        d = clip_frac * (tu + tl)
        if e > tu - d or e < d - tl:  # outside: the barrier is infinite; fastest allowed decay
            clipped = 1.0
            r = -gdt_max / h * e
        else:
            grad = e / (tu * (tu - e)) + e / (tl * (tl + e))
            r -= c * grad / (1.0 / (tu * tu) + 1.0 / (tl * tl))
    g_used = k  # the secant gain the level applies (before the exact-rate map), 1/s
    if e != 0.0:  # exact rate: decay e by exp(-G h) over the held sample, capped
        gdt = -r / e * h
        if gdt >= 1e-6:
            gdt = gdt if gdt < gdt_max else gdt_max
            g_used = gdt / h
            r = -(1.0 - math.exp(-gdt)) / h * e
    return r, clipped, g_used


@jit
def virtual_command(
    par: Any, po: int, r_a: float, fa_hat: float, xad_dot: float, xbd: float, tl_b: float, tu_b: float
) -> tuple[float, int]:
    """Level 1's command to row b, cmd = (x_ad' - f_a_hat + r_a) / B - x_bd (docs/controller.md step 2),
    clipped rho of the e_b envelope's width inside its edges (ppc): (cmd, pinned), pinned +1 / -1 when
    held at the upper / lower edge."""
    cmd = (xad_dot - fa_hat + r_a) / par[po + P_B] - xbd
    rho = par[po + P_RHO]
    if rho >= 0.0:
        w = rho * (tu_b + tl_b)
        lo, hi = w - tl_b, tu_b - w
        if cmd < lo:
            return lo, -1
        if cmd > hi:
            return hi, 1
    return cmd, 0


@jit
def command_filter(
    tau_cmd: float, st_cmd: float, st_cmdf: float, cmd: float, dt: float
) -> tuple[float, float, float]:
    """The exact first-order command filter (first-order hold), tau cmd_f' + cmd_f = cmd: (cmd, cmd_f,
    cmd'). Its first step after reset (st_cmdf nan) starts at cmd; dt <= 0 holds the last command."""
    if st_cmdf != st_cmdf:  # nan: first step after reset
        return cmd, cmd, 0.0
    if dt > 0.0:
        cmdf = foh(cmd, st_cmd, st_cmdf, tau_cmd, math.exp(-dt / tau_cmd), dt)
        return cmd, cmdf, (cmd - cmdf) / tau_cmd
    return st_cmd, st_cmdf, (st_cmd - st_cmdf) / tau_cmd


@jit
def funnel(
    par: Any, po: int, fun0: float, e_s: float, te: float, pinned: int, tl2: float, tu2: float
) -> tuple[float, float, float]:
    """The funnel on e_s while cmd is pinned at an edge (docs/controller.md step 3): |e_s| < rho_s(t) =
    (rho_s0 - rho_inf) exp(-a t) + rho_inf on the trailing side only. Returns (tl2, tu2, rho_s0)."""
    fun_a = par[po + P_FUN_A]
    if not fun_a > 0.0:
        return tl2, tu2, fun0
    fun_inf = par[po + P_FUN_INF]
    if fun0 != fun0:
        fun0 = pmax(abs(e_s) + par[po + P_FUN_PAD], fun_inf)
    rho_s = (fun0 - fun_inf) * math.exp(-fun_a * te) + fun_inf
    if pinned > 0 and rho_s < tl2:  # e_b must not lag below a command pinned at the top
        tl2 = rho_s
    elif pinned < 0 and rho_s < tu2:
        tu2 = rho_s
    return tl2, tu2, fun0


@jit
def feed_forward_lead(par: Any, po: int, xbd_dot: float, st_adp: float, dt: float) -> float:
    """The reference acceleration led by the actuator's tau through the actuator model, eq. (A5), clamped
    at P_FFMAX; 0 without an actuator lag, on a held sample or before a previous x_bd'."""
    tau_act = par[po + P_TAU_ACT]
    if not (tau_act > 0.0 and dt > 0.0 and st_adp == st_adp):
        return 0.0
    lead = tau_act * (xbd_dot - st_adp) / dt
    ffmax = par[po + P_FFMAX]
    if lead > ffmax:
        return ffmax
    if lead < -ffmax:
        return -ffmax
    return lead


@jit
def optimal_term(
    par: Any,
    po: int,
    st: Any,
    so: int,
    e_a: float,
    e_s: float,
    g_b: float,
    room_a: float,
    room_b: float,
    g_b_used: float,
) -> float:
    """The critic's policy, eq. (35): g_b u* = -(c1 e_a + c2 e_s). Under a gain ceiling (P_GMAX finite,
    ppc) it uses only the room the barrier leaves below it, (G7): c2 <= room_b = gcap_b - G_b,
    |c1| <= G_b room_a, room_a = gcap_a - G_a, with G_a, G_b the secant gains the levels applied."""
    w1, w2 = st[so + X_W + 1], st[so + X_W + 2]
    u_star = -0.5 * g_b / par[po + P_R] * (w1 * e_a + 2.0 * w2 * e_s)
    if par[po + P_GMAX_A] < math.inf or par[po + P_GMAX_B] < math.inf:
        gg = g_b * g_b / par[po + P_R]
        c1, c2 = 0.5 * gg * w1, gg * w2
        room = pmax(room_b, 0.0)
        c2c = pmin(pmax(c2, -room), room)
        room = pmax(room_a, 0.0) * g_b_used
        c1c = pmin(pmax(c1, -room), room)
        if c1c != c1 or c2c != c2:
            u_star = -(c1c * e_a + c2c * e_s) / g_b
    return u_star


@jit
def axis_pre(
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
    """Steps 1-4 of docs/controller.md up to u = u_d + u* (before limiting): writes pre[qo : qo + NPRE]."""
    te = t_env if t_env > 0.0 else 0.0
    tl_a, tu_a, tl_b, tu_b = envelope_half_widths(par, po, te)
    e_a, e_b = xa - xad, xb - xbd
    clip_frac = par[po + P_CLIP]
    k = par[po + P_K_USDE]
    h = dt if dt > 0.0 else par[po + P_DT_NOM]
    # 1. USDE, eq. (7)-(9), exact discretisation, with the actuator model (A1)-(A3)
    phi = math.exp(-dt / k) if dt > 0.0 else 1.0
    xbf, uf, dh_b, am = usde_b(par, po, st, so, xb, k, dt, phi)
    xaf, fa_hat = usde_a(par, po, st, so, xa, xb, k, dt, phi)
    de_a = fa_hat + par[po + P_B] * xb - xad_dot
    # 2. level 1: virtual velocity (backstepping, docs/method.md §2.2), barrier, exact-rate sampling
    gdt_a = pmin(par[po + P_GDT_MAX], par[po + P_GMAX_A] * h)  # per-sample cap or gain ceiling
    k_a, c_a = par[po + P_K_A], par[po + P_C_A]
    r_a, clip_a, g_a_used = level_feedback(e_a, tl_a, tu_a, k_a, c_a, gdt_a, clip_frac, h)
    cmd, pinned = virtual_command(par, po, r_a, fa_hat, xad_dot, xbd, tl_b, tu_b)
    cmd, cmdf, dcmd = command_filter(par[po + P_TAU_CMD], st[so + X_CMD], st[so + X_CMDF], cmd, dt)
    xb_ref_dot = xbd_dot + dcmd
    # 3. level 2, eq. (20), barrier on the e_b envelope re-centred on cmd, funnel
    e_s = e_b - cmd
    gdt_b = pmin(par[po + P_GDT_MAX], par[po + P_GMAX_B] * h)
    c_b = par[po + P_C_B]
    tl2, tu2, fun0 = cmd + tl_b, tu_b - cmd, st[so + X_FUN0]
    if c_b > 0.0:
        tl2, tu2, fun0 = funnel(par, po, fun0, e_s, te, pinned, tl2, tu2)
    r_b, clip_b, g_b_used = level_feedback(e_s, tl2, tu2, par[po + P_K_B], c_b, gdt_b, clip_frac, h)
    lead = feed_forward_lead(par, po, xbd_dot, st[so + X_ADP], dt)
    u_d = (xb_ref_dot + lead - dh_b + r_b) / g_b  # eq. (20) with G = g_b^-1, and (A5)
    # 4. optimal term, eq. (35), within the room the barrier leaves below the gain ceiling (G7)
    room_a, room_b = gdt_a / h - g_a_used, gdt_b / h - g_b_used  # below gcap = gdt / h
    u_star = optimal_term(par, po, st, so, e_a, e_s, g_b, room_a, room_b, g_b_used)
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
    pre[qo + Q_CLIPS] = st[so + X_CLIPS] + clip_a + clip_b
    pre[qo + Q_FUN0] = fun0
    pre[qo + Q_AM] = am
    pre[qo + Q_ADP] = xbd_dot if dt > 0.0 else st[so + X_ADP]


@jit
def weight_step(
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
    """The normalised, bounded weight law (36)-(42) (critic.py, docs/method.md §2.5), in place on st."""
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
    h = ups * pmin(dt_s, ell / ups)  # keep h Ups lambda_max(N) < 1
    P0 = n00 * w0 + n01 * w1 + n02 * w2 + s0  # eq. (38)
    P1 = n01 * w0 + n11 * w1 + n12 * w2 + s1
    P2 = n02 * w0 + n12 * w1 + n22 * w2 + s2
    lo, hi = po + P_W_LO, po + P_W_HI
    st[w] = pmin(pmax(w0 - h * P0, par[lo]), par[hi])  # eq. (42) + projection onto the box
    st[w + 1] = pmin(pmax(w1 - h * P1, par[lo + 1]), par[hi + 1])
    st[w + 2] = pmin(pmax(w2 - h * P2, par[lo + 2]), par[hi + 2])
    st[n], st[n + 1], st[n + 2], st[n + 3], st[n + 4], st[n + 5] = n00, n01, n02, n11, n12, n22
    st[s], st[s + 1], st[s + 2] = s0, s1, s2


@jit
def axis_post(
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
    """The critic update with the applied input, in place on st; returns psi."""
    gu = g_b * u_applied
    e_a, e_s, u_star = pre[qo + Q_E_A], pre[qo + Q_E_S], pre[qo + Q_U_STAR]
    psi = par[po + P_Q_A] * e_a * e_a + par[po + P_Q_S] * e_s * e_s + par[po + P_R] * u_star * u_star
    clips = pre[qo + Q_CLIPS]
    qc = par[po + P_QC]
    if qc > 0.0:  # two-sided barrier b >= 0 in place of r_c (24) (docs/method.md §3)
        clip_frac = par[po + P_CLIP]
        b, c = barrier(e_a, -pre[qo + Q_LO_A], pre[qo + Q_UP_A], clip_frac)
        clips += c
        bb, c = barrier(pre[qo + Q_E_B], -pre[qo + Q_LO_B], pre[qo + Q_UP_B], clip_frac)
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
        weight_step(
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
