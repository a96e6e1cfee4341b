"""One axis of the chain step (the compiled kernel, offboard/control/kernel/axis.py, the one copy) against the
reference functions of each formula, and the 3-axis step's own edges.

The kernel inlines the USDE step (usde.usde_step_scalar), the barrier feedback (envelope.barrier_feedback /
barrier_grad), the barrier cost (envelope.barrier), the critic policy and regressor (critic.axis_policy /
axis_phi) and the weight law (critic.axis_weight_step); the unit tests of those modules check them against
analytic results. The per-axis test steps the kernel's axis (chain.axis_pre / axis_post) on a seeded random
sequence (errors near and beyond the envelope bounds, saturated steps, repeated and long samples, actuator
model tau = 0, tau != k and tau = k, the e_s funnel on) and recomputes every quantity from those functions.
That the compiled kernels compute what their source computes as plain Python: test_kernels_jit.py.

Differences in definition (not bugs), and what is compared instead:
- Actuator model (tau > 0): usde_step_scalar takes the input as applied at once. The flown uf filters the
  modelled applied input, eq. (A1)-(A3) of docs/controller.md. The filtered state xbf is compared with
  usde_step_scalar as is; uf and delta_hat with usde_step_scalar plus the response of the uf filter to the
  modelled lag (a_m - w) exp(-s/tau), which the test integrates numerically (scipy quad), not from the
  closed form of (A3); the step average of (A4) likewise. (A2) is checked as the plain exponential decay.
- Outside the envelope (e within CLIP_FRAC of the width of a bound, or beyond) barrier_feedback clips e
  and returns a finite value; the flown level instead applies the fastest allowed decay (the barrier is
  infinite there), rate = -(1 - exp(-gdt_max)) e / h. Both count one clip. The test expects the flown rule
  there and barrier_feedback inside.
- The sampled-feedback map r -> -(1 - exp(-min(G h, gdt_max))) e / h (G = -r/e) and the command filter
  have no reference function; the test restates the first from docs/controller.md and takes xb_ref' (the
  command filter output) from the kernel's AxisPre.
- axis_basis is not evaluated in flight (only its gradient, via Phi); the test checks that the Phi it feeds to
  axis_weight_step (whose result the flown weights must equal) is the directional derivative of axis_basis.
- The funnel on e_s (funnel_rate > 0): the test restates rho_s(t) from docs/controller.md (step 3) and
  intersects the re-centred bounds with it on the lagging side while cmd is pinned.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from scipy.integrate import quad

from offboard.control import kernel
from offboard.control.chain import (
    FF_LEAD_MAX,
    AxisParams,
    AxisState,
    ChainPositionController,
    axis_params_from,
    axis_post,
    axis_pre,
    axis_reset,
)
from offboard.control.config import PositionControllerConfig
from offboard.control.critic import (
    axis_basis,
    axis_phi,
    axis_policy,
    axis_policy_capped,
    axis_weight_step,
    sym3_lambda_min,
)
from offboard.control.envelope import Envelope, barrier, barrier_feedback
from offboard.control.kernel import common as kernel_common
from offboard.control.output import StepOutput
from offboard.control.usde import usde_step_scalar
from offboard.trajectory import RefSample

TOL = 1e-12


def close(a: float, b: float, what: str, i: int) -> None:
    assert math.isfinite(a) and math.isfinite(b), f"step {i}: {what} not finite ({a}, {b})"
    assert abs(a - b) <= TOL * (1.0 + abs(b)), f"step {i}: {what}: flown {a!r} != reference {b!r}"


def lag_uf_response(c: float, h: float, tau: float, k: float) -> float:
    """Response at h of k uf' + uf = c exp(-s/tau) from uf(0) = 0 (the lag part of the input), numerically."""
    val, _ = quad(lambda s: math.exp(-(h - s) / k) / k * c * math.exp(-s / tau), 0.0, h, epsabs=1e-15)
    return val


def lag_mean(c: float, h: float, tau: float) -> float:
    """Mean over [0, h] of c exp(-s/tau), by quadrature."""
    val, _ = quad(lambda s: c * math.exp(-s / tau), 0.0, h, epsabs=1e-15)
    return val / h


def sampled_rate(r: float, e: float, h: float, gdt_max: float) -> float:
    """docs/controller.md, step 3: the rate -G e applied as -(1 - exp(-min(G h, gdt_max))) e / h."""
    if e == 0.0:
        return r
    gdt = -r / e * h
    if gdt < 1e-6:
        return r
    return -(1.0 - math.exp(-min(gdt, gdt_max))) / h * e


def applied_gain(r: float, e: float, h: float, gdt_max: float, k_lin: float) -> float:
    """The secant gain min(G h, gdt_max) / h the level applies (k_lin where G is not defined), for (G7)."""
    if e == 0.0 or -r / e * h < 1e-6:
        return k_lin
    return min(-r / e * h, gdt_max) / h


def level_rate(
    e: float, k_lin: float, c: float, tl: float, tu: float, h: float, gdt_max: float
) -> tuple[float, int, float]:
    """Reference rate of one level: -k e - c beta(e) (barrier_feedback) inside, fastest decay outside; and
    the secant gain applied."""
    r = -k_lin * e
    clips = 0
    if c > 0.0:
        beta, clips = barrier_feedback(e, tl, tu)
        r = -gdt_max / h * e if clips else r - c * beta
    return sampled_rate(r, e, h, gdt_max), clips, applied_gain(r, e, h, gdt_max, k_lin)


def _draw_error(rng: np.random.Generator, lo: float, up: float) -> float:
    """An error anywhere in the envelope, often close to (or just beyond) a bound."""
    u = rng.random()
    if u < 0.4:
        return float(rng.uniform(0.9 * lo, 0.9 * up))
    edge = up if rng.random() < 0.5 else lo
    frac = float(rng.choice([0.95, 0.99, 0.998, 0.9995, 1.0005, 1.05]))
    return edge * frac


CASES = [
    # (config overrides, axis): tau = 0, tau != k, tau = k (limit branch of (A3)); a wide per-sample cap so
    # the barrier feedback is not hidden by the decay cap; unequal envelope sides
    (
        {"actuator_tau_s": (0.0, 0.0, 0.0), "vehicle_tau_s": (0.0, 0.0, 0.0), "dead_time_s": (0.0, 0.0, 0.0)},
        0,
    ),
    # (the gain ceiling off where the barrier is meant to reach high gains: it would rarely pin cmd)
    ({"barrier_gain_ceiling": False}, 0),
    ({}, 2),
    ({"actuator_tau_s": (0.15, 0.15, 0.15), "usde_k_s": 0.15}, 1),
    ({"max_decay_per_sample": 20.0, "barrier_max_gain_v": 300.0, "barrier_gain_ceiling": False}, 0),
    ({"actuator_tau_s": (0.0, 0.0, 0.0), "max_decay_per_sample": 20.0, "barrier_max_gain_p": 400.0}, 2),
    # the e_s funnel on (Example 2 uses it; flight defaults leave it off)
    (
        {
            "funnel_rate": 3.0,
            "funnel_inf": 0.2,
            "funnel_pad": 0.05,
            "max_decay_per_sample": 20.0,
            "barrier_gain_ceiling": False,
        },
        1,
    ),
]


@pytest.mark.parametrize(("overrides", "axis"), CASES)
@pytest.mark.parametrize("seed", [0, 1])
def test_axis_step_matches_reference_functions(overrides: dict[str, Any], axis: int, seed: int) -> None:
    envs = list(PositionControllerConfig().envelopes)
    envs[axis] = Envelope(0.6, 1.4, 2.0, 0.4, 0.8)  # asymmetric: l_low != l_up
    envs[axis + 3] = Envelope(1.3, 0.7, 3.0, 1.0, 0.6)
    cfg = PositionControllerConfig(envelopes=tuple(envs), **overrides)
    p: AxisParams = axis_params_from(cfg, axis, ppc=True)
    rng = np.random.default_rng(seed)
    tau, k = p.tau_act, p.k_usde
    xa, xb = float(rng.normal()), float(rng.normal())
    st: AxisState = axis_reset(xa, xb)
    t = 0.0
    seen = {"clip_a": 0, "clip_b": 0, "sat": 0, "hold": 0, "learn": 0, "pinned": 0, "long": 0}
    if p.fun_a > 0.0:
        seen["funnel"] = 0
    if p.gmax_a < math.inf or p.gmax_b < math.inf:  # ppc under a gain cap
        seen["policy_capped"] = 0
    fun0 = math.nan  # the funnel's initial half-width, set on the first step
    for i in range(600):
        r = rng.random()
        if i == 0:
            dt = 0.0  # reset step: no sample period yet
        elif r < 0.06:
            dt = 0.0
        elif r < 0.08:
            dt = -0.005
        elif r < 0.12:
            dt = float(rng.uniform(0.11, 0.3))  # longer than learn_dt_max_s
        else:
            dt = float(rng.uniform(0.005, 0.04))
        if dt > 0.0:
            t += dt
        t_env = t
        th_a = p.env_a.theta(t_env)
        th_b = p.env_b.theta(t_env)
        tl_a, tu_a = p.env_a.l_low * th_a, p.env_a.l_up * th_a
        tl_b, tu_b = p.env_b.l_low * th_b, p.env_b.l_up * th_b
        xad, xbd = float(rng.normal()), float(rng.normal())
        xbd_dot = float(rng.normal(scale=2.0))
        xad_dot = xbd  # quadrotor: p_d' = v_d (axis_pre takes it separately)
        xa = xad + _draw_error(rng, -tl_a, tu_a)
        xb = xbd + _draw_error(rng, -tl_b, tu_b)
        g_b = float(rng.uniform(0.5, 2.0))

        pre = axis_pre(p, st, t_env, dt, xa, xb, xad, xad_dot, xbd, xbd_dot, g_b)
        h = dt if dt > 0.0 else p.dt_nominal

        # envelope bounds
        close(pre.lo_a, -tl_a, "lo_a", i)
        close(pre.up_a, tu_a, "up_a", i)
        close(pre.lo_b, -tl_b, "lo_b", i)
        close(pre.up_b, tu_b, "up_b", i)
        e_a, e_b = xa - xad, xb - xbd
        close(pre.e_a, e_a, "e_a", i)
        close(pre.e_b, e_b, "e_b", i)

        # 1. USDE: usde_step_scalar, plus the actuator model's lag (A1)-(A3) when tau > 0
        xbf_r, uf_r, dh_r = usde_step_scalar(st.xb, st.xbf, st.uf, xb, st.gu, dt, k)
        am_r = st.am
        if dt > 0.0 and tau > 0.0:
            c = st.am - st.gu
            lag = lag_uf_response(c, dt, tau, k)
            uf_r += lag
            dh_r -= lag
            am_r = st.gu + c * math.exp(-dt / tau)
        elif dt > 0.0:
            am_r = st.gu
        close(pre.xbf, xbf_r, "USDE xbf", i)
        close(pre.uf, uf_r, "USDE uf", i)
        close(pre.dh_b, dh_r, "USDE delta_hat", i)
        close(pre.am, am_r, "modelled applied input a_m (A2)", i)
        close(pre.de_a, xb - xad_dot, "e_a' estimate", i)  # known chain: f_a = 0, B = 1

        # 2. level 1: barrier feedback on e_a, sampled, then the clip of cmd into the e_b envelope
        gmax = min(p.gdt_max, p.gmax_a * h)
        gcap_a = gmax / h
        r_a, clips_a, g_a = level_rate(e_a, p.k_a, p.c_a, tl_a, tu_a, h, gmax)
        cmd = (xad_dot + r_a) / p.b - xbd
        wid = p.rho * (tu_b + tl_b)
        lo, hi = wid - tl_b, tu_b - wid
        pinned = 1 if cmd > hi else (-1 if cmd < lo else 0)  # from this sample's command, held or not
        if dt > 0.0 or st.cmdf != st.cmdf:
            seen["pinned"] += pinned != 0
            cmd = min(max(cmd, lo), hi)
        else:
            cmd = st.cmd  # repeated sample: the command is held
            seen["hold"] += 1
        close(pre.cmd, cmd, "virtual command (level-1 barrier feedback)", i)

        # 3. level 2: barrier feedback on e_s in the e_b envelope re-centred on cmd, feed-forward lead (A5)
        e_s = e_b - pre.cmd
        close(pre.e_s, e_s, "e_s", i)
        gmax = min(p.gdt_max, p.gmax_b * h)
        tl2, tu2 = pre.cmd + tl_b, tu_b - pre.cmd
        if p.fun_a > 0.0:  # funnel |e_s| < rho_s(t) on the lagging side of a pinned command
            if fun0 != fun0:
                fun0 = max(abs(e_s) + p.fun_pad, p.fun_inf)
            rho_s = (fun0 - p.fun_inf) * math.exp(-p.fun_a * t_env) + p.fun_inf
            if pinned > 0 and rho_s < tl2:
                tl2 = rho_s
                seen["funnel"] += 1
            elif pinned < 0 and rho_s < tu2:
                tu2 = rho_s
                seen["funnel"] += 1
        r_b, clips_b, g_b_used = level_rate(e_s, p.k_b, p.c_b, tl2, tu2, h, gmax)
        lead = 0.0
        if tau > 0.0 and dt > 0.0 and st.adp == st.adp:
            lead = min(max(tau * (xbd_dot - st.adp) / dt, -FF_LEAD_MAX), FF_LEAD_MAX)
        close(pre.u_d, (pre.xb_ref_dot + lead - dh_r + r_b) / g_b, "u_d (level-2 barrier feedback)", i)
        assert pre.clips - st.clips == clips_a + clips_b, f"step {i}: feedback clip count"
        seen["clip_a"] += clips_a
        seen["clip_b"] += clips_b

        # 4. critic policy (35) with the weights before the update; under a gain ceiling (ppc) its gains use
        # only the room the barrier leaves (G7)
        u_star = axis_policy(e_a, e_s, st.w, g_b, p.r)
        if p.gmax_a < math.inf or p.gmax_b < math.inf:
            room_a = max(gcap_a - g_a, 0.0) * g_b_used
            room_b = max(gmax / h - g_b_used, 0.0)
            u_star = axis_policy_capped(e_a, e_s, st.w, g_b, p.r, room_a, room_b)
            seen["policy_capped"] += u_star != axis_policy(e_a, e_s, st.w, g_b, p.r)
        close(pre.u_star, u_star, "critic policy u*", i)

        # applied input: sometimes saturated (then the critic does not learn), as the chain controller does
        raw = pre.u_d + pre.u_star
        u_max = float(rng.uniform(0.5, 3.0))
        sat = abs(raw) > u_max
        u_app = max(-u_max, min(u_max, raw)) if sat else raw
        if rng.random() < 0.05:  # an input the controller did not ask for (e.g. the limiter's xy scaling)
            u_app, sat = float(rng.normal()), True
        seen["sat"] += sat
        learn = not sat

        new, psi = axis_post(p, st, pre, dt, xa, xb, u_app, g_b, learn)

        # cost rate: quadratic terms plus Qc (b(e_a) + b(e_b)), envelope.barrier
        b_a, cb_a = barrier(e_a, tl_a, tu_a)
        b_b, cb_b = barrier(e_b, tl_b, tu_b)
        psi_r = p.q_a * e_a**2 + p.q_s * e_s**2 + p.r * u_star**2 + p.qc * (b_a + b_b)
        close(psi, psi_r, "cost rate psi (barrier cost)", i)
        assert new.clips - pre.clips == cb_a + cb_b, f"step {i}: barrier cost clip count"

        # weight law: Phi = axis_phi with the estimated error rates, e_s' from (A4), then axis_weight_step
        gu = g_b * u_app
        close(new.gu, gu, "applied g u", i)
        if learn and 0.0 < dt <= p.learn_dt_max_s:
            seen["learn"] += 1
            ga = gu + (lag_mean(pre.am - gu, dt, tau) if tau > 0.0 else 0.0)
            de_s = dh_r + ga - pre.xb_ref_dot
            phi = axis_phi(e_a, e_s, xb - xad_dot, de_s)
            # Phi is the derivative of axis_basis along (e_a', e_s') (central difference: exact, quadratic)
            sp, sm = (
                axis_basis(e_a + (xb - xad_dot), e_s + de_s),
                axis_basis(e_a - (xb - xad_dot), e_s - de_s),
            )
            for j in range(3):
                assert abs(phi[j] - 0.5 * (sp[j] - sm[j])) <= 1e-9 * (1.0 + abs(phi[j])), f"step {i}: dsigma"
            n_r, s_r, w_r = axis_weight_step(st.n, st.s, st.w, phi, psi_r, dt, p.ell, p.ups, p.w_lo, p.w_hi)
        else:
            if dt > 0.11:
                seen["long"] += 1
            n_r, s_r, w_r = st.n, st.s, st.w
        for j in range(6):
            close(new.n[j], n_r[j], f"critic N[{j}]", i)
        for j in range(3):
            close(new.s[j], s_r[j], f"critic S[{j}]", i)
            close(new.w[j], w_r[j], f"critic W[{j}]", i)
        st = new

    # the sequence did reach every branch it is meant to exercise
    for name, count in seen.items():
        assert count > 0, f"branch {name} never reached ({seen})"
    assert max(abs(v) for v in st.w) > 1e-3, "the critic never learnt anything"


# --- the 3-axis step: its first step, odd inputs, lambda_min -----------------------------------------


def same_output(a: StepOutput, b: StepOutput, what: str) -> None:
    for name in StepOutput.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(y, np.ndarray):
            assert isinstance(x, np.ndarray) and x.shape == y.shape and x.dtype == y.dtype, f"{what}: {name}"
            ok = np.all((x == y) | (np.abs(x - y) <= TOL * (1.0 + np.abs(y))) | (np.isnan(x) & np.isnan(y)))
            assert ok, f"{what}: {name}: kernel {x} != reference {y}"
        elif isinstance(y, float):
            assert type(x) is float, f"{what}: {name} is {type(x)}"
            assert x == y or abs(x - y) <= TOL * (1.0 + abs(y)) or (x != x and y != y), f"{what}: {name}"
        else:
            assert type(x) is type(y) and x == y, f"{what}: {name}: kernel {x!r} != reference {y!r}"


def same_states(a: tuple[AxisState, ...], b: tuple[AxisState, ...], what: str) -> None:
    for ax, (sa, sb) in enumerate(zip(a, b, strict=True)):
        for name, x, y in zip(AxisState._fields, sa, sb, strict=True):
            xs, ys = np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float))
            ok = (xs == ys) | (np.abs(xs - ys) <= TOL * (1.0 + np.abs(ys))) | (np.isnan(xs) & np.isnan(ys))
            assert np.all(ok), f"{what}: axis {ax} state {name}: kernel {x} != reference {y}"


def test_flown_first_step_resets_like_reset_and_odd_inputs_are_converted() -> None:
    """A fresh controller resets itself on its first step (kernel reset_axes = chain.axis_reset); integer,
    read-only and strided inputs are converted (never a new compile), a wrong length is an error."""
    cfg = PositionControllerConfig()
    ref = RefSample(np.array([0.5, -0.2, -2.0]), np.array([0.1, 0.2, 0.0]), np.array([0.0, 0.3, 0.0]))
    p, v = np.array([1.0, 0.0, -2.0]), np.array([0.0, 0.5, 0.0])
    a, b = ChainPositionController(cfg), ChainPositionController(cfg)
    b.reset(3.0, p, v, ref)
    same_output(a.step(3.0, p, v, ref), b.step(3.0, p, v, ref), "first step")
    same_states(a.states, b.states, "first step")
    st = a.states[0]
    assert (st.xa, st.xb, st.xaf, st.xbf) == (1.0, 0.0, 1.0, 0.0)  # axis_reset at the first sample
    ro = p.copy()
    ro.flags.writeable = False
    strided = np.repeat(v, 2)[::2]
    n_sigs = len(kernel.step_kernel().signatures)
    out_odd = a.step(3.02, ro, strided, RefSample(np.array([0, 0, -2]), ref.v_ned_mps, ref.a_ned_mps2))
    ref2 = RefSample(np.array([0.0, 0.0, -2.0]), ref.v_ned_mps, ref.a_ned_mps2)
    same_output(out_odd, b.step(3.02, p, v, ref2), "converted inputs")
    assert len(kernel.step_kernel().signatures) == n_sigs == 1
    with pytest.raises(ValueError, match="3-vectors"):
        a.step(3.04, p[:2], v, ref)


def test_lambda_min_of_the_kernel_is_the_smallest_eigenvalue() -> None:
    """lambda_min(N) of the step's output (kernel common.sym3_lambda_min, closed form) against numpy's
    eigvalsh and critic.sym3_lambda_min, on random symmetric N (also the diagonal branch)."""
    rng = np.random.default_rng(7)
    for _ in range(3000):
        m = rng.normal(size=(3, 3))
        n = m @ m.T if rng.random() < 0.8 else np.diag(rng.random(3))
        n6 = np.array([n[0, 0], n[0, 1], n[0, 2], n[1, 1], n[1, 2], n[2, 2]])
        lam = kernel_common.sym3_lambda_min(n6, 0)
        close(lam, sym3_lambda_min(tuple(n6.tolist())), "lambda_min", 0)  # type: ignore[arg-type]
        assert abs(lam - np.linalg.eigvalsh(n)[0]) <= 1e-9 * (1.0 + np.abs(n).max())
