"""The ``paper`` variant: the printed method with only the minimum interpretation needed to run at all (pure).

docs/method.md §2 says where the paper as printed is wrong; each interpretation made here is marked
``# interpretation:`` below. It is deliberately NOT repaired: no position feedback in u_d (docs/method.md
§2.2), the printed r_c (24) that rewards the lower bound (§2.3), un-normalised weight law (§2.5), no
anti-windup. Plain numpy (a general n-state system; Example 1 of offboard/paper.py runs it too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from offboard.control.config import PositionControllerConfig
from offboard.control.critic import QuadraticBasis, example2_basis, lambda_min, literal_weight_step, policy
from offboard.control.envelope import Envelope, EnvelopeSet, paper_r_c
from offboard.control.kernel.common import first_order_hold, zero_order_hold
from offboard.control.limits import AccelLimits, limit_accel
from offboard.control.output import NonFiniteHold, StepOutput, finite_inputs
from offboard.trajectory import RefSample

# --- the paper, literally (general n-state system) ------------------------------------------------------


@dataclass(frozen=True)
class PaperParams:
    k_gain: np.ndarray  # (n,) K = diag(...) of eq. (20)
    k_usde: float  # k of eq. (7)-(8)
    q: np.ndarray  # (n,) Q diagonal, eq. (22)
    r_inv: np.ndarray  # (m, m) R^-1, eq. (23)/(35)
    r: np.ndarray  # (m, m) R
    qc: np.ndarray  # (n,) Qc diagonal, eq. (24)
    ell: float  # eq. (37)
    ups: float  # eq. (42)
    basis: QuadraticBasis
    envelopes: EnvelopeSet  # eq. (3)-(5), one per state


class PaperState(NamedTuple):
    x: np.ndarray  # last state sample (USDE first-order hold)
    xf: np.ndarray  # eq. (7)
    uf: np.ndarray  # eq. (8): the paper filters u itself (m,), then multiplies by g(x) in eq. (9)
    u: np.ndarray  # last commanded u (held over the step)
    n: np.ndarray
    s: np.ndarray
    w: np.ndarray
    clips: int


class PaperOut(NamedTuple):
    u: np.ndarray
    u_d: np.ndarray
    u_star: np.ndarray
    delta_hat: np.ndarray
    e: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    psi: float


def paper_reset(par: PaperParams, x: np.ndarray, m: int) -> PaperState:
    nb = par.basis.size
    # interpretation: xf(0) = x(0), uf(0) = 0 (the paper gives no filter initial state)
    return PaperState(
        np.array(x, float),
        np.array(x, float),
        np.zeros(m),
        np.zeros(m),
        np.zeros((nb, nb)),
        np.zeros(nb),
        np.zeros(nb),
        0,
    )  # W0 = 0, N(0) = S(0) = 0 (eq. (37))


def paper_step(
    par: PaperParams,
    st: PaperState,
    t_env: float,
    dt: float,
    x: np.ndarray,
    xd: np.ndarray,
    xd_dot: np.ndarray,
    g: np.ndarray,
) -> tuple[PaperState, PaperOut]:
    """One sample of the printed controller; g is g(x) (n x m)."""
    k = par.k_usde
    e = x - xd  # eq. (2)
    # USDE, eq. (7)-(9); interpretation: the same exact discretisation as usde.py (ZOH on u, FOH on x)
    if dt > 0.0:
        phi = math.exp(-dt / k)
        xf = first_order_hold(x, st.x, st.xf, k, phi, dt)
        uf = zero_order_hold(st.uf, st.u, phi)
        x_last = x
    else:
        xf, uf, x_last = st.xf, st.uf, st.x
    delta_hat = (x_last - xf) / k - g @ uf  # eq. (9), g(x) times the filtered u, as printed
    # eq. (20); interpretation: G = (g'g)^-1 g' (the printed (g'g)' g does not even have g's shape)
    gtg = g.T @ g
    G = np.linalg.solve(gtg, g.T)
    ke = par.k_gain * e
    u_d = G @ (xd_dot - delta_hat - ke)
    dsig = par.basis.dsigma(e)
    u_star = policy(dsig, g, st.w, par.r_inv)  # eq. (35)
    u = u_d + u_star  # eq. (6)
    th = par.envelopes.theta(t_env)
    th_l, th_u = par.envelopes.l_low * th, par.envelopes.l_up * th
    # eq. (24)-(25); interpretation: ln() argument clipped inside the envelope, every clip counted
    r_c, _, clips = paper_r_c(e, th_l, th_u, par.qc)
    psi = float(e @ (par.q * e) + u_star @ (par.r @ u_star) + r_c)  # eq. (26), psi of (36)
    # eq. (36); interpretation: u_e (undefined) is the applied optimal term u*
    phi_vec = dsig @ (-ke + g @ u_star)
    n, s, w = literal_weight_step(st.n, st.s, st.w, phi_vec, psi, dt, par.ell, par.ups)  # eq. (37)-(42)
    new = PaperState(x_last.copy(), xf, uf, u, n, s, w, st.clips + clips)
    return new, PaperOut(u, u_d, u_star, delta_hat, e, -th_l, th_u, psi)


# --- Contract 2 wrappers --------------------------------------------------------------------------------

_G_QUAD = np.vstack([np.zeros((3, 3)), np.eye(3)])  # g(x) = [0; I], eq. (58)


def quad_paper_params(cfg: PositionControllerConfig) -> PaperParams:
    return PaperParams(
        k_gain=np.array([*cfg.k_p, *cfg.k_v]),
        k_usde=cfg.usde_k_s,
        q=np.array([cfg.q_p] * 3 + [cfg.q_v] * 3),
        r_inv=np.eye(3) / cfg.r,
        r=np.eye(3) * cfg.r,
        qc=np.full(6, cfg.qc),
        ell=cfg.paper_ell,
        ups=cfg.paper_ups,
        basis=example2_basis(),
        envelopes=EnvelopeSet.of(list(cfg.envelopes)),
    )


class PaperPositionController:
    """The literal paper controller on e = [p - p_d, v - v_d], g = [0; I] (eq. (56)-(58))."""

    variant = "paper"

    def __init__(self, cfg: PositionControllerConfig) -> None:
        self.cfg = cfg
        self.params = quad_paper_params(cfg)
        self._limits = AccelLimits.of(cfg) if cfg.limits_enabled else None
        self._t0 = 0.0
        self._t_prev = math.nan
        self.state = paper_reset(self.params, np.zeros(6), 3)
        self._hold = NonFiniteHold()

    def reset(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> None:
        self._t0 = self._t_prev = float(t_s)
        self.state = paper_reset(self.params, np.concatenate([p_ned_m, v_ned_mps]), 3)
        self._hold = NonFiniteHold()  # never replay a previous flight's setpoint

    def restart_envelope(self, t_s: float) -> None:
        self._t0 = float(t_s)

    def set_usde_k(self, usde_k_s: float) -> None:
        """No take-off USDE constant here (the controller's own, if any, stays)."""

    def set_envelopes(self, envelopes: tuple[Envelope, ...]) -> None:
        self.params = replace(self.params, envelopes=EnvelopeSet.of(list(envelopes)))

    def step(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> StepOutput:
        t_s = float(t_s)
        if not finite_inputs(t_s, p_ned_m.tolist(), v_ned_mps.tolist(), ref):
            return self._hold.output(t_s, self._t_prev)
        if self._t_prev != self._t_prev:
            self.reset(t_s, p_ned_m, v_ned_mps, ref)
        dt = t_s - self._t_prev
        x = np.concatenate([p_ned_m, v_ned_mps])
        xd = np.concatenate([ref.p_ned_m, ref.v_ned_mps])
        xd_dot = np.concatenate([ref.v_ned_mps, ref.a_ned_mps2])
        self.state, out = paper_step(self.params, self.state, t_s - self._t0, dt, x, xd, xd_dot, _G_QUAD)
        if dt > 0.0:
            self._t_prev = t_s
        raw = out.u
        sat = False
        sent = raw
        if self._limits is not None:
            ax, ay, az, sat = limit_accel(float(raw[0]), float(raw[1]), float(raw[2]), self._limits)
            sent = np.array([ax, ay, az])
            # interpretation: the paper knows no saturation; its USDE keeps filtering the commanded u
        m = float(np.min(np.minimum(out.e - out.lower, out.upper - out.e) / (out.upper - out.lower)))
        result = StepOutput(
            accel_sp_ned_mps2=sent,
            accel_raw_ned_mps2=raw,
            u_d_mps2=out.u_d,
            u_star_mps2=out.u_star,
            e_p_m=out.e[:3],
            e_v_mps=out.e[3:],
            lower=out.lower,
            upper=out.upper,
            margin=m,
            inside=m > 0.0,
            saturated=sat,
            delta_hat_mps2=out.delta_hat[3:],
            weights=self.state.w.copy(),
            lambda_min_N=lambda_min(self.state.n),
            clip_count=self.state.clips,
            cost_rate=out.psi,
        )
        self._hold.last = result
        return result
