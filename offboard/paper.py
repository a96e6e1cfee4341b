"""Offline reproduction of the paper's Example 1 and Example 2 (Gao & Liu 2023, Section 5).

"The sampling period was 5 ms, and solver ode4": the plant is integrated with fixed-step RK4 at h = 5 ms for
20 s; the controller is sampled every 5 ms and its output held over the step (zero-order hold). This is
the same discrete controller code that flies: Example 2 goes through Contract 2 (docs/architecture.md;
make_position_controller),
Example 1's ppc / wppc through one axis of the same compiled chain step (chain.axis_pre / axis_post).

Printed parameters are used as printed (docs/method.md §1). Values the paper omits, chosen here:
- Example 1: none in the plant; the chain controller (ppc/wppc) treats f as unknown and estimates row 1
  with the USDE as well (coupling B = 1 of x2 into x1' is taken as known structure).
- Example 2: drag Pi = 0.1 I N s/m (not given), gravity g = 9.8 m/s^2 entering as -g h3 / m exactly as
  eq. (56) prints it, v(0) = 0 (not given: the vehicle starts at rest), p(0) = [-5, 3, 2]; Q = R = Qc = I,
  Upsilon = 2, ell = 5 (Table 2 gives only k, the envelopes and K; Example 1's values are reused);
  the "15 neurons" basis is documented in critic.example2_basis. The paper's u is unbounded, so no
  acceleration limits are applied. pid uses PX4's default gains on the same plant.
- The corrected controller (ppc, and wppc without its PPC term) uses the paper's K for both backstepping
  levels (K_a = K_b = K), k = 0.01, Q = R = Qc = I, Upsilon = 2, ell = 5, command filter 0.01 s, barrier
  gains c_a = c_b = 1. Its own extra parameters, chosen so that it stays inside the envelopes:
  Example 1: virtual margin rho = 0.02, e_s funnel 10 1/s to 0.2, at most exp(-0.3) decay per sample;
  Example 2: rho = 0.007, funnel 200 1/s to 0.01 starting 0.01 beyond |e_s(0)|, at most exp(-3) per
  sample, and the gain ceiling of this lag-free plant at 5 ms, 118 1/s (docs/controller.md, "The gain
  ceiling"; rho in [0.006, 0.008] keeps 0 violations under it). The px envelope leaves no slack: see
  ex2_common_cost_lower_bound and the README.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from offboard.control.chain import AxisParams, axis_post, axis_pre, axis_reset
from offboard.control.config import PositionControllerConfig
from offboard.control.controller import make_position_controller
from offboard.control.critic import example1_basis
from offboard.control.envelope import Envelope, EnvelopeSet
from offboard.control.literal import PaperParams, paper_reset, paper_step
from offboard.errors import ConfigError, OffboardError
from offboard.trajectory import RefSample, paper_example2_reference

DT_S = 0.005
DURATION_S = 20.0
SAMPLES = round(DURATION_S / DT_S) + 1
SETTLE_FRAC = 0.05
EXAMPLES = ("ex1", "ex2")
VARIANTS_BY_EXAMPLE = {"ex1": ("ppc", "paper", "wppc"), "ex2": ("ppc", "paper", "wppc", "pid")}

# Example 1 (53)-(55)
EX1_ENVELOPES = (Envelope(2.0, 3.0, 3.0, 0.2, 3.0), Envelope(1.8, 1.5, 3.0, 0.25, 2.0))
EX1_X0 = (3.0, -1.0)
EX1_K = 0.5
# Example 2 (56)-(58), Table 1 and 2
EX2_ENVELOPES = (
    Envelope(2.5, 1.5, 5.0, 0.2, 2.0),
    Envelope(2.5, 3.0, 5.0, 0.2, 3.0),
    Envelope(2.5, 2.0, 5.0, 0.2, 3.0),
    Envelope(2.0, 1.5, 8.0, 0.2, 3.0),
    Envelope(1.3, 1.5, 10.0, 0.2, 3.0),
    Envelope(0.6, 0.8, 8.0, 0.2, 3.0),
)
EX2_P0 = (-5.0, 3.0, 2.0)
EX2_V0 = (0.0, 0.0, 0.0)  # chosen: not given
EX2_MASS_KG = 2.0
EX2_G_MPS2 = 9.8
EX2_DRAG = 0.1  # Pi = 0.1 I, chosen: not given
EX2_K = 2.0
FUNNEL_RATE = 200.0
FUNNEL_INF = 0.01
FUNNEL_PAD = 0.01
EX2_GDT_MAX = 3.0
EX2_RHO = 0.007
EX1_FUNNEL_INF = 0.2
EX1_FUNNEL_RATE = 10.0
EX1_GDT_MAX = 0.3


@dataclass
class Trace:
    """Everything recorded at the controller samples of one run."""

    example: str
    variant: str
    t: np.ndarray  # (N,)
    e: np.ndarray  # (N, n) x - x_d
    lower: np.ndarray  # (N, n)
    upper: np.ndarray  # (N, n)
    u: np.ndarray  # (N, m) applied
    u_star: np.ndarray  # (N, m)
    delta_hat: np.ndarray  # (N, m) USDE estimate on the actuated rows
    delta_true: np.ndarray  # (N, m)
    weights: np.ndarray  # (N, nw)
    cost_own: np.ndarray  # (N,)
    clips: int = 0
    has_usde: bool = True
    names: tuple[str, ...] = field(default_factory=tuple)


# --- Example 1 ------------------------------------------------------------------------------------------


def _ex1_g2(x1: float) -> float:
    return math.cos(2.0 * x1) + 2.0


def _ex1_f(x1: float, x2: float) -> tuple[float, float]:
    """f of eq. (55)."""
    c = math.cos(2.0 * x1) + 2.0
    return -x1 + x2, -0.5 * x1 - 0.5 * x2 * (1.0 - c * c)


def _ex1_rhs(t: float, x1: float, x2: float, u: float) -> tuple[float, float]:
    f1, f2 = _ex1_f(x1, x2)
    return f1, f2 + _ex1_g2(x1) * u + math.sin(2.0 * t)  # eq. (53) + d = [0, sin 2t]


def _ex1_ref(t: float) -> tuple[float, float, float, float]:
    """(x1d, x1d', x2d, x2d')."""
    s, c = math.sin(t), math.cos(t)
    return s, c, c + s, c - s


def _rk4_ex1(t: float, x1: float, x2: float, u: float, h: float) -> tuple[float, float]:
    k1 = _ex1_rhs(t, x1, x2, u)
    k2 = _ex1_rhs(t + h / 2, x1 + h / 2 * k1[0], x2 + h / 2 * k1[1], u)
    k3 = _ex1_rhs(t + h / 2, x1 + h / 2 * k2[0], x2 + h / 2 * k2[1], u)
    k4 = _ex1_rhs(t + h, x1 + h * k3[0], x2 + h * k3[1], u)
    return (
        x1 + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
        x2 + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
    )


def ex1_chain_params(variant: str) -> AxisParams:
    ppc = variant == "ppc"
    return AxisParams(
        env_a=EX1_ENVELOPES[0],
        env_b=EX1_ENVELOPES[1],
        k_a=EX1_K,
        k_b=EX1_K,
        k_usde=0.01,
        tau_cmd=0.01,
        c_a=1.0 if ppc else 0.0,
        c_b=1.0 if ppc else 0.0,
        rho=0.02 if ppc else -1.0,
        q_a=1.0,
        q_s=1.0,
        r=1.0,
        qc=1.0 if ppc else 0.0,
        ell=5.0,
        ups=2.0,
        w_lo=(0.0, -20.0, 0.0),
        w_hi=(20.0, 20.0, 20.0),
        known_chain=False,
        b=1.0,
        learn_dt_max_s=0.1,
        fun_a=EX1_FUNNEL_RATE if ppc else 0.0,
        fun_inf=EX1_FUNNEL_INF,
        fun_pad=0.5,
        gdt_max=EX1_GDT_MAX,
        dt_nominal=DT_S,
    )


def ex1_paper_params() -> PaperParams:
    return PaperParams(
        k_gain=np.array([EX1_K, EX1_K]),
        k_usde=0.01,
        q=np.ones(2),
        r_inv=np.eye(1),
        r=np.eye(1),
        qc=np.ones(2),
        ell=5.0,
        ups=2.0,
        basis=example1_basis(),
        envelopes=EnvelopeSet.of(list(EX1_ENVELOPES)),
    )


def run_ex1(variant: str) -> Trace:
    n = SAMPLES
    t_arr = np.arange(n) * DT_S
    e = np.zeros((n, 2))
    lo = np.zeros((n, 2))
    up = np.zeros((n, 2))
    u_arr = np.zeros((n, 1))
    us_arr = np.zeros((n, 1))
    dh = np.zeros((n, 1))
    dtrue = np.zeros((n, 1))
    cost = np.zeros(n)
    x1, x2 = EX1_X0
    if variant in ("ppc", "wppc"):
        par = ex1_chain_params(variant)
        st = axis_reset(x1, x2)
        w_arr = np.zeros((n, 3))
        for i in range(n):
            t = float(t_arr[i])
            x1d, x1d_dot, x2d, x2d_dot = _ex1_ref(t)
            g2 = _ex1_g2(x1)
            pre = axis_pre(par, st, t, DT_S if i else 0.0, x1, x2, x1d, x1d_dot, x2d, x2d_dot, g2)
            u = pre.u_d + pre.u_star
            st, psi = axis_post(par, st, pre, DT_S if i else 0.0, x1, x2, u, g2, True)
            e[i] = (pre.e_a, pre.e_b)
            lo[i] = (pre.lo_a, pre.lo_b)
            up[i] = (pre.up_a, pre.up_b)
            u_arr[i, 0], us_arr[i, 0], dh[i, 0], cost[i] = u, pre.u_star, pre.dh_b, psi
            w_arr[i] = st.w
            dtrue[i, 0] = _ex1_f(x1, x2)[1] + math.sin(2.0 * t)
            if i + 1 < n:
                x1, x2 = _rk4_ex1(t, x1, x2, u, DT_S)
        clips = st.clips
    elif variant == "paper":
        ppar = ex1_paper_params()
        pst = paper_reset(ppar, np.array([x1, x2]), 1)
        w_arr = np.zeros((n, 3))
        g = np.zeros((2, 1))
        for i in range(n):
            t = float(t_arr[i])
            x1d, x1d_dot, x2d, x2d_dot = _ex1_ref(t)
            g[1, 0] = _ex1_g2(x1)
            pst, out = paper_step(
                ppar,
                pst,
                t,
                DT_S if i else 0.0,
                np.array([x1, x2]),
                np.array([x1d, x2d]),
                np.array([x1d_dot, x2d_dot]),
                g,
            )
            u = float(out.u[0])
            e[i], lo[i], up[i] = out.e, out.lower, out.upper
            u_arr[i, 0], us_arr[i, 0], dh[i, 0], cost[i] = u, out.u_star[0], out.delta_hat[1], out.psi
            w_arr[i] = pst.w
            dtrue[i, 0] = _ex1_f(x1, x2)[1] + math.sin(2.0 * t)
            if i + 1 < n:
                x1, x2 = _rk4_ex1(t, x1, x2, u, DT_S)
        clips = pst.clips
    else:
        raise ConfigError(f"variant {variant!r} does not apply to ex1 (choose from ppc, paper, wppc)")
    return Trace(
        "ex1", variant, t_arr, e, lo, up, u_arr, us_arr, dh, dtrue, w_arr, cost, clips, names=("e1", "e2")
    )


# --- Example 2 ------------------------------------------------------------------------------------------


def _ex2_dist(t: float) -> np.ndarray:
    """d_v of Table 1."""
    return np.array(
        [
            math.sin(4 * t) + math.cos(2 * t) - math.sin(t),
            math.cos(4 * t) + math.sin(2 * t) - math.cos(t),
            math.sin(3 * t) * math.cos(2 * t) - math.cos(t),
        ]
    )


_H3 = np.array([0.0, 0.0, 1.0])


def _ex2_lumped(t: float, v: np.ndarray) -> np.ndarray:
    """delta_v = (-g h3 - Pi v)/m + d_v: the velocity rows of f + d, eq. (56)-(58)."""
    return (-EX2_G_MPS2 * _H3 - EX2_DRAG * v) / EX2_MASS_KG + _ex2_dist(t)


def _rk4_ex2(
    t: float, p: np.ndarray, v: np.ndarray, u: np.ndarray, h: float
) -> tuple[np.ndarray, np.ndarray]:
    def acc(tt: float, vv: np.ndarray) -> np.ndarray:
        return _ex2_lumped(tt, vv) + u

    k1p, k1v = v, acc(t, v)
    v2 = v + h / 2 * k1v
    k2p, k2v = v2, acc(t + h / 2, v2)
    v3 = v + h / 2 * k2v
    k3p, k3v = v3, acc(t + h / 2, v3)
    v4 = v + h * k3v
    k4p, k4v = v4, acc(t + h, v4)
    return p + h / 6 * (k1p + 2 * k2p + 2 * k3p + k4p), v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)


def ex2_config(variant: str) -> PositionControllerConfig:
    return PositionControllerConfig(
        variant=variant,
        envelopes=EX2_ENVELOPES,
        k_p=(EX2_K,) * 3,
        k_v=(EX2_K,) * 3,
        usde_k_s=0.01,
        actuator_tau_s=(0.0, 0.0, 0.0),  # the example's plant applies u at once: no actuator model
        vehicle_tau_s=(0.0, 0.0, 0.0),  # nor a lag or a dead time: the gain ceiling sees only the 5 ms hold
        dead_time_s=(0.0, 0.0, 0.0),
        cmd_filter_s=0.01,
        barrier_gain_p=1.0,
        barrier_gain_v=1.0,
        q_p=1.0,
        q_v=1.0,
        r=1.0,
        qc=1.0,
        critic_ell=5.0,
        critic_ups=2.0,
        paper_ups=2.0,
        paper_ell=5.0,
        limits_enabled=False,
        funnel_rate=FUNNEL_RATE,
        funnel_inf=FUNNEL_INF,
        funnel_pad=FUNNEL_PAD,
        max_decay_per_sample=EX2_GDT_MAX,
        nominal_dt_s=DT_S,
        virtual_margin=EX2_RHO,
    )


def run_ex2(variant: str) -> Trace:
    if variant not in VARIANTS_BY_EXAMPLE["ex2"]:
        raise ConfigError(f"variant {variant!r} does not apply to ex2 (choose from ppc, paper, wppc, pid)")
    n = SAMPLES
    t_arr = np.arange(n) * DT_S
    e = np.zeros((n, 6))
    lo = np.zeros((n, 6))
    up = np.zeros((n, 6))
    u_arr = np.zeros((n, 3))
    us_arr = np.zeros((n, 3))
    dh = np.zeros((n, 3))
    dtrue = np.zeros((n, 3))
    cost = np.zeros(n)
    ctl = make_position_controller(ex2_config(variant))
    p, v = np.array(EX2_P0), np.array(EX2_V0)
    w_rows: list[np.ndarray] = []
    clips = 0
    for i in range(n):
        t = float(t_arr[i])
        pd, vd, ad = paper_example2_reference(t)
        ref = RefSample(pd, vd, ad)
        if i == 0:
            ctl.reset(t, p, v, ref)
        out = ctl.step(t, p, v, ref)
        u = out.accel_sp_ned_mps2
        e[i, :3], e[i, 3:] = out.e_p_m, out.e_v_mps
        lo[i], up[i] = out.lower, out.upper
        u_arr[i], us_arr[i], dh[i], cost[i] = u, out.u_star_mps2, out.delta_hat_mps2, out.cost_rate
        dtrue[i] = _ex2_lumped(t, v)
        w_rows.append(out.weights)
        clips = out.clip_count
        if i + 1 < n:
            p, v = _rk4_ex2(t, p, v, u, DT_S)
    w_arr = np.array(w_rows) if w_rows and w_rows[0].size else np.zeros((n, 0))
    return Trace(
        "ex2",
        variant,
        t_arr,
        e,
        lo,
        up,
        u_arr,
        us_arr,
        dh,
        dtrue,
        w_arr,
        cost,
        clips,
        has_usde=variant != "pid",
        names=("px", "py", "pz", "vx", "vy", "vz"),
    )


# --- metrics --------------------------------------------------------------------------------------------


def _settle_time(t: np.ndarray, ok: np.ndarray) -> float | None:
    """First time after which ``ok`` holds at every later sample, or None."""
    if not ok[-1]:
        return None
    bad = np.nonzero(~ok)[0]
    return 0.0 if bad.size == 0 else float(t[bad[-1] + 1])


def metrics(tr: Trace) -> dict[str, object]:
    t = tr.t
    late = t >= 4.0 - 1e-9
    abs_e = np.abs(tr.e)
    outside = np.any((tr.e <= tr.lower) | (tr.e >= tr.upper), axis=1)
    j_common = np.trapezoid(np.sum(tr.e**2, axis=1) + np.sum(tr.u_star**2, axis=1), t)  # Q = R = I
    usde_settle: float | None = None
    if tr.has_usde:
        amp = np.max(np.abs(tr.delta_true), axis=0)
        ok = np.all(np.abs(tr.delta_hat - tr.delta_true) <= SETTLE_FRAC * amp, axis=1)
        usde_settle = _settle_time(t, ok)
    w_settle: float | None = None
    if tr.weights.shape[1] and np.all(np.isfinite(tr.weights)):
        w_final = tr.weights[-1]
        scale = max(float(np.linalg.norm(w_final)), 1e-9)
        ok = np.linalg.norm(tr.weights - w_final, axis=1) <= SETTLE_FRAC * scale
        w_settle = _settle_time(t, ok)
    return {
        "rms_after_4s": [float(x) for x in np.sqrt(np.mean(tr.e[late] ** 2, axis=0))],
        "max_after_4s": [float(x) for x in np.max(abs_e[late], axis=0)],
        "violations": int(np.count_nonzero(outside)),
        "J_common": float(j_common),
        "J_own": float(np.trapezoid(tr.cost_own, t)),
        "effort": float(np.trapezoid(np.sum(tr.u**2, axis=1), t)),
        "usde_settle_s": usde_settle,
        "weights_settle_s": w_settle,
        "ln_clips": int(tr.clips),
        "first_violation_s": float(t[np.argmax(outside)]) if np.any(outside) else None,
    }


def run(example: str, variant: str) -> Trace:
    if example == "ex1":
        return run_ex1(variant)
    if example == "ex2":
        return run_ex2(variant)
    raise ConfigError(f"unknown example {example!r} (choose ex1 or ex2)")


def reproduce(
    example: str, variants: tuple[str, ...] | None = None
) -> tuple[dict[str, object], dict[str, Trace]]:
    """Run the variants of one example; returns (the JSON object of the CLI, the traces)."""
    if example not in EXAMPLES:
        raise ConfigError(f"unknown example {example!r} (choose ex1 or ex2)")
    chosen = variants or VARIANTS_BY_EXAMPLE[example]
    for v in chosen:
        if v not in VARIANTS_BY_EXAMPLE[example]:
            raise ConfigError(
                f"--controllers: {v!r} does not apply to {example} (choose from "
                f"{','.join(VARIANTS_BY_EXAMPLE[example])})"
            )
    traces = {v: run(example, v) for v in chosen}
    result = {
        "example": example,
        "dt_s": DT_S,
        "duration_s": DURATION_S,
        "samples": SAMPLES,
        "results": {v: metrics(tr) for v, tr in traces.items()},
    }
    return result, traces


def format_table(result: dict[str, object], names: tuple[str, ...]) -> str:
    """Readable text table of ``reproduce``'s result."""
    res = result["results"]
    assert isinstance(res, dict)
    lines = [
        f"{result['example']}: RK4 at {result['dt_s']} s for {result['duration_s']} s "
        f"({result['samples']} samples)"
    ]

    def fmt(x: object) -> str:
        return "-" if x is None else f"{x:.3g}" if isinstance(x, float) else str(x)

    head = f"{'':<18}" + "".join(f"{v:>11}" for v in res)
    lines.append(head)
    rows: list[tuple[str, list[str]]] = []
    for i, nm in enumerate(names):
        rows.append((f"rms e_{nm} >4s", [fmt(m["rms_after_4s"][i]) for m in res.values()]))
    for i, nm in enumerate(names):
        rows.append((f"max|e_{nm}| >4s", [fmt(m["max_after_4s"][i]) for m in res.values()]))
    for key in (
        "violations",
        "first_violation_s",
        "J_common",
        "J_own",
        "effort",
        "usde_settle_s",
        "weights_settle_s",
        "ln_clips",
    ):
        rows.append((key, [fmt(m[key]) for m in res.values()]))
    for label, cells in rows:
        lines.append(f"{label:<18}" + "".join(f"{c:>11}" for c in cells))
    return "\n".join(lines)


NAMES = {"ex1": ("e1", "e2"), "ex2": ("px", "py", "pz", "vx", "vy", "vz")}


# --- a lower bound on Example 2's common cost under its envelopes ------------------------------------------


def require_scipy_minimize() -> Any:
    """scipy's ``minimize``, or a one-line OffboardError saying how to install it (the ``paper`` extra:
    scipy is optional, only this lower bound uses it)."""
    try:
        from scipy.optimize import minimize
    except ImportError:
        raise OffboardError(
            "the lower bound of Example 2's cost needs scipy, which is not installed: "
            "pip install 'offboard[paper]'"
        ) from None
    return minimize


def ex2_common_cost_lower_bound(dt_s: float = 0.01, horizon_s: float = 10.0) -> dict[str, float]:
    """Smallest integral of e_p^2 + e_v^2 per axis over all error trajectories that stay inside Example 2's
    position AND velocity envelopes, with unbounded (even impulsive) acceleration, so for any controller
    and any v(0). Each axis is a convex QP in e_p (box = position envelope, differences = velocity
    envelope), solved with L-BFGS-B and a growing penalty on the velocity bounds. The u* part of J_common
    is >= 0, so sum(result) bounds J_common of any variant with 0 violations from below."""
    minimize = require_scipy_minimize()
    n = round(horizon_s / dt_s)
    tp = (np.arange(n) + 1) * dt_s
    tv = np.arange(n) * dt_s
    out: dict[str, float] = {}
    for axis, name in enumerate(("x", "y", "z")):
        pe, ve = EX2_ENVELOPES[axis], EX2_ENVELOPES[axis + 3]
        e0 = EX2_P0[axis] - float(paper_example2_reference(0.0)[0][axis])
        lo_p = -pe.l_low * np.array([pe.theta(t) for t in tp])
        up_p = pe.l_up * np.array([pe.theta(t) for t in tp])
        lo_v = -ve.l_low * np.array([ve.theta(t) for t in tv])
        up_v = ve.l_up * np.array([ve.theta(t) for t in tv])
        x = np.clip(e0 * np.exp(-tp), 0.99 * lo_p, 0.99 * up_p)
        for mu in (1e2, 1e4, 1e6, 1e8):

            def f(
                ep: np.ndarray,
                mu: float = mu,
                e0: float = e0,
                lo_v: np.ndarray = lo_v,
                up_v: np.ndarray = up_v,
            ) -> tuple[float, np.ndarray]:
                v = np.diff(np.concatenate([[e0], ep])) / dt_s
                over = np.maximum(v - up_v, 0.0) + np.minimum(v - lo_v, 0.0)
                gv = dt_s * (2.0 * v + 2.0 * mu * over)
                g = 2.0 * dt_s * ep + gv / dt_s
                g[:-1] -= gv[1:] / dt_s
                return float(dt_s * (ep @ ep + v @ v + mu * (over @ over))), g

            x = minimize(
                f,
                x,
                jac=True,
                method="L-BFGS-B",
                bounds=list(zip(lo_p, up_p, strict=True)),
                options={"maxiter": 20000, "maxfun": 40000},
            ).x
        v = np.diff(np.concatenate([[e0], x])) / dt_s
        out[name] = float(dt_s * (x @ x + v @ v))
        out[f"{name}_velocity_excess"] = float(max(np.max(v - up_v), np.max(lo_v - v), 0.0))
    return out
