"""The other variants behind Contract 2: ``paper`` (literal), ``pid`` (PX4-style cascade); ``make`` (pure).

``paper`` implements the printed method with only the minimum interpretation needed to run at all
(paper-notes 2). Each interpretation is marked ``# interpretation:`` below. It is deliberately NOT repaired:
no position feedback in u_d (paper-notes 2.2), the printed r_c (24) that rewards the lower bound
(paper-notes 2.3), un-normalised weight law (2.5), no anti-windup.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from offboard.control import kernel as _k
from offboard.control.controller import (
    AccelLimits,
    ChainPositionController,
    KernelController,
    NonFiniteHold,
    PositionController,
    PositionControllerConfig,
    StepOutput,
    finite_inputs,
    limit_accel,
    limits_values,
)
from offboard.control.critic import QuadraticBasis, example2_basis, lambda_min, literal_weight_step, policy
from offboard.control.envelope import EnvelopeSet, paper_r_c
from offboard.errors import ConfigError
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
        xf = x - k * (1.0 - phi) * (x - st.x) / dt + phi * (st.xf - st.x)
        uf = st.uf + (1.0 - phi) * (st.u - st.uf)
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


class PidState(NamedTuple):
    vel_int: np.ndarray  # (3,) velocity integrator, m/s^2
    v_prev: np.ndarray
    vf: np.ndarray  # filter state of the velocity-derivative estimate
    vel_dot: np.ndarray


class PidGains(NamedTuple):
    kp: np.ndarray  # MPC_XY_P, MPC_XY_P, MPC_Z_P
    kvp: np.ndarray  # MPC_*_VEL_P_ACC
    kvi: np.ndarray  # MPC_*_VEL_I_ACC
    kvd: np.ndarray  # MPC_*_VEL_D_ACC

    @staticmethod
    def of(cfg: PositionControllerConfig) -> PidGains:
        return PidGains(
            np.array([cfg.mpc_xy_p, cfg.mpc_xy_p, cfg.mpc_z_p]),
            np.array([cfg.mpc_xy_vel_p_acc, cfg.mpc_xy_vel_p_acc, cfg.mpc_z_vel_p_acc]),
            np.array([cfg.mpc_xy_vel_i_acc, cfg.mpc_xy_vel_i_acc, cfg.mpc_z_vel_i_acc]),
            np.array([cfg.mpc_xy_vel_d_acc, cfg.mpc_xy_vel_d_acc, cfg.mpc_z_vel_d_acc]),
        )


def pid_reset(v_ned_mps: np.ndarray) -> PidState:
    v = np.array(v_ned_mps, float)
    return PidState(np.zeros(3), v.copy(), v.copy(), np.zeros(3))


def pid_step(
    cfg: PositionControllerConfig,
    k: PidGains,
    limits: AccelLimits | None,
    st: PidState,
    dt: float,
    p_ned_m: np.ndarray,
    v_ned_mps: np.ndarray,
    ref: RefSample,
) -> tuple[PidState, np.ndarray, np.ndarray, bool]:
    """PX4 mc_pos_control cascade (PositionControl.cpp): position P -> velocity PID -> acceleration.

    vel_sp = v_d + P (p_d - p), limited (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN);
    acc = a_d + P_v (vel_sp - v) + vel_int - D_v vel_dot;  vel_int += I_v (vel_sp - v) dt with PX4's
    anti-windup: tracking anti-windup horizontally (gain 2 / P_v), stop integrating vertically when the
    thrust is saturated in the error's direction, |vel_int_z| <= g. vel_dot is the derivative of the measured
    velocity through a first-order filter (PX4 uses the estimator's vel_dot).
    Returns (state, sent acceleration, raw acceleration, saturated)."""
    e_p = p_ned_m - ref.p_ned_m
    vel_sp = ref.v_ned_mps - k.kp * e_p
    if limits is not None:  # PX4 velocity limits (only when flying with limits)
        hxy = math.hypot(vel_sp[0], vel_sp[1])
        if hxy > cfg.mpc_xy_vel_max_mps:
            vel_sp[:2] *= cfg.mpc_xy_vel_max_mps / hxy
        vel_sp[2] = min(max(vel_sp[2], -cfg.mpc_z_vel_max_up_mps), cfg.mpc_z_vel_max_dn_mps)
    vel_err = vel_sp - v_ned_mps
    vf, vel_dot, v_prev = st.vf, st.vel_dot, st.v_prev
    if dt > 0.0:  # filtered derivative of v (exact first-order filter, first-order hold)
        tau = cfg.vel_dot_filter_s
        phi = math.exp(-dt / tau)
        vf = v_ned_mps - tau * (1.0 - phi) * (v_ned_mps - st.v_prev) / dt + phi * (st.vf - st.v_prev)
        vel_dot = (v_ned_mps - vf) / tau
        v_prev = np.array(v_ned_mps, float)
    raw = ref.a_ned_mps2 + k.kvp * vel_err + st.vel_int - k.kvd * vel_dot
    sat = False
    sent = raw
    if limits is not None:
        ax, ay, az, sat = limit_accel(float(raw[0]), float(raw[1]), float(raw[2]), limits)
        sent = np.array([ax, ay, az])
    vel_int = st.vel_int
    if dt > 0.0:
        err_i = vel_err.copy()
        if sat:
            err_i[:2] -= (2.0 / k.kvp[:2]) * (raw[:2] - sent[:2])  # tracking anti-windup (xy)
            if (sent[2] > raw[2] and err_i[2] < 0.0) or (sent[2] < raw[2] and err_i[2] > 0.0):
                err_i[2] = 0.0  # vertical: stop integrating into the saturation
        vel_int = vel_int + k.kvi * err_i * dt
        vel_int[2] = max(min(vel_int[2], cfg.g_mps2), -cfg.g_mps2)
    return PidState(vel_int, v_prev, vf, vel_dot), sent, raw, sat


def pid_params_values(cfg: PositionControllerConfig) -> list[float]:
    """The pid kernel's ``par`` (kernel.py: the limits block L_*, then the D_* block)."""
    lim = AccelLimits.of(cfg) if cfg.limits_enabled else None
    k = PidGains.of(cfg)
    v = limits_values(lim) + k.kp.tolist() + k.kvp.tolist() + k.kvi.tolist() + k.kvd.tolist()
    v += [cfg.mpc_xy_vel_max_mps, cfg.mpc_z_vel_max_up_mps, cfg.mpc_z_vel_max_dn_mps, cfg.vel_dot_filter_s]
    v.append(cfg.g_mps2)
    for e in cfg.envelopes:
        v += [e.l_low, e.l_up, e.th0, e.thinf, e.a]
    assert len(v) == _k.PAX + _k.NPD
    return [float(x) for x in v]


class PidPositionController(KernelController):
    """Contract 2 pid: the compiled kernel (kernel._pid_step) of ``pid_step``; ReferencePidController is
    the same in numpy."""

    variant = "pid"

    def __init__(self, cfg: PositionControllerConfig) -> None:
        self.cfg = cfg
        self._par = np.array(pid_params_values(cfg))
        self._st = np.zeros(_k.SAX + _k.NSY)
        self._st[_k.S_TPREV] = math.nan  # not reset yet; the first step resets
        self._kernel = _k.pid_kernel()  # compiled or loaded from the cache now, not on a flight's first step
        self._out_size = _k.NOUT
        self._n_weights = 0  # no critic
        self._hold = NonFiniteHold()

    @property
    def state(self) -> PidState:
        """A snapshot of the cascade's state."""
        s = self._st[_k.SAX :]
        return PidState(s[0:3].copy(), s[3:6].copy(), s[6:9].copy(), s[9:12].copy())

    def reset(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> None:
        st = pid_reset(v_ned_mps)
        t = float(t_s)
        self._st[:] = [t, t, *st.vel_int.tolist(), *st.v_prev.tolist(), *st.vf.tolist(), *st.vel_dot.tolist()]
        self._hold = NonFiniteHold()  # never replay a previous flight's setpoint
    def _cost(self, out: np.ndarray, cost: float) -> float:
        e = out[12:18]  # [e_p, e_v]
        return float(e @ e)  # pid minimises nothing: its "own" cost is e'Qe with Q = I (numpy's dot)


class ReferencePidController:
    """The readable reference of PidPositionController: Contract 2 wrapper of ``pid_step`` in numpy."""

    variant = "pid"

    def __init__(self, cfg: PositionControllerConfig) -> None:
        self.cfg = cfg
        self._limits = AccelLimits.of(cfg) if cfg.limits_enabled else None
        self._envs = EnvelopeSet.of(list(cfg.envelopes))
        self._gains = PidGains.of(cfg)
        self._t0 = 0.0
        self._t_prev = math.nan
        self.state = pid_reset(np.zeros(3))
        self._hold = NonFiniteHold()

    def reset(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> None:
        self._t0 = self._t_prev = float(t_s)
        self.state = pid_reset(v_ned_mps)
        self._hold = NonFiniteHold()  # never replay a previous flight's setpoint

    def restart_envelope(self, t_s: float) -> None:
        self._t0 = float(t_s)

    def step(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: RefSample) -> StepOutput:
        t_s = float(t_s)
        if not finite_inputs(t_s, p_ned_m.tolist(), v_ned_mps.tolist(), ref):
            return self._hold.output(t_s, self._t_prev)
        if self._t_prev != self._t_prev:
            self.reset(t_s, p_ned_m, v_ned_mps, ref)
        dt = t_s - self._t_prev
        self.state, sent, raw, sat = pid_step(
            self.cfg, self._gains, self._limits, self.state, dt, p_ned_m, v_ned_mps, ref
        )
        if dt > 0.0:
            self._t_prev = t_s
        e_p = p_ned_m - ref.p_ned_m
        e_v = v_ned_mps - ref.v_ned_mps
        lower, upper = self._envs.bounds(t_s - self._t0)
        e = np.concatenate([e_p, e_v])
        m = float(np.min(np.minimum(e - lower, upper - e) / (upper - lower)))
        result = StepOutput(
            accel_sp_ned_mps2=sent,
            accel_raw_ned_mps2=raw,
            u_d_mps2=raw,
            u_star_mps2=np.zeros(3),
            e_p_m=e_p,
            e_v_mps=e_v,
            lower=lower,
            upper=upper,
            margin=m,
            inside=m > 0.0,
            saturated=sat,
            delta_hat_mps2=np.zeros(3),
            weights=np.zeros(0),
            lambda_min_N=math.nan,
            clip_count=0,
            cost_rate=float(e @ e),  # pid minimises nothing: its "own" cost is e'Qe with Q = I
        )
        self._hold.last = result
        return result


_FACTORIES: dict[str, Callable[[PositionControllerConfig], PositionController]] = {
    "ppc": ChainPositionController,
    "wppc": ChainPositionController,
    "paper": PaperPositionController,
    "pid": PidPositionController,
}


def make(cfg: PositionControllerConfig) -> PositionController:
    try:
        factory = _FACTORIES[cfg.variant]
    except KeyError:
        raise ConfigError(f"unknown controller variant {cfg.variant!r}") from None
    return factory(cfg)
