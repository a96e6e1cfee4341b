"""``offboard identify``: fly the identification manoeuvre with the FlightRunner, fit its log, write a profile

The flight is an ordinary hover plan (flights/identify.toml by default) flown by FlightRunner, so connection,
pre-stream, OFFBOARD, arming, takeoff, landing and every failsafe are the ones ``offboard fly`` uses. The only
difference is the controller: the plan's own controller, with the manoeuvre's excitation (offboard/identify.py
``Manoeuvre``) added to its setpoint during the tracking phase (``ExcitingController``). The runner records
the sum as ``/setpoint``, so the fit reads everything from the log (``identification_data``): the same code
fits a flight just flown and an old log (``--from-log``).
"""

from __future__ import annotations

import base64
import dataclasses
import json
import struct
import sys
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from offboard import __version__
from offboard.config import FlightPlan, load_plan
from offboard.control import PositionControllerConfig, make_position_controller
from offboard.errors import OffboardError
from offboard.flight.machine import Phase
from offboard.flight.runner import FlightResult, FlightRunner
from offboard.flight.session import interrupts_to
from offboard.identify import Identification, IdentifyData, IdentifyError, Manoeuvre, identify
from offboard.plans import shipped_path
from offboard.vehicle import VehicleProfile, profile_toml

IDENTIFY_PLAN = shipped_path("plan", "identify")
METHOD = (
    "acceleration steps per axis on top of the plan's controller in hover (offboard/identify.py Manoeuvre); "
    "fit of a first-order lag with dead time, gain and linear drag to the measured velocity (eq. I1-I4)"
)


class ExcitingController:
    """The plan's controller, with ``manoeuvre``'s excitation added to its setpoint while ``phase()`` is TRACK
    (time and box relative to the first tracking step). Everything else is the inner controller's."""

    def __init__(self, inner: Any, manoeuvre: Manoeuvre, phase: Callable[[], Phase | None]) -> None:
        self.inner = inner
        self.manoeuvre = manoeuvre
        self.phase = phase
        self._t0_s: float | None = None
        self._p0_ned_m: np.ndarray | None = None

    def reset(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: Any) -> None:
        self.inner.reset(t_s, p_ned_m, v_ned_mps, ref)

    def restart_envelope(self, t_s: float) -> None:
        self.inner.restart_envelope(t_s)

    def step(self, t_s: float, p_ned_m: np.ndarray, v_ned_mps: np.ndarray, ref: Any) -> Any:
        out = self.inner.step(t_s, p_ned_m, v_ned_mps, ref)
        if self.phase() is not Phase.TRACK or not bool(getattr(out, "valid", True)):
            return out
        p = np.asarray(p_ned_m, dtype=float)
        if self._t0_s is None:
            self._t0_s, self._p0_ned_m = t_s, p.copy()
        assert self._p0_ned_m is not None
        v = np.asarray(v_ned_mps, dtype=float)
        e = self.manoeuvre.excitation_ned_mps2(t_s - self._t0_s, p - self._p0_ned_m, v)
        if not e.any():
            return out
        return dataclasses.replace(out, accel_sp_ned_mps2=np.asarray(out.accel_sp_ned_mps2, dtype=float) + e)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def identification_plan(plan: FlightPlan, manoeuvre: Manoeuvre) -> FlightPlan:
    """``plan`` (a hover plan) with its tracking time set to the manoeuvre's."""
    if plan.trajectory.kind != "hover":
        raise OffboardError(
            f"{plan.source or plan.name}: identification needs a hover plan, not {plan.trajectory.kind!r}"
        )
    if plan.controller.variant == "px4":  # position setpoints: PX4's own loop would fight the steps
        raise OffboardError(
            f"{plan.source or plan.name}: identification needs a controller that sends acceleration "
            "setpoints only, not variant 'px4'"
        )
    return dataclasses.replace(plan, plan=dataclasses.replace(plan.plan, duration_s=manoeuvre.duration_s))


def fly_identification(
    plan: FlightPlan,
    link: Any,
    *,
    log_path: Path,
    speed: float = 1.0,
    connection: str = "",
    manoeuvre: Manoeuvre | None = None,
    record_raw: bool = True,
) -> FlightResult:
    """One identification flight on ``link``, recorded to ``log_path`` (required: the fit reads the log)."""
    man = manoeuvre or Manoeuvre()
    plan = identification_plan(plan, man)
    runner: FlightRunner

    def factory(cfg: PositionControllerConfig) -> ExcitingController:
        return ExcitingController(make_position_controller(cfg), man, lambda: runner.phase)

    runner = FlightRunner(
        plan,
        link,
        log_path=log_path,
        speed=speed,
        connection=connection,
        record_raw=record_raw,
        controller_factory=factory,
    )
    runner.open_log()
    with interrupts_to(runner):
        return runner.run()


# --- from the log ------------------------------------------------------------------------------------------

MSG_ATTITUDE_TARGET = 83


def attitude_target_thrust(raw: bytes) -> tuple[int, float] | None:
    """(time_boot_ms, thrust) of a raw ATTITUDE_TARGET frame (MAVLink 1 or 2), or None. Payload (common.xml,
    fields by size): time_boot_ms u32, q float[4], three body rates float, thrust float, type_mask u8;
    MAVLink 2 drops trailing zero bytes, so the payload is padded back."""
    if len(raw) < 8:
        return None
    if raw[0] == 0xFD:
        n, msgid, start = raw[1], int.from_bytes(raw[7:10], "little"), 10
    elif raw[0] == 0xFE:
        n, msgid, start = raw[1], raw[5], 6
    else:
        return None
    if msgid != MSG_ATTITUDE_TARGET:
        return None
    payload = bytes(raw[start : start + n]).ljust(37, b"\0")
    t_ms, thrust = struct.unpack_from("<I", payload, 0)[0], struct.unpack_from("<f", payload, 32)[0]
    return int(t_ms), float(thrust)


def identification_data(log_path: str | Path, manoeuvre: Manoeuvre | None = None) -> IdentifyData:
    """The tracking window of an identification flight's log as ``IdentifyData``; IdentifyError naming the log
    when it has no complete tracking phase."""
    from offboard.recording.reader import read_log

    man = manoeuvre or Manoeuvre()
    topics = ["/flight/phase", "/setpoint", "/vehicle/local_position", "/vehicle/attitude", "/mavlink/in"]
    log = read_log(log_path, topics=topics, attachments=False)
    phases = log.messages("/flight/phase")
    t0 = t1 = None
    for i, m in enumerate(phases):
        if m.get("phase") == Phase.TRACK.value:
            t0 = float(m["t_s"])
            t1 = float(phases[i + 1]["t_s"]) if i + 1 < len(phases) else None
            break
    if t0 is None:
        raise IdentifyError(f"{log_path}: no tracking phase in the log (the flight never reached it)")
    if t1 is None or t1 - t0 < man.duration_s - 0.5:
        raise IdentifyError(
            f"{log_path}: the tracking phase is shorter than the manoeuvre ({man.duration_s:g} s): "
            "the flight did not complete it"
        )
    sp: dict[float, list[float]] = {}
    for m in log.messages("/setpoint"):
        # the first at a time is the step's own; re-sends after it repeat it
        sp.setdefault(float(m["t_s"]), m["acceleration_ned_mps2"])
    rows, offsets = [], []
    for m in log.messages("/vehicle/local_position"):
        tm = float(m["t_s"])
        offsets.append(tm - 1e-3 * float(m["time_boot_ms"]))
        if t0 <= tm < t1 and tm in sp:
            rows.append((tm, sp[tm], m["position_ned_m"], m["velocity_ned_mps"]))
    if len(rows) < 50:
        raise IdentifyError(f"{log_path}: only {len(rows)} control steps in the tracking phase")
    t = np.array([r[0] for r in rows], dtype=float)
    u = np.array([r[1] for r in rows], dtype=float)
    p = np.array([r[2] for r in rows], dtype=float)
    v = np.array([r[3] for r in rows], dtype=float)
    # thrust setpoints (ATTITUDE_TARGET, raw frames) on the vehicle clock, and the tilt measured then
    offset = float(np.median(offsets)) if offsets else 0.0
    th_t, th = [], []
    for m in log.messages("/mavlink/in"):
        if m.get("msgid") != MSG_ATTITUDE_TARGET:
            continue
        got = attitude_target_thrust(base64.b64decode(m["data_b64"]))
        if got is None:
            continue
        ts = 1e-3 * got[0] + offset
        if t0 <= ts < t1:
            th_t.append(ts)
            th.append(got[1])
    att = log.messages("/vehicle/attitude")
    cos_tilt = np.zeros(0)
    if th_t and att:
        at = np.array([float(a["t_s"]) for a in att])
        q = np.array([a["q_ned_frd"] for a in att], dtype=float)
        c = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)  # R_ned_frd[2, 2]: cosine of the tilt
        cos_tilt = np.interp(np.array(th_t), at, c)
    return IdentifyData(
        t_s=t,
        setpoint_ned_mps2=u,
        position_ned_m=p,
        velocity_ned_mps=v,
        manoeuvre=man,
        thrust_t_s=np.array(th_t, dtype=float) if len(cos_tilt) else np.zeros(0),
        thrust=np.array(th, dtype=float) if len(cos_tilt) else np.zeros(0),
        thrust_cos_tilt=cos_tilt,
    )


def make_profile(
    ident: Identification, *, name: str, command: str, connection: str, log: str, description: str = ""
) -> VehicleProfile:
    def v3(f: Callable[[Any], float]) -> tuple[float, float, float]:
        a, b, c = (f(x) for x in ident.axes)
        return (a, b, c)

    return VehicleProfile(
        name=name,
        tau_s=v3(lambda a: a.tau_s),
        dead_time_s=v3(lambda a: a.dead_time_s),
        gain=v3(lambda a: a.gain),
        drag_per_s=v3(lambda a: a.drag_per_s),
        first_order_tau_s=v3(lambda a: a.first_order_tau_s),
        fit_residual_mps=v3(lambda a: a.residual_mps),
        excitation_mps2=v3(lambda a: a.excitation_mps2),
        rate_hz=ident.rate_hz,
        position_noise_m=ident.position_noise_m,
        velocity_noise_mps=ident.velocity_noise_mps,
        hover_thrust=ident.hover_thrust,
        description=description,
        identified_utc=datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        command=command,
        connection=connection,
        log=log,
        method=METHOD,
        offboard_version=__version__,
    )


def render_text(ident: Identification) -> str:
    lines = [
        "axis  tau_s   dead_s  tau+d_s  1st-order_s  gain   drag_1/s  resid_m/s  response_m/s  excit_m/s2"
    ]
    for a in ident.axes:
        lines.append(
            f"{a.axis:<5} {a.tau_s:6.4f}  {a.dead_time_s:6.4f}  {a.equivalent_lag_s:6.4f}   "
            f"{a.first_order_tau_s:6.4f}       {a.gain:5.3f}  {a.drag_per_s:6.3f}    {a.residual_mps:8.5f}   "
            f"{a.response_mps:8.4f}"
            f"      {a.excitation_mps2:6.3f}"
        )
    th = (
        "not observed (no ATTITUDE_TARGET in the log)"
        if ident.hover_thrust is None
        else f"{ident.hover_thrust:.4f}"
    )
    lines.append(f"hover thrust: {th}")
    lines.append(
        "estimate noise (1 sigma) position m: " + " ".join(f"{x:.5f}" for x in ident.position_noise_m)
    )
    lines.append(
        "estimate noise (1 sigma) velocity m/s: " + " ".join(f"{x:.5f}" for x in ident.velocity_noise_mps)
    )
    lines.append(f"rate {ident.rate_hz:.1f} Hz, window {ident.window_s:.1f} s")
    return "\n".join(lines)


def fit_and_report(
    log_path: Path,
    *,
    out: Path | None,
    name: str | None,
    command: str,
    connection: str,
    json_out: bool,
    description: str = "",
) -> int:
    """Fit the log, refuse a fit that is not to be trusted (IdentifyError), print it, write the profile."""
    ident = identify(identification_data(log_path))
    ident.check()
    if out is not None:
        if ident.hover_thrust is None:
            raise IdentifyError(f"{log_path}: no ATTITUDE_TARGET in the log: the hover thrust is unknown")
        prof = make_profile(
            ident,
            name=name or out.stem,
            command=command,
            connection=connection,
            log=str(log_path),
            description=description,
        )
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(profile_toml(prof), encoding="utf-8")
    if json_out:
        d = ident.to_json_dict()
        d["log"] = str(log_path)
        if out is not None:
            d["profile"] = str(out)
        print(json.dumps(d))
    else:
        print(render_text(ident))
        print(f"log: {log_path}")
        if out is not None:
            print(f"wrote {out}")
    return 0


def identify_session(
    url: str,
    *,
    plan_path: Path | None,
    out: Path | None,
    name: str | None,
    log: str | None,
    speed: float,
    json_out: bool,
    command: str,
    description: str = "",
    realtime: bool = True,
    signing_key: bytes | None = None,
) -> int:
    """``offboard identify --connect URL``: fly, then fit the flight's log. The control step runs at the
    priority ``offboard fly`` gives it (``realtime``): a late step is a longer dead time in the fit."""
    from offboard.flight.session import check_speed, plan_link, print_result
    from offboard.recording import default_log_path

    plan = load_plan(plan_path or IDENTIFY_PLAN)
    identification_plan(plan, Manoeuvre())  # a plan that is not a hover plan fails before anything flies
    check_speed(speed)
    log_path = Path(log) if log else Path(default_log_path("identify"))
    link = plan_link(plan, url, realtime=realtime, signing_key=signing_key)
    try:
        result = fly_identification(plan, link, log_path=log_path, speed=speed, connection=url)
    except OffboardError:
        link.close()
        raise
    if not result.flown:  # completed_with_breach still fits: the excitation may leave the envelope
        return print_result(result, json_out, "identify")
    if result.log is None:
        print("offboard identify: error: the flight's log was not written", file=sys.stderr)
        return 1
    return fit_and_report(
        Path(result.log),
        out=out,
        name=name,
        command=command,
        connection=url,
        json_out=json_out,
        description=description,
    )
