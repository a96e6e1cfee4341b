"""sim_bridge against real PX4 v1.16 SITL (SIH): the same scripted manoeuvres on both, side by side.

Both vehicles are started here and flown at once over MAVLink/UDP by the same client code (pymavlink
encoding, a raw socket per vehicle): PX4 from ``--px4`` or ``OFFBOARD_PX4_SITL`` (the unpacked
``px4-sitl-sih`` directory or its ``.tar.zst``), instance ``--instance`` (default 11), fresh parameters;
sim_bridge as ``python -m sim_bridge`` on free ports, with its ground-truth link on. The script, per vehicle:

1. on the ground 3 s: stream rates, estimate z (boot offset) and its noise;
2. DO_SET_MODE OFFBOARD with no setpoint stream, then arm: the results and the STATUSTEXTs;
3. position setpoints 2 m up, arm, climb; hover 3 s: estimate noise, mean estimated vz, truth vz;
4. acceleration steps (type_mask 3135), x then z: a first-order-plus-dead-time fit (gain, lag, dead
   time, with a bias) of the acceleration response -- north: what the attitude commands (-g tan tilt,
   from ATTITUDE at 100 Hz); down: fitted to the true vertical velocity (25 Hz), with drag;
5. a 2 m position step in x: rise time (10-90 %) and overshoot;
6. setpoint stream stopped: the failsafe's mode, system_status and timing;
7. NAV_LAND: time to landed (EXTENDED_SYS_STATE) and to auto-disarm, and their texts.

Also: HEARTBEAT delay after each mode command's ACK. Prints a table with the PX4/sim ratio and, with
``--json``, the raw numbers. About 80 s of wall time (both fly at once, in real time).

    OFFBOARD_PX4_SITL=/path/px4-sitl-sih python benchmarks/fidelity.py [--instance 11] [--seed 0] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink
from scipy.signal import lfilter

ROOT = Path(__file__).resolve().parents[1]
NAN = math.nan
G_MPS2 = 9.80665
N3 = (NAN, NAN, NAN)
POS_MASK, ACC_MASK = 3576, 3135  # position only / acceleration only, yaw ignored
POSCTL, OFFBOARD, LAND = 196608, 393216, 100925440
MODE_NAMES = {50593792: "Hold", POSCTL: "Position", OFFBOARD: "Offboard", LAND: "Land", 84148224: "Return"}
RATE_TYPES = (
    "HEARTBEAT",
    "SYS_STATUS",
    "ATTITUDE",
    "ATTITUDE_QUATERNION",
    "LOCAL_POSITION_NED",
    "GLOBAL_POSITION_INT",
    "HIGHRES_IMU",
    "EXTENDED_SYS_STATE",
    "ODOMETRY",
    "GPS_RAW_INT",
)


# streams the manoeuvres do not read: switched off after the rates are measured (SET_MESSAGE_INTERVAL -1)
UNUSED_STREAMS = (24, 31, 33, 74, 83, 85, 105, 141, 147, 230, 241, 331)


class Failed(Exception):
    """A manoeuvre could not be completed (the vehicle did not do what it was asked)."""


class _Writer:
    def __init__(self, sock: socket.socket, dst: tuple[str, int]) -> None:
        self.sock, self.dst = sock, dst

    def write(self, buf: bytes) -> None:
        with contextlib.suppress(OSError):
            self.sock.sendto(buf, self.dst)


class Probe:
    """One vehicle's client: sends first (PX4 latches this socket), GCS heartbeat 1 Hz, the current
    setpoint at 20 Hz; logs every message with its arrival time; reads the ground-truth link."""

    def __init__(self, api_port: int, sysid: int, truth_port: int) -> None:
        self.sysid = sysid
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)  # no drops on a busy machine
        self.mav = mavlink.MAVLink(
            _Writer(self.sock, ("127.0.0.1", api_port)), srcSystem=245, srcComponent=190
        )
        self.tsock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.tsock.bind(("127.0.0.1", truth_port))
        self.tsock.settimeout(0.2)
        self.log: list[tuple[float, str, Any]] = []
        self.truth: list[tuple[float, Any]] = []
        self.lock = threading.Lock()
        self.done = threading.Event()
        self.sp: tuple[int, tuple[float, float, float], tuple[float, float, float]] | None = None
        self.last_sp_sent = 0.0
        self._sp_lock = threading.Lock()
        self.threads = [threading.Thread(target=f, daemon=True) for f in (self._rx, self._truth_rx, self._tx)]
        for t in self.threads:
            t.start()

    def close(self) -> None:
        self.done.set()
        for t in self.threads:
            t.join(1.0)
        self.sock.close()
        self.tsock.close()

    def _read(self, sock: socket.socket, sink: Any) -> None:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        while not self.done.is_set():
            try:
                data, _ = sock.recvfrom(65535)
            except OSError:
                continue
            now = time.monotonic()
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:
                continue
            for msg in msgs:
                if msg.get_type() != "BAD_DATA":
                    sink(now, msg)

    def _rx(self) -> None:
        def sink(now: float, msg: Any) -> None:
            with self.lock:
                self.log.append((now, msg.get_type(), msg))

        self._read(self.sock, sink)

    def _truth_rx(self) -> None:
        def sink(now: float, msg: Any) -> None:
            if msg.get_type() == "HIL_STATE_QUATERNION":
                with self.lock:
                    self.truth.append((now, msg))

        self._read(self.tsock, sink)

    def send_sp(self) -> None:
        with self._sp_lock:
            sp = self.sp
            if sp is None:
                return
            mask, pos, acc = sp
            self.mav.set_position_target_local_ned_send(0, self.sysid, 1, 1, mask, *pos, *N3, *acc, NAN, NAN)
            self.last_sp_sent = time.monotonic()

    def set_sp(
        self, mask: int, pos: tuple[float, float, float] = N3, acc: tuple[float, float, float] = N3
    ) -> float:
        """Change the streamed setpoint and send it at once; returns the send time."""
        self.sp = (mask, pos, acc)
        self.send_sp()
        return self.last_sp_sent

    def _tx(self) -> None:
        next_hb = 0.0
        while not self.done.is_set():
            now = time.monotonic()
            if now >= next_hb:
                self.mav.heartbeat_send(6, 8, 0, 0, 0)
                next_hb = now + 1.0
            self.send_sp()
            self.done.wait(0.05)

    def command(self, cmd: int, *params: float, timeout_s: float = 2.0) -> tuple[int | None, float]:
        p = list(params) + [NAN] * (7 - len(params))
        t0 = time.monotonic()
        n0 = len(self.log)
        self.mav.command_long_send(self.sysid, 1, cmd, 0, *p)
        while time.monotonic() - t0 < timeout_s:
            for t, ty, msg in self.since_index(n0):
                if ty == "COMMAND_ACK" and msg.command == cmd:
                    return int(msg.result), t
            time.sleep(0.005)
        return None, time.monotonic()

    def since_index(self, n0: int) -> list[tuple[float, str, Any]]:
        with self.lock:
            return self.log[n0:]

    def since(self, t0: float, mtype: str, t1: float = math.inf) -> list[tuple[float, Any]]:
        with self.lock:
            return [(t, m) for t, ty, m in self.log if t0 <= t < t1 and ty == mtype]

    def last(self, mtype: str) -> Any:
        with self.lock:
            for _, ty, m in reversed(self.log):
                if ty == mtype:
                    return m
        return None

    def wait_for(self, pred: Any, timeout_s: float, what: str) -> float:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            if pred():
                return time.monotonic()
            time.sleep(0.01)
        raise Failed(f"no {what} within {timeout_s:g} s")

    def texts(self, t0: float, t1: float = math.inf) -> list[tuple[float, int, str]]:
        """Reassembled STATUSTEXTs (chunks joined by id) with their first arrival time."""
        out: list[tuple[float, int, str]] = []
        by_id: dict[int, int] = {}
        for t, m in self.since(t0, "STATUSTEXT", t1):
            text = m.text if isinstance(m.text, str) else m.text.decode("utf-8", "replace")
            tid = getattr(m, "id", 0)
            if tid and tid in by_id:
                i = by_id[tid]
                out[i] = (out[i][0], out[i][1], out[i][2] + text)
                continue
            if tid:
                by_id[tid] = len(out)
            out.append((t, int(m.severity), text))
        return out


# ---------------------------------------------------------------------------------------------- analysis
def _fit_lag_dead(
    t_s: np.ndarray,
    y: np.ndarray,
    steps: list[tuple[float, float]],
    integrate: bool,
    extra: dict[str, np.ndarray],
) -> dict[str, float]:
    """Least squares y(t) = K r(t - L) + c + sum_i e_i x_i(t), r = the first-order lag tau of the piecewise
    constant u (``steps`` [(time, value)]) -- or its integral when ``integrate`` -- over a (tau, L) grid."""
    dt = 0.001
    grid = np.arange(t_s[0] - 0.5, t_s[-1] + dt, dt)
    u = np.zeros_like(grid)
    for t_step, value in steps:
        u[grid >= t_step] = value
    best: dict[str, float] = {"rss": math.inf}
    for tau in np.geomspace(0.005, 0.5, 60):
        r = lfilter([1.0 - math.exp(-dt / tau)], [1.0, -math.exp(-dt / tau)], u)  # exact ZOH first order
        if integrate:
            r = np.cumsum(r) * dt
        for dead in np.arange(0.0, 0.3, 0.0025):
            ri = np.interp(t_s - dead, grid, r)
            design = np.column_stack((ri - ri[0] if integrate else ri, np.ones_like(t_s), *extra.values()))
            coef, *_ = np.linalg.lstsq(design, y, rcond=None)
            rss = float(np.sum((design @ coef - y) ** 2))
            if rss < best["rss"]:
                best = {"rss": rss, "gain": float(coef[0]), "lag_s": float(tau), "dead_s": float(dead)}
                best.update((name, float(c)) for name, c in zip(extra, coef[2:], strict=True))
    best["rms"] = math.sqrt(best["rss"] / len(y))
    return best


def fit_fopdt(t_s: np.ndarray, a: np.ndarray, steps: list[tuple[float, float]]) -> dict[str, float]:
    """The measured acceleration a(t) = K lag_tau(u(t - L)) + b: gain K, lag tau, dead time L, bias b."""
    return _fit_lag_dead(t_s, a, steps, False, {})


def fit_fopdt_velocity(t_s: np.ndarray, v: np.ndarray, steps: list[tuple[float, float]]) -> dict[str, float]:
    """As :func:`fit_fopdt`, on the velocity (for noisy accelerations), with drag d and a bias b:
    v(t) = v0 + K int(lag_tau(u(t - L))) + b t - d int(v)."""
    v_int = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t_s))))
    return _fit_lag_dead(t_s, v, steps, True, {"bias_mps2": t_s - t_s[0], "drag_per_s": -v_int})


def _tilt_acc(probe: Probe, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """The horizontal (north) acceleration the attitude commands, -g (R e_z)_x / (R e_z)_z, from ATTITUDE."""
    rows = probe.since(t0, "ATTITUDE", t1)
    t = np.array([r[0] for r in rows])
    ph, th, ps = (np.array([getattr(m, k) for _, m in rows]) for k in ("roll", "pitch", "yaw"))
    bx = np.cos(ps) * np.sin(th) * np.cos(ph) + np.sin(ps) * np.sin(ph)
    bz = np.cos(th) * np.cos(ph)
    return t, -G_MPS2 * bx / bz


def _series(probe: Probe, t0: float, t1: float, attr: str) -> tuple[np.ndarray, np.ndarray]:
    rows = probe.since(t0, "LOCAL_POSITION_NED", t1)
    return np.array([t for t, _ in rows]), np.array([getattr(m, attr) for _, m in rows])


def _truth_z(probe: Probe, t0: float, t1: float, alt0_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground truth (arrival time, NED z relative to the ground [m], vz [m/s]) from HIL_STATE_QUATERNION."""
    with probe.lock:
        rows = [(t, m) for t, m in probe.truth if t0 <= t < t1]
    t = np.array([r[0] for r in rows])
    return (
        t,
        np.array([-(m.alt / 1000.0 - alt0_m) for _, m in rows]),
        np.array([m.vz / 100.0 for _, m in rows]),
    )


def _error_stats(probe: Probe, t0: float, t1: float, alt0_m: float) -> dict[str, float]:
    """Estimate minus truth (truth interpolated to the estimate's arrival times): z and vz mean and std."""
    te, ze = _series(probe, t0, t1, "z")
    _, vze = _series(probe, t0, t1, "vz")
    tt, zt, vzt = _truth_z(probe, t0 - 0.2, t1 + 0.2, alt0_m)
    if len(tt) < 2 or len(te) < 2:
        return {}
    ez = ze - np.interp(te, tt, zt)
    evz = vze - np.interp(te, tt, vzt)
    return {
        "z_err_mean_m": float(np.mean(ez)),
        "z_err_std_m": _std(ez),
        "vz_err_mean_mps": float(np.mean(evz)),
        "vz_err_std_mps": _std(evz),
    }


def _std(x: np.ndarray) -> float:
    return float(np.std(x)) if len(x) > 1 else NAN


# ---------------------------------------------------------------------------------------------- manoeuvres
@dataclass
class Result:
    name: str
    values: dict[str, Any] = field(default_factory=dict)
    error: str = ""


def _mode_change(
    probe: Probe, res: Result, key: str, cmd: int, *params: float, want: int | None
) -> int | None:
    r, t_ack = probe.command(cmd, *params)
    res.values[f"{key}_result"] = r
    if want is not None and r == 0:
        with contextlib.suppress(Failed):
            t = probe.wait_for(
                lambda: (probe.last("HEARTBEAT") or _NoHb).custom_mode == want, 3.0, "heartbeat"
            )
            res.values.setdefault("hb_after_ack_s", []).append(t - t_ack)
    return r


class _NoHb:
    custom_mode = -1
    base_mode = 0
    system_status = -1


def fly(probe: Probe, res: Result) -> None:
    v = res.values
    probe.wait_for(lambda: probe.last("LOCAL_POSITION_NED") is not None, 30.0, "LOCAL_POSITION_NED")
    time.sleep(1.0)
    # 1. on the ground
    t0 = time.monotonic()
    time.sleep(3.0)
    t1 = time.monotonic()
    with probe.lock:
        counts: dict[str, int] = {}
        for t, ty, _ in probe.log:
            if t0 <= t < t1:
                counts[ty] = counts.get(ty, 0) + 1
        n_truth = sum(1 for t, _ in probe.truth if t0 <= t < t1)
    v["rates_hz"] = {ty: counts.get(ty, 0) / (t1 - t0) for ty in RATE_TYPES}
    v["rates_hz"]["HIL_STATE_QUATERNION (truth)"] = n_truth / (t1 - t0)
    for msgid in UNUSED_STREAMS:  # less to send and to parse from here on (both vehicles alike)
        probe.command(511, msgid, -1, timeout_s=0.5)
    _, z = _series(probe, t0, t1, "z")
    _, vz = _series(probe, t0, t1, "vz")
    v["ground_z_m"], v["ground_z_std_m"], v["ground_vz_std_mps"] = float(np.mean(z)), _std(z), _std(vz)
    with probe.lock:
        alts = [m.alt / 1000.0 for t, m in probe.truth if t0 <= t < t1]
    if not alts:
        raise Failed("no ground truth (HIL_STATE_QUATERNION)")
    alt0 = float(np.mean(alts))
    v["ground_err"] = _error_stats(probe, t0, t1, alt0)
    # 2. OFFBOARD without a setpoint stream, then arm
    _mode_change(probe, res, "offboard_no_stream", 176, 1, 6, 0, want=OFFBOARD)
    ta = time.monotonic()
    v["arm_no_stream_result"], _ = probe.command(400, 1)
    time.sleep(0.5)
    v["arm_refusal_texts"] = [text for _, _, text in probe.texts(ta)]
    # 3. climb 2 m on position setpoints, hover
    lp = probe.last("LOCAL_POSITION_NED")
    home = (lp.x, lp.y, lp.z)
    hover = (home[0], home[1], home[2] - 2.0)
    probe.set_sp(POS_MASK, hover)
    time.sleep(1.0)
    _mode_change(probe, res, "offboard", 176, 1, 6, 0, want=OFFBOARD)
    ta = time.monotonic()
    v["arm_result"], _ = probe.command(400, 1)
    if v["arm_result"] != 0:
        raise Failed(f"arming refused ({v['arm_result']})")
    probe.wait_for(lambda: abs(probe.last("LOCAL_POSITION_NED").z - hover[2]) < 0.15, 20.0, "climb to 2 m")
    time.sleep(3.0)
    th = time.monotonic()
    time.sleep(3.0)
    te = time.monotonic()
    _, z = _series(probe, th, te, "z")
    _, vz = _series(probe, th, te, "vz")
    with probe.lock:
        tvz = [m.vz / 100.0 for t, m in probe.truth if th <= t < te]
    v["hover_z_std_m"], v["hover_vz_std_mps"] = _std(z), _std(vz)
    v["hover_vz_mean_mps"] = float(np.mean(vz))
    v["hover_truth_vz_mean_mps"] = float(np.mean(tvz)) if tvz else NAN
    v["hover_err"] = _error_stats(probe, th, te, alt0)
    v["takeoff_texts"] = [text for _, _, text in probe.texts(ta, th)]
    # 4. acceleration steps: x, then z (back to the hover point in between)
    for axis, amp in (("x", 1.5), ("z", -1.0)):
        steps: list[tuple[float, float]] = []
        acc = [0.0, 0.0, 0.0]
        idx = 0 if axis == "x" else 2
        t_start = probe.set_sp(ACC_MASK, acc=(0.0, 0.0, 0.0))
        time.sleep(0.5)
        for value, hold_s in ((amp, 1.0), (-amp, 1.0), (0.0, 1.2)):
            acc[idx] = value
            steps.append((probe.set_sp(ACC_MASK, acc=(acc[0], acc[1], acc[2])), value))
            time.sleep(hold_s)
        t_end = time.monotonic()
        if axis == "x":
            ts, a = _tilt_acc(probe, t_start, t_end)
            fit = fit_fopdt(ts, a, [(t_start, 0.0), *steps])
        else:
            # the IMU of PX4 SIH is too noisy for a direct fit, and EKF2's vz wanders: fit the true
            # vertical velocity (the ground-truth link)
            ts, _, vz = _truth_z(probe, t_start, t_end, 0.0)
            fit = fit_fopdt_velocity(ts, vz, [(t_start, 0.0), *steps])
        v[f"acc_{axis}"] = fit
        v[f"acc_{axis}_steps"] = [(t, value) for t, value in steps]
        probe.set_sp(POS_MASK, hover)
        probe.wait_for(lambda: _near(probe, hover, 0.3), 15.0, "return to the hover point")
        time.sleep(1.0)
    # 5. position step 2 m in x
    lp = probe.last("LOCAL_POSITION_NED")
    x0 = lp.x
    target = (hover[0] + 2.0, hover[1], hover[2])
    t_step = probe.set_sp(POS_MASK, target)
    time.sleep(6.0)
    ts, x = _series(probe, t_step, time.monotonic(), "x")
    frac = (x - x0) / (target[0] - x0)
    t10 = ts[np.argmax(frac >= 0.1)] if np.any(frac >= 0.1) else NAN
    t90 = ts[np.argmax(frac >= 0.9)] if np.any(frac >= 0.9) else NAN
    v["pos_step_rise_s"] = float(t90 - t10)
    v["pos_step_overshoot_pct"] = float(max(0.0, (np.max(frac) - 1.0) * 100.0))
    # 6. offboard loss: stop the stream
    probe.sp = None
    t_last = probe.last_sp_sent
    probe.wait_for(lambda: probe.last("HEARTBEAT").custom_mode != OFFBOARD, 6.0, "failsafe mode")
    t_hb = time.monotonic()
    hb = probe.last("HEARTBEAT")
    v["loss_mode"] = MODE_NAMES.get(hb.custom_mode, str(hb.custom_mode))
    v["loss_system_status"] = int(hb.system_status)
    v["loss_hb_s"] = t_hb - t_last
    texts = probe.texts(t_last)
    v["loss_texts"] = [text for _, _, text in texts]
    v["loss_text_s"] = next((t - t_last for t, _, text in texts if text.startswith("Failsafe")), NAN)
    time.sleep(1.0)
    # 7. land
    with probe.lock:
        v["land_from_m"] = probe.truth[-1][1].alt / 1000.0 - alt0
    tl = time.monotonic()
    _mode_change(probe, res, "land", 21, want=LAND)
    t_landed = probe.wait_for(lambda: probe.last("EXTENDED_SYS_STATE").landed_state == 1, 25.0, "landed")
    t_disarm = probe.wait_for(lambda: not probe.last("HEARTBEAT").base_mode & 128, 8.0, "auto-disarm")
    v["land_s"] = t_landed - tl
    v["disarm_after_landed_s"] = t_disarm - t_landed
    v["land_texts"] = [text for _, _, text in probe.texts(tl)]
    dump = os.environ.get("FIDELITY_DUMP")
    if dump:  # the raw estimate and truth z series, for looking at by hand
        te, ze = _series(probe, 0.0, math.inf, "z")
        tt, zt, vzt = _truth_z(probe, 0.0, math.inf, alt0)
        with probe.lock:  # the vehicle's clock (time_boot_ms) against arrival, to place PX4's ULog
            tb = [float(m.time_boot_ms) for _, ty, m in probe.log if ty == "LOCAL_POSITION_NED"]
        steps_z = np.array(v.get("acc_z_steps", []), dtype=np.float64)
        np.savez(
            f"{dump}-{res.name}.npz", te=te, ze=ze, tt=tt, zt=zt, vzt=vzt, tb_ms=np.array(tb), steps_z=steps_z
        )


def _near(probe: Probe, p: tuple[float, float, float], tol_m: float) -> bool:
    lp = probe.last("LOCAL_POSITION_NED")
    return math.dist((lp.x, lp.y, lp.z), p) < tol_m and math.hypot(lp.vx, lp.vy, lp.vz) < 0.3


def run_vehicle(name: str, api_port: int, sysid: int, truth_port: int, out: dict[str, Result]) -> None:
    res = Result(name)
    out[name] = res
    probe = Probe(api_port, sysid, truth_port)
    try:
        fly(probe, res)
    except Failed as exc:
        res.error = str(exc)
    finally:
        probe.sp = None
        probe.close()


# ---------------------------------------------------------------------------------------------- vehicles
def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def px4_dir(arg: str | None, tmp: Path) -> Path:
    src = arg or os.environ.get("OFFBOARD_PX4_SITL")
    if not src:
        raise SystemExit("fidelity: give the PX4 SITL with --px4 or OFFBOARD_PX4_SITL (dir or .tar.zst)")
    path = Path(src).expanduser()
    if path.is_dir():
        if not (path / "run-px4-sih.sh").exists():
            raise SystemExit(f"fidelity: {path}: no run-px4-sih.sh in this directory")
        return path
    if path.is_file() and path.name.endswith(".tar.zst"):
        dest = tmp / "px4"
        dest.mkdir()
        cmd = f"zstd -dc '{path}' | tar -x -C '{dest}'"
        if subprocess.run(cmd, shell=True, check=False).returncode != 0:
            raise SystemExit(f"fidelity: {path}: cannot unpack (needs zstd and tar)")
        found = sorted(dest.rglob("run-px4-sih.sh"))
        if not found:
            raise SystemExit(f"fidelity: {path}: no run-px4-sih.sh inside")
        return found[0].parent
    raise SystemExit(f"fidelity: {path}: not a directory or a .tar.zst")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--px4", default=None, help="PX4 SITL dir or .tar.zst (default: $OFFBOARD_PX4_SITL)")
    ap.add_argument("--instance", type=int, default=11, help="PX4 instance number (default 11)")
    ap.add_argument("--seed", type=int, default=0, help="sim_bridge seed (default 0)")
    ap.add_argument(
        "--airframe", default="sihsim_quadx", help="sim_bridge airframe (default sihsim_quadx, SIH's)"
    )
    ap.add_argument("--json", action="store_true", help="print the raw results as JSON too")
    ap.add_argument("--px4-log", default=None, help="copy PX4's ULog files (log/**/*.ulg) into this dir")
    args = ap.parse_args()
    if not 0 <= args.instance <= 200:
        raise SystemExit(f"fidelity: --instance {args.instance}: must be 0..200")
    results: dict[str, Result] = {}
    with tempfile.TemporaryDirectory(prefix="fidelity-") as tmp_s:
        tmp = Path(tmp_s)
        px4 = px4_dir(args.px4, tmp)
        work = tmp / "px4-work"
        start = subprocess.run(
            [str(px4 / "run-px4-sih.sh"), "start", str(work), str(args.instance)],
            capture_output=True,
            text=True,
            check=False,
        )
        if start.returncode != 0:
            raise SystemExit(f"fidelity: PX4 did not start: {(start.stderr or start.stdout).strip()[-300:]}")
        api_sim, truth_sim = _free_port(), _free_port()
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        sim = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sim_bridge",
                "--api-port",
                str(api_sim),
                "--api-remote-port",
                str(_free_port()),
                "--no-gcs",
                "--sysid",
                str(args.instance + 1),
                "--truth-port",
                str(truth_sim),
                "--seed",
                str(args.seed),
                "--airframe",
                args.airframe,
                "--exit-with-parent",
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            i = args.instance
            threads = [
                threading.Thread(target=run_vehicle, args=("PX4", 14580 + i, i + 1, 19410 + i, results)),
                threading.Thread(target=run_vehicle, args=("sim", api_sim, i + 1, truth_sim, results)),
            ]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
        finally:
            sim.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                sim.wait(5)
            subprocess.run([str(px4 / "run-px4-sih.sh"), "stop", str(work)], capture_output=True, check=False)
            if args.px4_log:
                _keep_ulogs(work, Path(args.px4_log))
    print_table(results["PX4"], results["sim"])
    if args.json:
        print(
            json.dumps(
                {k: {"values": r.values, "error": r.error} for k, r in results.items()}, indent=1, default=str
            )
        )
    return 0 if not (results["PX4"].error or results["sim"].error) else 1


def _keep_ulogs(work: Path, dest: Path) -> None:
    """Copy PX4's flight logs (ULog, every uORB topic the default logger profile records) out of the
    instance directory before it is deleted."""
    dest.mkdir(parents=True, exist_ok=True)
    for ulg in sorted(work.glob("log/**/*.ulg")):
        shutil.copy2(ulg, dest / ulg.name)
        print(f"fidelity: PX4 log kept: {dest / ulg.name}", file=sys.stderr)


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return "nan" if math.isnan(x) else f"{x:.3g}" if abs(x) < 1000 else f"{x:.0f}"
    if isinstance(x, list):
        return " | ".join(_fmt(e) for e in x) if x else "-"
    if isinstance(x, str):
        return repr(x)[1:-1]
    return str(x)


def print_table(px4: Result, sim: Result) -> None:
    rows: list[tuple[str, Any, Any]] = []
    p, s = dict(px4.values), dict(sim.values)
    for d in (p, s):
        for phase in ("ground", "hover"):
            for key, value in d.get(f"{phase}_err", {}).items():
                d[f"{phase}_{key}"] = value
    for axis in ("x", "z"):
        for key, label in (
            ("dead_s", "dead time s"),
            ("lag_s", "lag s"),
            ("gain", "gain"),
            ("drag_per_s", "drag 1/s"),
            ("rms", "fit rms (x: m/s^2, z: m/s)"),
        ):
            rows.append(
                (
                    f"acc step {axis}: {label}",
                    p.get(f"acc_{axis}", {}).get(key, NAN),
                    s.get(f"acc_{axis}", {}).get(key, NAN),
                )
            )
    for key, label in (
        ("pos_step_rise_s", "pos step 2 m: rise 10-90 % s"),
        ("pos_step_overshoot_pct", "pos step 2 m: overshoot %"),
        ("ground_z_m", "ground: estimate z m"),
        ("ground_z_std_m", "ground: z std m"),
        ("ground_vz_std_mps", "ground: vz std m/s"),
        ("hover_z_std_m", "hover: z std m"),
        ("hover_vz_std_mps", "hover: vz std m/s"),
        ("hover_vz_mean_mps", "hover: mean est. vz m/s"),
        ("hover_truth_vz_mean_mps", "hover: mean truth vz m/s"),
        ("ground_z_err_std_m", "ground: z - truth std m"),
        ("ground_vz_err_mean_mps", "ground: vz - truth mean m/s"),
        ("ground_vz_err_std_mps", "ground: vz - truth std m/s"),
        ("hover_z_err_mean_m", "hover: z - truth mean m (vs ground)"),
        ("hover_z_err_std_m", "hover: z - truth std m"),
        ("hover_vz_err_mean_mps", "hover: vz - truth mean m/s"),
        ("hover_vz_err_std_mps", "hover: vz - truth std m/s"),
        ("offboard_no_stream_result", "OFFBOARD w/o stream: result"),
        ("arm_no_stream_result", "then arm: result"),
        ("arm_refusal_texts", "then arm: texts"),
        ("takeoff_texts", "takeoff texts"),
        ("loss_mode", "offboard loss: mode"),
        ("loss_system_status", "offboard loss: system_status"),
        ("loss_text_s", "offboard loss: 'Failsafe' text after s"),
        ("loss_hb_s", "offboard loss: heartbeat after s"),
        ("loss_texts", "offboard loss: texts"),
        ("land_from_m", "land: from height m"),
        ("land_s", "land: to landed s"),
        ("disarm_after_landed_s", "land: disarm after landed s"),
        ("land_texts", "land: texts"),
        ("hb_after_ack_s", "heartbeat after mode ACK s"),
    ):
        rows.append((label, p.get(key, NAN), s.get(key, NAN)))
    for ty in (*RATE_TYPES, "HIL_STATE_QUATERNION (truth)"):
        rows.append((f"rate {ty} Hz", p.get("rates_hz", {}).get(ty, NAN), s.get("rates_hz", {}).get(ty, NAN)))
    w = max(len(r[0]) for r in rows)
    print(f"{'quantity':<{w}}  {'PX4 1.16 SIH':>22}  {'sim_bridge':>22}  PX4/sim")
    for label, a, b in rows:
        if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
            ratio = f"{a / b:.2f}" if b and math.isfinite(a) and math.isfinite(b) else "-"
            print(f"{label:<{w}}  {_fmt(float(a)):>22}  {_fmt(float(b)):>22}  {ratio}")
        else:
            same = "same" if a == b else "differs"
            print(f"{label:<{w}}  {_fmt(a):>22}  {_fmt(b):>22}  {same}")
    for r in (px4, sim):
        if r.error:
            print(f"{r.name}: FAILED: {r.error}")


if __name__ == "__main__":
    sys.exit(main())
