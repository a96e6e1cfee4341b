"""Know the vehicle (pure): the identification manoeuvre and the fit of its response.

What is identified, per NED axis: the response of the *applied* acceleration to the acceleration setpoint the
controller sends (what PX4 makes of SET_POSITION_TARGET_LOCAL_NED type_mask 3135: tilt and collective thrust),
as the controller sees it through the estimate, i.e. including the telemetry and link latency. Model:

    (I1) w(t) = u_k  for  t_k + d <= t < t_{k+1} + d    the setpoint sent at sample k, held, after dead time d
    (I2) a' = (w - a) / tau                             first-order lag of the applied acceleration
    (I3) v(t_i) = v0_j + c_j (t_i - t_j) + K * integral_{t_0}^{t_i} a dt    measured velocity at sample i

and, with the measured positions, a linear drag (SIH and sim_bridge both have one; without it the lag
would be fitted to stand in for it):

    (I4) v' = K a - D v + c_j,   so (I3) gains the term  -D (p(t_i) - p(t_j)),

with one offset v0_j and drift c_j per segment j of ``SEGMENT_S`` (a constant acceleration bias: wind, hover
thrust error; the segments keep a slow model error from accumulating) and one gain K per axis. (I2) is
integrated exactly over the piecewise-constant w (the same exact discretisation as the controller's
actuator model, offboard/control/controller.py "Actuator model" (A1)-(A2)). For each (tau, d) on a grid,
v0, c and K are linear least squares; the (tau, d) of the least residual wins. The velocity sample at t_i is
measured before the setpoint u_i is computed from it, so u_i can only act after t_i.

The manoeuvre (``Manoeuvre``): in hover, a quiet window (noise, hover thrust), then per axis a sequence of
acceleration steps of +-A of two lengths, on top of the flight controller's own stabilising feedback; the
excitation stops while the vehicle is outside a box around the hover point. The fit uses what was sent (the
sum), so the feedback does not bias it (with white estimate noise).

Also here: the hover thrust (``hover_thrust``) from the autopilot's thrust setpoint (ATTITUDE_TARGET) and the
estimate's noise (``estimate_noise``). No I/O: the flight (offboard/flight/identify_flight.py) and the log
reader feed these arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from offboard.errors import OffboardError

G_MPS2 = 9.80665
AXES = ("x", "y", "z")
SEGMENT_S = 2.0  # length of the segments with their own velocity offset and drift in (I3), s
TAU_GRID_S = np.concatenate([np.arange(0.002, 0.02, 0.002), np.arange(0.02, 0.6001, 0.0025)])
DEAD_GRID_S = np.arange(0.0, 0.2001, 0.0025)
# Refusal thresholds (fit quality)
MIN_EXCITATION_MPS2 = 0.6  # rms of the detrended setpoint on the axis (hover noise feedback alone: ~0.3)
MAX_RESIDUAL_RATIO = 0.5  # rms residual / rms of the (segment-detrended) velocity: R^2 >= 0.75
LEAD_S = 0.2  # each axis's fit window starts this long before its first step (hover, a settled state)
GAIN_RANGE = (0.5, 2.0)  # K outside: the axis is not doing what the model says


class IdentifyError(OffboardError):
    """An identification that cannot be trusted: too little excitation, too large a residual, no data."""


# --- the manoeuvre ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Manoeuvre:
    """Acceleration steps per axis, relative to the start of the tracking phase (a hover plan).

    Timeline: ``quiet_s`` of hover, then for x, y, z in turn the pattern ``steps`` (sign, duration s) scaled
    by ``amplitude_mps2``, then ``tail_s`` of hover. Inside a box of half-width ``box_m`` around the position
    at the start and below ``speed_max_mps`` only: outside, no excitation (the controller brings the vehicle
    back)."""

    # vertical larger: PX4's vertical velocity estimate is the noisier one (baro); tilt 8.7 deg at 1.5 m/s^2
    amplitude_mps2: tuple[float, float, float] = (1.5, 1.5, 2.0)
    quiet_s: float = 2.0
    # eight edges at spacings 0.2-0.8 s (a spread of frequencies), zero mean, then hover
    steps: tuple[tuple[float, float], ...] = (
        (1.0, 0.8),
        (-1.0, 0.8),
        (1.0, 0.4),
        (-1.0, 0.4),
        (1.0, 0.2),
        (-1.0, 0.2),
        (1.0, 0.6),
        (-1.0, 0.6),
        (0.0, 1.0),
    )
    tail_s: float = 1.0
    box_m: float = 1.0
    speed_max_mps: float = 1.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(a) and 0.0 <= a <= 4.0 for a in self.amplitude_mps2):
            raise IdentifyError(f"identification amplitude_mps2 must be in [0, 4], got {self.amplitude_mps2}")
        if not (math.isfinite(self.box_m) and 0.1 <= self.box_m <= 5.0):
            raise IdentifyError(f"identification box_m must be in [0.1, 5] m, got {self.box_m}")
        if not (math.isfinite(self.speed_max_mps) and 0.1 <= self.speed_max_mps <= 5.0):
            raise IdentifyError(
                f"identification speed_max_mps must be in [0.1, 5] m/s, got {self.speed_max_mps}"
            )
        if self.quiet_s < 0 or self.tail_s < 0 or any(d <= 0 for _, d in self.steps):
            raise IdentifyError("identification durations must be positive")

    @property
    def axis_s(self) -> float:
        return float(sum(d for _, d in self.steps))

    @property
    def duration_s(self) -> float:
        return self.quiet_s + 3 * self.axis_s + self.tail_s

    def nominal_ned_mps2(self, t_s: float) -> np.ndarray:
        """The excitation at ``t_s`` after the start of tracking, box ignored (NED, gravity excluded)."""
        out = np.zeros(3)
        s = t_s - self.quiet_s
        if s < 0.0:
            return out
        axis = int(s // self.axis_s)
        if axis > 2:
            return out
        s -= axis * self.axis_s
        for sign, d in self.steps:
            if s < d:
                out[axis] = sign * self.amplitude_mps2[axis]
                return out
            s -= d
        return out

    def axis_window_s(self, axis: int) -> tuple[float, float]:
        """The fit window of ``axis`` (0, 1, 2), relative to the start of tracking."""
        t0 = self.quiet_s + axis * self.axis_s
        return t0 - LEAD_S, t0 + self.axis_s

    def excitation_ned_mps2(
        self, t_s: float, offset_ned_m: np.ndarray, velocity_ned_mps: np.ndarray | None = None
    ) -> np.ndarray:
        """``nominal_ned_mps2``, or zero while the vehicle is more than ``box_m`` from the start point or
        faster than ``speed_max_mps`` on an axis (a stalled link holds the last setpoint: the speed grows)."""
        if float(np.max(np.abs(offset_ned_m))) > self.box_m:
            return np.zeros(3)
        if velocity_ned_mps is not None and float(np.max(np.abs(velocity_ned_mps))) > self.speed_max_mps:
            return np.zeros(3)
        return self.nominal_ned_mps2(t_s)


# --- the fit --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AxisFit:
    axis: str
    tau_s: float  # first-order lag (I2)
    dead_time_s: float  # d (I1)
    gain: float  # K (I3): applied / commanded
    drag_per_s: float  # D (I4): velocity-proportional deceleration (0 when fitted without positions)
    residual_mps: float  # rms velocity residual of the best fit
    excitation_mps2: float  # rms of the detrended setpoint
    response_mps: float  # rms of the segment-detrended measured velocity
    first_order_tau_s: float  # best tau with d = 0 (a single lag standing for lag + dead time)
    samples: int

    @property
    def equivalent_lag_s(self) -> float:
        """tau + d: the first-order lag with the same mean delay."""
        return self.tau_s + self.dead_time_s

    def problem(self) -> str | None:
        """Why this fit is not to be trusted (one line), or None."""
        if self.excitation_mps2 < MIN_EXCITATION_MPS2:
            return (
                f"axis {self.axis}: excitation too small ({self.excitation_mps2:.3f} m/s^2 rms < "
                f"{MIN_EXCITATION_MPS2} m/s^2)"
            )
        if self.residual_mps > MAX_RESIDUAL_RATIO * self.response_mps:
            return (
                f"axis {self.axis}: fit residual too large ({self.residual_mps:.4f} m/s rms, "
                f"{self.residual_mps / max(self.response_mps, 1e-12):.0%} of the response; max "
                f"{MAX_RESIDUAL_RATIO:.0%})"
            )
        if not GAIN_RANGE[0] <= self.gain <= GAIN_RANGE[1]:
            return f"axis {self.axis}: gain {self.gain:.2f} outside {GAIN_RANGE} (the response is not a lag)"
        if self.tau_s >= TAU_GRID_S[-1] - 1e-9 or self.dead_time_s >= DEAD_GRID_S[-1] - 1e-9:
            return (
                f"axis {self.axis}: tau {self.tau_s:.3f} s / dead time {self.dead_time_s:.3f} s at the edge "
                "of the search grid"
            )
        return None


def _segments(t_s: np.ndarray, segment_s: float) -> np.ndarray:
    """The basis of (I3)'s per-segment offset and drift, (N, 2 * segments)."""
    idx = np.floor((t_s - t_s[0]) / segment_s).astype(int)
    # a short last segment joins the one before it
    n_seg = int(idx[-1]) + 1
    if n_seg > 1 and (t_s[-1] - (t_s[0] + (n_seg - 1) * segment_s)) < 0.5 * segment_s:
        idx[idx == n_seg - 1] = n_seg - 2
        n_seg -= 1
    basis = np.zeros((len(t_s), 2 * n_seg))
    for j in range(n_seg):
        m = idx == j
        t0 = t_s[m][0]
        basis[m, 2 * j] = 1.0
        basis[m, 2 * j + 1] = t_s[m] - t0
    return basis


def lagged_integral(t_s: np.ndarray, u: np.ndarray, tau_s: np.ndarray, dead_s: float) -> np.ndarray:
    """integral_{t_0}^{t_i} a dt of (I1)-(I2), exactly, for every tau in ``tau_s``: shape (N, len(tau_s)).

    Before its first switch the input is u_0 and the state a = u_0 (at rest on the first setpoint)."""
    n = len(t_s)
    taus = np.asarray(tau_s, dtype=float)
    # event times: every sample (evaluate) and every switch t_k + d (k >= 1, new input u_k)
    sw_t = t_s[1:] + dead_s
    times = np.concatenate([t_s, sw_t])
    kind = np.concatenate([np.zeros(n, dtype=int), np.ones(n - 1, dtype=int)])
    ref = np.concatenate([np.arange(n), np.arange(1, n)])
    order = np.lexsort((-kind, times))  # at equal times: the switch before the evaluation
    times, kind, ref = times[order], kind[order], ref[order]
    out = np.zeros((n, len(taus)))
    a = np.full(len(taus), float(u[0]))
    x = np.zeros(len(taus))
    w = float(u[0])
    t_prev = float(t_s[0])
    for t, k, r in zip(times.tolist(), kind.tolist(), ref.tolist(), strict=True):
        if t > t_prev:
            h = t - t_prev
            e = np.exp(-h / taus)
            x += w * h + (a - w) * taus * (1.0 - e)  # exact integral of (A1) over the held input
            a = w + (a - w) * e  # (A2)
            t_prev = t
        if k == 1:
            w = float(u[r])
        else:
            out[r] = x
    return out


def fit_axis(
    t_s: np.ndarray,
    u_mps2: np.ndarray,
    v_mps: np.ndarray,
    *,
    axis: str = "x",
    segment_s: float = SEGMENT_S,
    tau_grid_s: np.ndarray = TAU_GRID_S,
    dead_grid_s: np.ndarray = DEAD_GRID_S,
    p_m: np.ndarray | None = None,
) -> AxisFit:
    """Fit (I1)-(I3) to one axis: sample times (s, increasing), setpoints sent at them and velocities measured
    at them; with the measured positions ``p_m`` also the drag D of (I4). Raises IdentifyError for data that
    cannot be fitted (too short, not increasing, non-finite)."""
    t = np.asarray(t_s, dtype=float)
    u = np.asarray(u_mps2, dtype=float)
    v = np.asarray(v_mps, dtype=float)
    p = np.zeros_like(t) if p_m is None else np.asarray(p_m, dtype=float)
    if not (t.shape == u.shape == v.shape == p.shape and t.ndim == 1):
        raise IdentifyError(f"axis {axis}: times, setpoints and velocities differ in shape")
    if len(t) < 50:
        raise IdentifyError(f"axis {axis}: only {len(t)} samples in the identification window (need 50)")
    if not all(bool(np.all(np.isfinite(a))) for a in (t, u, v, p)):
        raise IdentifyError(f"axis {axis}: non-finite samples in the identification window")
    if np.any(np.diff(t) <= 0):
        raise IdentifyError(f"axis {axis}: sample times are not increasing")
    basis = _segments(t, segment_s)
    pinv = np.linalg.pinv(basis)
    pv = v - basis @ (pinv @ v)  # the velocity with (I3)'s offsets and drifts projected out
    response = float(np.sqrt(np.mean(pv**2)))
    # (I4): integral of v over the segment = p - p(segment start); projected like the rest
    q = p - basis[:, 0::2] @ np.array([p[basis[:, 2 * j] > 0][0] for j in range(basis.shape[1] // 2)])
    pq = q - basis @ (pinv @ q)
    qq, qv = float(pq @ pq), float(pq @ pv)
    vv = float(pv @ pv)
    n = len(t)
    ut = np.column_stack([np.ones_like(t), t - t[0]])
    u_det = u - ut @ np.linalg.lstsq(ut, u, rcond=None)[0]
    excitation = float(np.sqrt(np.mean(u_det**2)))

    def best_for(dead: float) -> tuple[float, int, float, float]:
        x = lagged_integral(t, u, tau_grid_s, dead)
        px = x - basis @ (pinv @ x)
        xx = np.einsum("ij,ij->j", px, px)
        xv = px.T @ pv
        xq = px.T @ pq
        k = xv / np.where(xx > 0, xx, 1.0)  # K alone (D = 0)
        mdrag = np.zeros_like(k)
        if qq > 1e-12:  # K and D together: the 2x2 normal equations per tau; D >= 0 (a drag, not a push)
            det = xx * qq - xq**2
            det = np.where(np.abs(det) > 1e-300, det, 1e-300)
            k2 = (xv * qq - xq * qv) / det
            m2 = (xx * qv - xq * xv) / det  # the coefficient of q, -D
            use = m2 <= 0.0
            k, mdrag = np.where(use, k2, k), np.where(use, m2, 0.0)
        ss = np.maximum(vv - k * xv - mdrag * qv, 0.0)  # the residual of a least-squares solution
        rms = np.sqrt(ss / n)
        j = int(np.argmin(rms))
        return float(rms[j]), j, float(k[j]), float(-mdrag[j]) + 0.0  # (no -0.0)

    best = (math.inf, 0, 1.0, 0.0, 0.0)
    first_order = best_for(0.0)
    for dead in dead_grid_s.tolist():
        rms, j, k, drag = first_order if dead == 0.0 else best_for(dead)
        if rms < best[0]:
            best = (rms, j, k, drag, dead)
    rms, j, k, drag, dead = best
    return AxisFit(
        axis=axis,
        tau_s=float(tau_grid_s[j]),
        dead_time_s=float(dead),
        gain=k,
        drag_per_s=drag,
        residual_mps=rms,
        excitation_mps2=excitation,
        response_mps=response,
        first_order_tau_s=float(tau_grid_s[first_order[1]]),
        samples=len(t),
    )


# --- hover thrust and noise ---------------------------------------------------------------------------------


def hover_thrust(
    thrust: np.ndarray, cos_tilt: np.ndarray, t_s: np.ndarray, vz_t_s: np.ndarray, vz_mps: np.ndarray
) -> float:
    """The normalised collective thrust that holds the vehicle, from the autopilot's thrust setpoints
    ``thrust`` (ATTITUDE_TARGET, 0..1) at times ``t_s`` with the tilt's cosine, and the measured vertical
    velocity (NED, down > 0) over the same window. With thrust T along body z, the vertical acceleration is
    a_z = g - g T cos(tilt) / T_h, so over the window T_h = g mean(T cos) / (g - mean a_z), mean a_z the
    velocity change over the window's length."""
    tr = np.asarray(thrust, dtype=float)
    c = np.asarray(cos_tilt, dtype=float)
    ok = np.isfinite(tr) & np.isfinite(c) & (tr > 0.0)
    if int(ok.sum()) < 5:
        raise IdentifyError(
            f"hover thrust: only {int(ok.sum())} thrust setpoints (ATTITUDE_TARGET) in the window"
        )
    t, tv, vz = np.asarray(t_s, dtype=float), np.asarray(vz_t_s, dtype=float), np.asarray(vz_mps, dtype=float)
    t0, t1 = float(t[ok][0]), float(t[ok][-1])
    m = (tv >= t0) & (tv <= t1)
    az = 0.0
    if int(m.sum()) >= 2 and t1 > t0:
        az = float((vz[m][-1] - vz[m][0]) / (tv[m][-1] - tv[m][0]))
    return float(G_MPS2 * np.mean(tr[ok] * c[ok]) / (G_MPS2 - az))


def estimate_noise(t_s: np.ndarray, x: np.ndarray, window_s: float = 0.5) -> float:
    """The white-noise level (1 sigma) of a signal that is smooth underneath: the rms residual of a quadratic
    fitted to each window of ``window_s``, corrected for the three fitted parameters."""
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(x, dtype=float)
    if len(t) < 10:
        raise IdentifyError(f"noise: only {len(t)} samples in the quiet window (need 10)")
    idx = np.floor((t - t[0]) / window_s).astype(int)
    ss, dof = 0.0, 0
    for j in np.unique(idx).tolist():
        m = idx == j
        n = int(m.sum())
        if n < 6:
            continue
        tt = t[m] - t[m].mean()
        basis = np.column_stack([np.ones(n), tt, tt**2])
        coef, *_ = np.linalg.lstsq(basis, y[m], rcond=None)
        r = y[m] - basis @ coef
        ss += float(r @ r)
        dof += n - 3
    if dof <= 0:
        raise IdentifyError("noise: the quiet window is too short")
    return math.sqrt(ss / dof)


# --- everything from one flight --------------------------------------------------------------------------


@dataclass(frozen=True)
class IdentifyData:
    """One identification flight's data (flight time t_s, NED, SI units).

    ``t_s``, ``setpoint_ned_mps2``, ``position_ned_m``, ``velocity_ned_mps``: one row per control step of the
    tracking window (the setpoint is the one computed from that row's measurement), which starts with the
    manoeuvre ``manoeuvre``. ``thrust_*``: the autopilot's thrust setpoints in the window, if any."""

    t_s: np.ndarray
    setpoint_ned_mps2: np.ndarray  # (N, 3)
    position_ned_m: np.ndarray  # (N, 3)
    velocity_ned_mps: np.ndarray  # (N, 3)
    manoeuvre: Manoeuvre = field(default_factory=Manoeuvre)
    thrust_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    thrust: np.ndarray = field(default_factory=lambda: np.zeros(0))
    thrust_cos_tilt: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True)
class Identification:
    axes: tuple[AxisFit, AxisFit, AxisFit]
    hover_thrust: float | None  # None: no thrust setpoints in the data (e.g. the in-process link)
    position_noise_m: tuple[float, float, float]
    velocity_noise_mps: tuple[float, float, float]
    rate_hz: float
    window_s: float

    def problems(self) -> list[str]:
        return [p for p in (a.problem() for a in self.axes) if p is not None]

    def check(self) -> None:
        """IdentifyError (one line) if any axis's fit is not to be trusted."""
        probs = self.problems()
        if probs:
            raise IdentifyError("refusing the identification: " + "; ".join(probs))

    def to_json_dict(self) -> dict[str, object]:
        def r(x: float, n: int = 4) -> float:
            return round(float(x), n)

        return {
            "axes": {
                a.axis: {
                    "tau_s": r(a.tau_s),
                    "dead_time_s": r(a.dead_time_s),
                    "gain": r(a.gain, 3),
                    "drag_per_s": r(a.drag_per_s, 3),
                    "first_order_tau_s": r(a.first_order_tau_s),
                    "residual_mps": r(a.residual_mps, 5),
                    "response_mps": r(a.response_mps),
                    "excitation_mps2": r(a.excitation_mps2),
                    "samples": a.samples,
                }
                for a in self.axes
            },
            "hover_thrust": None if self.hover_thrust is None else r(self.hover_thrust),
            "position_noise_m": [r(x, 5) for x in self.position_noise_m],
            "velocity_noise_mps": [r(x, 5) for x in self.velocity_noise_mps],
            "rate_hz": r(self.rate_hz, 2),
            "window_s": r(self.window_s, 2),
            "problems": self.problems(),
        }


def identify(data: IdentifyData) -> Identification:
    """Fit every axis, the hover thrust and the noise; the caller decides whether to ``check()`` it."""
    t = np.asarray(data.t_s, dtype=float)
    if len(t) < 50:
        raise IdentifyError(f"only {len(t)} control steps in the identification window (need 50)")
    u = np.asarray(data.setpoint_ned_mps2, dtype=float)
    p = np.asarray(data.position_ned_m, dtype=float)
    v = np.asarray(data.velocity_ned_mps, dtype=float)
    man = data.manoeuvre
    fits = []
    for i in range(3):
        lo, hi = man.axis_window_s(i)
        m = (t >= t[0] + lo) & (t < t[0] + hi)
        fits.append(fit_axis(t[m], u[m, i], v[m, i], axis=AXES[i], p_m=p[m, i]))
    quiet = t < t[0] + man.quiet_s
    pos_noise = tuple(estimate_noise(t[quiet], p[quiet, i]) for i in range(3))
    vel_noise = tuple(estimate_noise(t[quiet], v[quiet, i]) for i in range(3))
    th: float | None = None
    if len(data.thrust) > 0:
        th = hover_thrust(data.thrust, data.thrust_cos_tilt, data.thrust_t_s, t, v[:, 2])
    return Identification(
        axes=(fits[0], fits[1], fits[2]),
        hover_thrust=th,
        position_noise_m=(pos_noise[0], pos_noise[1], pos_noise[2]),
        velocity_noise_mps=(vel_noise[0], vel_noise[1], vel_noise[2]),
        rate_hz=float((len(t) - 1) / (t[-1] - t[0])),
        window_s=float(t[-1] - t[0]),
    )
