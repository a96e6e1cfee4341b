"""Where PX4 SIH's vertical dead time and lag come from: one `fidelity.py` run, split on PX4's own clock.

    PX4_PARAM_SDLOG_PROFILE=1035 FIDELITY_DUMP=PREFIX OFFBOARD_PX4_SITL=... \\
        python benchmarks/fidelity.py --instance 5 --seed 0 --px4-log DIR
    python benchmarks/px4_z_path.py DIR/*.ulg PREFIX-PX4.npz [--sim N]

The logger profile 1035 (default + estimator replay + system identification + high rate) records
``actuator_motors`` at every 4 ms tick; ``vehicle_local_position_groundtruth`` (SIH's true state, 50 Hz,
float) and ``hover_thrust_estimate`` are in the default profile. The z steps' send times (wall clock) are
placed on PX4's clock by the lower envelope of LOCAL_POSITION_NED's arrival minus its ``time_boot_ms``
(= ``vehicle_local_position.timestamp``), fitted as a line over +-1 s around each step. Printed:

1. per step, send -> the first ``actuator_motors`` sample with the new collective (mean of motors 1-4);
2. fidelity.py's first-order-plus-dead-time fit of SIH's true vz, from the sends on PX4's clock, and the
   same fit of fidelity.py's wall-clock data (HIL_STATE_QUATERNION arrival) for comparison;
3. a finer fit (lag 1 ms grid, dead time 0.5 ms grid, negative allowed) of the true vz against three
   inputs from the actuator steps on: the logged collective itself; ideal steps; ideal steps scaled by the
   logged hover thrust estimate (the collective PositionControl::_accelerationControl asks for,
   Th (1 - a_z / g)).

With ``--sim N``, also sim_bridge (``sihsim_quadx``, headless) through the same z steps N times, each at
a random phase of its loops, its true vz sampled at 25 Hz on its own clock and fitted the same way.
docs/benchmarks.md "Real PX4" (2026-12-16, 22:00) has the numbers.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from scipy.signal import lfilter

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.fidelity import fit_fopdt_velocity

G_MPS2 = 9.80665


def _topic(ulog: object, name: str) -> dict[str, np.ndarray]:
    for d in ulog.data_list:  # type: ignore[attr-defined]
        if d.name == name and d.multi_id == 0:
            return dict(d.data)
    raise SystemExit(f"px4_z_path: the ULog has no topic {name} (log with PX4_PARAM_SDLOG_PROFILE=1035)")


def wall_to_px4(te_s: np.ndarray, tb_s: np.ndarray, t_wall_s: float) -> float:
    """A wall time on PX4's clock: the lower envelope (lowest 10 % of the residuals, refitted 3 times) of
    arrival - time_boot over +-1 s, as a line in time_boot (PX4's clock runs a few % slower)."""
    m = (te_s > t_wall_s - 1.0) & (te_s < t_wall_s + 1.0)
    if np.count_nonzero(m) < 20:
        raise SystemExit(f"px4_z_path: too few LOCAL_POSITION_NED samples around t = {t_wall_s:.3f} s")
    x, y = tb_s[m], te_s[m] - tb_s[m]
    p = np.polyfit(x, y, 1)
    for _ in range(3):
        r = y - np.polyval(p, x)
        keep = r <= np.quantile(r, 0.1)
        p = np.polyfit(x[keep], y[keep], 1)
    g = np.linspace(x.min(), x.max(), 20001)
    return float(np.interp(t_wall_s, g + np.polyval(p, g), g))


def fit_input(
    t_in: np.ndarray, u_in: np.ndarray, t_s: np.ndarray, vz: np.ndarray
) -> tuple[float, float, float, float]:
    """vz(t) = vz0 + K int(lag_tau(u(t - L) - u0)) + b t - d int(vz), u held between samples: least squares
    over tau 20..80 ms (1 ms) and L -12..30 ms (0.5 ms). Returns (tau, L, K, rms)."""
    dt = 0.0005
    grid = np.arange(t_s[0] - 0.3, t_s[-1] + dt, dt)
    ug = u_in[np.clip(np.searchsorted(t_in, grid, side="right") - 1, 0, len(u_in) - 1)]
    v_int = np.concatenate(([0.0], np.cumsum(0.5 * (vz[1:] + vz[:-1]) * np.diff(t_s))))
    best = (math.inf, math.nan, math.nan, math.nan)
    for tau in np.arange(0.020, 0.0805, 0.001):
        a = math.exp(-dt / tau)
        integ = np.cumsum(lfilter([1.0 - a], [1.0, -a], ug - ug[0])) * dt
        for dead in np.arange(-0.012, 0.0302, 0.0005):
            ri = np.interp(t_s - dead, grid, integ)
            design = np.column_stack((ri - ri[0], np.ones_like(t_s), t_s - t_s[0], -v_int))
            coef, *_ = np.linalg.lstsq(design, vz, rcond=None)
            rss = float(np.sum((design @ coef - vz) ** 2))
            if rss < best[0]:
                best = (rss, float(tau), float(dead), float(coef[0]))
    return best[1], best[2], best[3], math.sqrt(best[0] / len(vz))


def sim_bridge_z_steps(seed: int) -> dict[str, float]:
    """fidelity.py's z steps (-1, +1, 0 m/s^2 for 1 / 1 / 1.2 s after 0.5 s of 0) on sim_bridge's
    sihsim_quadx in process, from a settled hover at 2 m, on its own clock."""
    from sim_bridge.simulation import SimConfig, Simulation

    nan = math.nan
    n3 = (nan, nan, nan)
    rng = np.random.default_rng(seed)
    sim = Simulation(SimConfig.ideal(airframe="sihsim_quadx"))
    hover = (0.0, 0.0, -2.0)
    sim.set_position_target_local_ned(1, 3576, hover, n3, n3, nan, nan)
    sim.command_long(176, (1, 6, 0, nan, nan, nan, nan))
    sim.command_long(400, (1, nan, nan, nan, nan, nan, nan))
    for _ in range(400):  # 8 s: climb and settle
        sim.set_position_target_local_ned(1, 3576, hover, n3, n3, nan, nan)
        sim.step(0.02)
    sim.step(sim.dt_s * int(rng.integers(0, 40)))  # a random phase of the 125 Hz position loop
    phase = int(rng.integers(0, 40))  # and of the 25 Hz samples
    ts: list[float] = []
    vz: list[float] = []

    def hold(duration_s: float, acc_d: float) -> None:
        t_end = sim.time_s + duration_s
        while sim.time_s < t_end - 1e-9:
            sim.set_position_target_local_ned(1, 3135, n3, n3, (0.0, 0.0, acc_d), nan, nan)
            sim.step(sim.dt_s)
            if round(sim.time_s / sim.dt_s) % 40 == phase:
                ts.append(sim.time_s)
                vz.append(sim.truth.v_ned_mps[2])

    t_start = sim.time_s
    hold(0.5, 0.0)
    steps = []
    for value, duration_s in ((-1.0, 1.0), (1.0, 1.0), (0.0, 1.2)):
        steps.append((sim.time_s, value))
        hold(duration_s, value)
    return fit_fopdt_velocity(np.array(ts), np.array(vz), [(t_start, 0.0), *steps])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("ulog", help="PX4's ULog of the fidelity.py run (--px4-log)")
    ap.add_argument("dump", help="fidelity.py's FIDELITY_DUMP file for PX4 (PREFIX-PX4.npz)")
    ap.add_argument("--sim", type=int, default=0, help="also fly sim_bridge's sihsim_quadx N times")
    args = ap.parse_args()
    try:
        from pyulog import ULog
    except ImportError:
        raise SystemExit("px4_z_path: needs pyulog (pip install -e '.[px4log]')") from None
    for path in (args.ulog, args.dump):
        if not Path(path).is_file():
            raise SystemExit(f"px4_z_path: {path}: no such file")
    ulog = ULog(args.ulog)
    am = _topic(ulog, "actuator_motors")
    ta = am["timestamp"] * 1e-6
    coll = np.mean([am[f"control[{i}]"] for i in range(4)], axis=0)
    gt = _topic(ulog, "vehicle_local_position_groundtruth")
    tg, vzg = gt["timestamp"] * 1e-6, gt["vz"]
    hte = _topic(ulog, "hover_thrust_estimate")
    th_t, th = hte["timestamp"] * 1e-6, hte["hover_thrust"]
    d = np.load(args.dump)
    te, tb = d["te"], d["tb_ms"] / 1000.0
    steps_wall = [(float(a), float(b)) for a, b in d["steps_z"]]
    if len(steps_wall) < 2:
        raise SystemExit(f"px4_z_path: {args.dump}: no z steps (steps_z)")

    steps = [(wall_to_px4(te, tb, t), v) for t, v in steps_wall]
    steps_act = []
    print("1. send (PX4 clock) -> actuator_motors collective")
    for s, val in steps:
        i0 = int(np.searchsorted(ta, s - 0.1))
        base = float(np.median(coll[i0 : i0 + 10]))
        j = i0 + int(np.argmax(np.abs(coll[i0:] - base) > 0.02))
        steps_act.append((float(ta[j]), val))
        late_ms = 1e3 * (ta[j] - s)
        print(f"   step to {val:+.0f} m/s^2 at {s:.4f} s: {base:.3f} -> {coll[j]:.3f} {late_ms:.1f} ms later")

    t0, t1 = steps[0][0] - 0.5, steps[-1][0] + 1.2
    m = (tg >= t0) & (tg < t1)
    print("2. fidelity.py's fit (dead time, lag s)")
    f = fit_fopdt_velocity(tg[m], vzg[m], [(t0, 0.0), *steps])
    print(f"   PX4 clock, true vz 50 Hz, from the sends:       {f['dead_s']:.4f} {f['lag_s']:.4f}")
    f = fit_fopdt_velocity(tg[m], vzg[m], [(t0, 0.0), *steps_act])
    print(f"   PX4 clock, true vz 50 Hz, from actuator steps:  {f['dead_s']:.4f} {f['lag_s']:.4f}")
    tt, vzt = d["tt"], d["vzt"]
    w0 = steps_wall[0][0] - 0.5
    mw = (tt >= w0) & (tt < steps_wall[-1][0] + 1.2)
    f = fit_fopdt_velocity(tt[mw], vzt[mw], [(w0, 0.0), *steps_wall])
    print(f"   wall clock, HIL_STATE_QUATERNION (fidelity.py): {f['dead_s']:.4f} {f['lag_s']:.4f}")

    first = steps_act[0][0]
    ma = (ta >= t0 - 0.3) & (ta < t1)
    u0 = float(np.median(coll[(ta > first - 0.2) & (ta < first)]))
    k_u = float(np.median(coll[(ta > first) & (ta < steps_act[1][0])]) - u0) / steps_act[0][1]
    acc = np.zeros_like(ta)
    for s, val in steps_act:
        acc[ta >= s] = val
    th_at = th[np.clip(np.searchsorted(th_t, ta, side="right") - 1, 0, len(th) - 1)]
    inputs = {
        "the logged collective": coll,
        "ideal steps": np.where(ta < first, coll, u0 + k_u * acc),
        "ideal steps x hover thrust estimate": np.where(ta < first, coll, th_at * (1.0 - acc / G_MPS2)),
    }
    print("3. fine fit of the true vz (lag s, dead time ms, gain m/s^2 per unit collective, rms mm/s)")
    for name, u in inputs.items():
        tau, dead, gain, rms = fit_input(ta[ma], u[ma], tg[m], vzg[m])
        print(f"   {name:36s} {tau:.3f} {1e3 * dead:+5.1f} {gain:7.2f} {1e3 * rms:.2f}")
    after = (ta >= first) & (ta < t1)
    hold = (th_t >= first) & (th_t < t1)
    rest = coll - inputs["ideal steps x hover thrust estimate"]
    rest_rms = float(np.sqrt(np.mean(rest[after] ** 2)))
    print(
        f"   hover thrust estimate over the steps: {th[hold].min():.4f}..{th[hold].max():.4f}; collective"
        f" - Th (1 - a/g): rms {1e3 * rest_rms:.2f}e-3"
    )
    for seed in range(args.sim):
        f = sim_bridge_z_steps(seed)
        print(f"4. sim_bridge sihsim_quadx, its clock, seed {seed}: {f['dead_s']:.4f} {f['lag_s']:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
