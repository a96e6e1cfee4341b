"""How much of PX4's own tracking error comes from its estimator: replays figure-8 logs offline.

    python benchmarks/px4_error_replay.py LOG.mcap [LOG.mcap ...] [--seeds 12]

For each log of a flight with ground truth (``offboard fly --truth``, e.g. the `px4` variant of
benchmarks/px4_figure8.py, on PX4 SIH or sim_bridge), the estimator's errors against the truth are taken
per axis (x, y) at 50 Hz over the flight: position, velocity, and the tilt of the attitude estimate as an
acceleration error (g times the difference of the estimated and true thrust direction). They are then fed
into an offline closed loop: PX4 v1.16's position law with its default gains (the same law as
sim_bridge/autopilot/position_control.py: MPC_XY_P 0.95, MPC_XY_VEL_P/I/D_ACC 1.8 / 0.4 / 0.2 with the 5 Hz
velocity derivative, the reference's acceleration as feed-forward) on a point mass with SIH's linear drag
(1 /s) and a 0.1 s first-order actuator lag, flying the log's own reference. Printed: the rms tracking
error against the estimate over the track phase with no errors, with all of them, and with each alone.
With ``--seeds N`` the same loop also flies sim_bridge's sihsim_quadx estimate-error model
(sim_bridge/estimator.py ``SIH_EKF2_ESTIMATE_ERROR``) for seeds 0..N-1: its mean and 10-90 % range.
docs/benchmarks.md "Real PX4" (2026-12-16, 19:00-19:30) has the numbers.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from offboard.recording.reader import read_log
from sim_bridge.estimator import SIH_EKF2_ESTIMATE_ERROR, EstimateError

G_MPS2 = 9.80665
DT_S = 0.02


def _body_z(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q.T
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)]).T


def _tilt_acc(q: np.ndarray) -> np.ndarray:
    b = _body_z(q)
    return G_MPS2 * (-b[:, :2]) / b[:, 2:3]


def log_errors(path: Path) -> dict[str, np.ndarray | float]:
    log = read_log(path)
    phases = log.messages("/flight/phase")
    t0 = next(p["t_s"] for p in phases if p["phase"] == "track")
    t1 = next(p["t_s"] for p in phases if p["t_s"] > t0)
    truth = [m for m in log.messages("/vehicle/ground_truth") if m["position_ned_m"][0] is not None]
    if not truth:
        raise SystemExit(f"{path}: no ground truth in the log (fly with --truth)")
    tt = np.array([m["t_s"] for m in truth])
    order = np.argsort(tt)
    tt = tt[order]
    tp = np.array([m["position_ned_m"] for m in truth])[order][:, :2]
    tv = np.array([m["velocity_ned_mps"] for m in truth])[order][:, :2]
    tq = np.array([m["q_ned_frd"] for m in truth])[order]
    lp = log.messages("/vehicle/local_position")
    lt = np.array([m["t_s"] for m in lp])
    ep_ = np.array([m["position_ned_m"] for m in lp])[:, :2]
    ev_ = np.array([m["velocity_ned_mps"] for m in lp])[:, :2]
    att = log.messages("/vehicle/attitude")
    at = np.array([m["t_s"] for m in att])
    aq = np.array([m["q_ned_frd"] for m in att])
    ref = log.messages("/reference")
    rt = np.array([r["t_s"] for r in ref])
    t = np.arange(t0 - 5.0, t1, DT_S)

    def on(ts: np.ndarray, x: np.ndarray) -> np.ndarray:
        return np.array([np.interp(t, ts, x[:, i]) for i in range(x.shape[1])]).T

    def ref_of(key: str) -> np.ndarray:
        return on(rt, np.array([r[key] for r in ref])[:, :2])

    return {
        "t": t,
        "t0": t0,
        "ep": on(lt, ep_) - on(tt, tp),
        "ev": on(lt, ev_) - on(tt, tv),
        # the vehicle flies its estimated tilt: the true thrust direction is off by the estimate's error
        "da": -(_tilt_acc(on(at, aq)) - _tilt_acc(on(tt, tq))),
        "rp": ref_of("position_ned_m"),
        "rv": ref_of("velocity_ned_mps"),
        "ra": ref_of("acceleration_ned_mps2"),
    }


def fly(d: dict, ep: np.ndarray, ev: np.ndarray, da: np.ndarray, tau_s: float = 0.1) -> np.ndarray:
    """rms of estimate - reference over the track, x and y."""
    rp, rv, ra, t = d["rp"], d["rv"], d["ra"], d["t"]
    p, v = rp[0].copy(), rv[0].copy()
    a_act, integ, vdot = np.zeros(2), np.zeros(2), np.zeros(2)
    k_d = 1.0 - np.exp(-DT_S * 2.0 * np.pi * 5.0)  # MPC_VELD_LP 5 Hz
    k_a = 1.0 - np.exp(-DT_S / tau_s)
    prev = None
    errs = []
    for k in range(len(t)):
        pe, ve = p + ep[k], v + ev[k]
        if prev is not None:
            vdot += k_d * ((ve - prev) / DT_S - vdot)
        prev = ve
        vel_err = rv[k] + 0.95 * (rp[k] - pe) - ve
        a_cmd = 1.8 * vel_err + integ - 0.2 * vdot + ra[k]
        integ += 0.4 * vel_err * DT_S
        a_act += k_a * (a_cmd - a_act)
        v = v + (a_act + da[k] - v) * DT_S  # SIH_KDV 1 N/(m/s) on 1 kg
        p = p + v * DT_S
        if t[k] >= d["t0"]:
            errs.append(pe - rp[k])
    return np.sqrt(np.mean(np.array(errs) ** 2, axis=0))


def model_errors(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    err = EstimateError(SIH_EKF2_ESTIMATE_ERROR, seed)
    ep, ev, da = [], [], []
    for k in range(n + 3000):  # 60 s in the air first: the in-air errors faded in
        err.step(k * DT_S, True)
        if k >= 3000:
            ep.append(err.position_m[:2])
            ev.append(err.velocity_mps[:2])
            q = err.attitude_q  # small rotation: thrust (0, 0, -g) turned by its inverse
            da.append((-2.0 * G_MPS2 * q[2], 2.0 * G_MPS2 * q[1]))
    return np.array(ep), np.array(ev), np.array(da)


def _fmt(x: np.ndarray) -> str:
    return f"{x[0]:.3f} {x[1]:.3f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("logs", nargs="+", type=Path)
    ap.add_argument("--seeds", type=int, default=0, help="also fly the sihsim_quadx model for N seeds")
    args = ap.parse_args()
    print("rms estimate - reference over the track, x y [m], PX4's position law offline")
    print(f"{'log':<34} {'none':>12} {'all':>12} {'position':>12} {'velocity':>12} {'tilt':>12}")
    d = None
    for path in args.logs:
        d = log_errors(path)
        z = np.zeros_like(d["ep"])
        cols = [
            fly(d, z, z, z),
            fly(d, d["ep"], d["ev"], d["da"]),
            fly(d, d["ep"], z, z),
            fly(d, z, d["ev"], z),
            fly(d, z, z, d["da"]),
        ]
        name = f"{path.parent.name}/{path.name}"[-34:]
        print(f"{name:<34} " + " ".join(f"{_fmt(c):>12}" for c in cols))
    if args.seeds > 0 and d is not None:
        runs = np.array([fly(d, *model_errors(len(d["t"]), s)) for s in range(args.seeds)])
        lo, hi = np.percentile(runs, 10, axis=0), np.percentile(runs, 90, axis=0)
        print(
            f"sihsim_quadx model, seeds 0-{args.seeds - 1} (reference of the last log): mean "
            f"{_fmt(runs.mean(axis=0))}, 10-90 % x {lo[0]:.3f}-{hi[0]:.3f} y {lo[1]:.3f}-{hi[1]:.3f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
