"""The gain ceiling of the barrier feedback, from the vehicle's lag, dead time and the control period (pure).

The barrier terms of ppc (kernel/axis.py, steps 2-3 of docs/controller.md) raise each backstepping level's
secant gain G without bound as an error nears its envelope. On a vehicle that answers an acceleration
setpoint with a lag tau and a dead time T_d, a loop gain that is too high has no phase left and the loop
goes unstable; so the barrier may raise G only up to a ceiling that follows from the vehicle. The
derivation, with its equations (G1)-(G7), is in docs/controller.md, "The gain ceiling". In short: one
axis, linearised, with the controller's own structure (backstepping levels G_a, G_b, command filter,
USDE with its actuator model), sampled exactly at the control period, has the loop gain (G3) at the
vehicle's input; the ceiling (G5) is the largest
common factor lam >= 1 on the nominal gains (K_a, K_b) such that for every pair of secant gains in the box
[K_a, lam K_a] x [K_b, lam K_b] the closed loop is stable and keeps the stated margins (PHASE_MARGIN_DEG,
DELAY_MARGIN_FACTOR).

control/feasibility.py uses the same loop (continuous form (G6)) to judge whether an envelope can be kept
under a disturbance (``offboard check``).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

# The stated margins: every pair of gains the barrier may reach leaves the loop stable with an added delay
# of at least DELAY_MARGIN_FACTOR times the loop's own delay T = T_d + h/2 (1.0: the vehicle's delay may
# double) and with at least PHASE_MARGIN_DEG of phase margin (a sensitivity peak of at most ~2).
DELAY_MARGIN_FACTOR = 1.0
PHASE_MARGIN_DEG = 30.0
LAM_MAX = 1000.0  # the search's upper end for the gain factor
_BOX_STEPS = 2  # the box [K, lam K]^2 is checked on a (_BOX_STEPS + 1)^2 grid
_N_FREQ = 600  # frequency points of the margin sweep (log-spaced up to the Nyquist frequency)


class AxisLoop(NamedTuple):
    """One axis of the linearised loop: the vehicle and the controller's fixed parts (s or 1/s)."""

    tau_s: float  # vehicle lag: applied acceleration = e^{-s T_d} / (tau s + 1) * setpoint, (G1)
    dead_s: float  # vehicle dead time T_d
    h_s: float  # control period (zero-order hold: h/2 of delay)
    k_usde_s: float  # USDE filter constant k, eq. (7)
    tau_model_s: float  # the controller's actuator model tau_m, (A1)
    tau_cmd_s: float  # command filter of the virtual velocity

    @property
    def delay_s(self) -> float:
        """Total delay T = T_d + h/2 of (G1)."""
        return self.dead_s + 0.5 * self.h_s


class Ceiling(NamedTuple):
    """The result: gain caps of the two levels, the factor, and the loop's margins at the box's worst."""

    gmax_a: float  # 1/s
    gmax_b: float  # 1/s
    lam: float  # gmax = lam * K; 1.0: the nominal gains leave no room (or lack the margin themselves)
    phase_margin_deg: float  # smallest over the box at lam
    delay_margin_s: float  # smallest over the box at lam
    nominal_ok: bool  # the nominal gains alone are stable with the margin


def _hold_matrices(a: np.ndarray, b: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Phi = e^{A t} and Gamma = integral_0^t e^{A s} ds B (exact zero-order hold over t)."""
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a * t
    m[:n, n] = b * t
    e = _expm(m)
    return e[:n, :n], e[:n, n]


def _expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with a Taylor series (small, well-scaled matrices)."""
    norm = float(np.max(np.sum(np.abs(m), axis=1)))
    sq = max(0, math.ceil(math.log2(norm)) + 1) if norm > 0.5 else 0
    a = m / (2.0**sq)
    out = np.eye(m.shape[0])
    term = np.eye(m.shape[0])
    for i in range(1, 16):
        term = term @ a / i
        out = out + term
    for _ in range(sq):
        out = out @ out
    return out


def sampled_loop(
    loop: AxisLoop, g_a: float, g_b: float, extra_delay_s: float = 0.0
) -> tuple[np.ndarray, ...]:
    """(G2)-(G3): the sampled loop of one axis, the controller step of kernel/axis.py linearised at the
    secant gains (g_a, g_b) and the vehicle (G1) discretised exactly over the hold. Returns (A, B, C) of
    the loop opened at the vehicle's input: z+ = A z + B w, u = C z; closed, w = u (z+ = (A + B C) z)."""
    h, k, tm, tc, tau = loop.h_s, loop.k_usde_s, loop.tau_model_s, loop.tau_cmd_s, loop.tau_s
    dead = loop.dead_s + extra_delay_s
    n_d = math.floor(dead / h + 1e-9)
    frac = dead / h - n_d
    if frac < 1e-9:
        frac = 0.0
    # plant: e_p' = e_v, e_v' = a, a' = (u - a) / tau  (tau = 0: e_v' = u)
    if tau > 0.0:
        ap = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0 / tau]])
        bp = np.array([0.0, 0.0, 1.0 / tau])
    else:
        ap = np.array([[0.0, 1.0], [0.0, 0.0]])
        bp = np.array([0.0, 1.0])
    nx = ap.shape[0]
    phi_h, _ = _hold_matrices(ap, bp, h)
    phi_new, gam_new = _hold_matrices(ap, bp, (1.0 - frac) * h)
    _, gam_old = _hold_matrices(ap, bp, frac * h)
    b_old = phi_new @ gam_old  # u_{k-n-1} over the first frac * h of the sample
    b_new = gam_new  # u_{k-n} over the rest
    # state z = [plant (nx), v, xbf, uf, am, cmd, cmdf (controller, previous step), u_{k-1} .. u_{k-n-1}]
    iv, ixbf, iuf, iam, icmd, icmdf = range(nx, nx + 6)
    iu0 = nx + 6
    nz = iu0 + n_d + 1

    def unit(i: int) -> np.ndarray:
        r = np.zeros(nz)
        r[i] = 1.0
        return r

    ga = -math.expm1(-g_a * h) / h  # exact-rate sampling of the secant gain (kernel/axis.py)
    gb = -math.expm1(-g_b * h) / h
    phi = math.exp(-h / k)
    phic = math.exp(-h / tc)
    p, v, u_prev = unit(0), unit(1), unit(iu0)
    cmd = -ga * p
    cmdf = cmd - tc * (1.0 - phic) * (cmd - unit(icmd)) / h + phic * (unit(icmdf) - unit(icmd))
    dcmd = (cmd - cmdf) / tc
    xbf = v - k * (1.0 - phi) * (v - unit(iv)) / h + phi * (unit(ixbf) - unit(iv))  # eq. (7)
    uf = unit(iuf) + (1.0 - phi) * (u_prev - unit(iuf))  # eq. (8)
    if tm > 0.0:
        pa = math.exp(-h / tm)
        c3 = tm * (pa - phi) / (tm - k) if abs(tm - k) > 1e-6 * k else h / k * phi
        uf = uf + c3 * (unit(iam) - u_prev)  # (A3)
        am = u_prev + pa * (unit(iam) - u_prev)  # (A2)
    else:
        am = u_prev
    dh = (v - xbf) / k - uf  # eq. (9)
    u = dcmd - dh - gb * (v - cmd)  # eq. (20), (A5) without the reference
    a = np.zeros((nz, nz))
    b = np.zeros(nz)
    # the plant: x+ = Phi x + b_old u_{k-n-1} + b_new u_{k-n}; [w, u_{k-1}, ..] is the new delay line
    a[:nx, :nx] = phi_h
    if n_d == 0:
        b[:nx] += b_new
    else:
        a[:nx, iu0 + n_d - 1] += b_new
    a[:nx, iu0 + n_d] += b_old
    for i, row in ((iv, v), (ixbf, xbf), (iuf, uf), (iam, am), (icmd, cmd), (icmdf, cmdf)):
        a[i] = row
    b[iu0] = 1.0
    for j in range(1, n_d + 1):
        a[iu0 + j, iu0 + j - 1] = 1.0
    return a, b, u


def margins(loop: AxisLoop, g_a: float, g_b: float) -> tuple[bool, float, float]:
    """(stable, phase margin deg, delay margin s) of the sampled loop with secant gains (g_a, g_b), (G4);
    the margins are the smallest over every crossover of |L| = 1 below the Nyquist frequency."""
    a, b, c = sampled_loop(loop, g_a, g_b)
    stable = bool(np.max(np.abs(np.linalg.eigvals(a + np.outer(b, c)))) < 1.0)
    if not stable:
        return False, -180.0, 0.0
    h = loop.h_s
    w = np.geomspace(1e-2, math.pi / h * 0.999, _N_FREQ)
    z = np.exp(1j * w * h)
    eye = np.eye(a.shape[0])
    x = np.linalg.solve(
        z[:, None, None] * eye[None] - a[None], np.broadcast_to(b, (w.size, b.size))[..., None]
    )
    lg = -(x[..., 0] @ c)  # the loop gain: closing w = u is 1 + L = 0 at L = -C (zI - A)^-1 B
    mag = np.abs(lg)
    pm_deg, dm_s = 180.0, math.inf
    idx = np.nonzero((mag[:-1] >= 1.0) != (mag[1:] >= 1.0))[0]
    for i in idx:  # interpolate each crossover on log |L|
        la, lb = math.log(mag[i]), math.log(mag[i + 1])
        f = la / (la - lb)
        wc = float(w[i] * (w[i + 1] / w[i]) ** f)
        ph = math.degrees(float(np.angle(lg[i] * (lg[i + 1] / lg[i]) ** f)))
        pm = (180.0 + ph + 180.0) % 360.0 - 180.0  # the phase of -1 is -180 deg
        pm_deg = min(pm_deg, pm)
        dm_s = min(dm_s, math.radians(pm) / wc if pm > 0.0 else 0.0)
    return stable, pm_deg, dm_s


def _box_ok(loop: AxisLoop, k_a: float, k_b: float, lam: float, dm_min: float) -> tuple[bool, float, float]:
    worst_pm, worst_dm = 180.0, math.inf
    for i in range(_BOX_STEPS, -1, -1):  # the corner (lam, lam) first: usually the worst
        for j in range(_BOX_STEPS, -1, -1):
            fa = lam ** (i / _BOX_STEPS)
            fb = lam ** (j / _BOX_STEPS)
            stable, pm, dm = margins(loop, fa * k_a, fb * k_b)
            if not stable or pm < PHASE_MARGIN_DEG or dm < dm_min:
                return False, pm, dm
            worst_pm, worst_dm = min(worst_pm, pm), min(worst_dm, dm)
            if lam == 1.0:
                return True, worst_pm, worst_dm
    return True, worst_pm, worst_dm


@functools.lru_cache(maxsize=256)
def gain_ceiling(
    loop: AxisLoop, k_a: float, k_b: float, margin_factor: float = DELAY_MARGIN_FACTOR
) -> Ceiling:
    """The largest lam in [1, LAM_MAX] such that every pair of secant gains in [K_a, lam K_a] x
    [K_b, lam K_b] gives a stable loop with PHASE_MARGIN_DEG of phase margin and a delay margin of at least
    ``margin_factor`` times the loop's own delay T = T_d + h/2 (bisection on ln lam), (G5). If the nominal
    gains themselves miss it, lam = 1: the barrier may add no gain (``nominal_ok`` False)."""
    dm_min = margin_factor * loop.delay_s
    ok1, pm1, dm1 = _box_ok(loop, k_a, k_b, 1.0, dm_min)
    if not ok1:
        return Ceiling(k_a, k_b, 1.0, pm1, dm1, False)
    ok_hi, pm_hi, dm_hi = _box_ok(loop, k_a, k_b, LAM_MAX, dm_min)
    if ok_hi:
        return Ceiling(LAM_MAX * k_a, LAM_MAX * k_b, LAM_MAX, pm_hi, dm_hi, True)
    lo, hi = 0.0, math.log(LAM_MAX)  # bisection on ln(lam)
    best = (pm1, dm1)
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        ok, pm, dm = _box_ok(loop, k_a, k_b, math.exp(mid), dm_min)
        if ok:
            lo, best = mid, (pm, dm)
        else:
            hi = mid
        if hi - lo < 0.01:
            break
    lam = math.exp(lo)
    return Ceiling(lam * k_a, lam * k_b, lam, best[0], best[1], True)
