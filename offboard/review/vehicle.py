"""What a PX4 user looks for about the vehicle in a log: its parameters (``/vehicle/parameters``, read at
connect) and its health from the raw frames on ``/mavlink/in``: vibration (VIBRATION), the estimator's
flags and test ratios (ESTIMATOR_STATUS), system state and sensor health (HEARTBEAT system_status,
SYS_STATUS), battery (BATTERY_STATUS, SYS_STATUS voltage). Each part is None when the log has none of it.
``review`` shows them (docs/vehicle.md, "Reviewing the vehicle"), ``compare`` diffs the parameters.
"""

from __future__ import annotations

import math
from typing import Any

from offboard.recording.reader import FlightLog
from offboard.review.mavlink_frames import ENUMS, decoded_frames

PARAMETERS_TOPIC = "/vehicle/parameters"
# Shown in the text review (all of them are in --json): the ones a PX4 offboard user checks first.
KEY_PARAMETERS = (
    "COM_OF_LOSS_T",
    "COM_OBL_RC_ACT",
    "COM_OBL_ACT",
    "COM_RC_IN_MODE",
    "COM_DISARM_LAND",
    "NAV_DLL_ACT",
    "NAV_RCL_ACT",
    "MAV_SIGN_CFG",
    "EKF2_HGT_REF",
    "SIH_VEHICLE_TYPE",
)
KEY_PREFIXES = ("MPC_",)

MSG_HEARTBEAT, MSG_SYS_STATUS, MSG_BATTERY_STATUS, MSG_ESTIMATOR_STATUS, MSG_VIBRATION = 0, 1, 147, 230, 241
HEALTH_MSGIDS = frozenset(
    (MSG_HEARTBEAT, MSG_SYS_STATUS, MSG_BATTERY_STATUS, MSG_ESTIMATOR_STATUS, MSG_VIBRATION)
)
# PX4's guidance on VIBRATION (its flight-review "vibration" check): above 30 m/s^2 is marginal, 60 bad
VIBRATION_MARGINAL_MPS2 = 30.0
ESTIMATOR_BAD_FLAGS = 1024 | 2048  # ESTIMATOR_GPS_GLITCH, ESTIMATOR_ACCEL_ERROR
_RATIOS = ("vel_ratio", "pos_horiz_ratio", "pos_vert_ratio", "mag_ratio", "hagl_ratio", "tas_ratio")


def is_key_parameter(name: str) -> bool:
    return name in KEY_PARAMETERS or name.startswith(KEY_PREFIXES)


def parameters(log: FlightLog) -> dict[str, Any] | None:
    """The parameter read of the flight (the first ``/vehicle/parameters`` message), or None."""
    msgs = log.messages(PARAMETERS_TOPIC)
    if not msgs:
        return None
    m = msgs[0]
    raw = m.get("values")
    values = {
        str(k): v
        for k, v in (raw.items() if isinstance(raw, dict) else ())
        if isinstance(v, int | float) and not isinstance(v, bool)
    }
    return {
        "count": m.get("count"),
        "received": len(values),
        "complete": bool(m.get("complete")),
        "missing_indices": m.get("missing_indices") or [],
        "duration_s": m.get("duration_s"),
        "values": dict(sorted(values.items())),
    }


def parameter_diff(a: dict[str, Any] | None, b: dict[str, Any] | None) -> dict[str, dict[str, Any]] | None:
    """Parameters whose values differ between two flights (or exist in one only); None when a log has no
    parameters to compare."""
    if a is None or b is None:
        return None
    va, vb = a["values"], b["values"]
    return {k: {"a": va.get(k), "b": vb.get(k)} for k in sorted(set(va) | set(vb)) if va.get(k) != vb.get(k)}


def _flag_names(enum: str, bits: int) -> list[str]:
    entries = ENUMS.get(enum, {})
    out = []
    for value, entry in sorted(entries.items()):
        if value and bits & value and value & (value - 1) == 0:
            out.append(str(entry.name).removeprefix("ESTIMATOR_").removeprefix("MAV_SYS_STATUS_"))
    return out


def _state_name(value: int) -> str:
    entry = ENUMS.get("MAV_STATE", {}).get(value)
    return str(entry.name).removeprefix("MAV_STATE_") if entry is not None else str(value)


def _minmax(values: list[float]) -> dict[str, float | None]:
    v = [x for x in values if math.isfinite(x)]
    if not v:
        return {"min": None, "max": None, "first": None, "last": None}
    return {"min": min(v), "max": max(v), "first": v[0], "last": v[-1]}


class _Health:
    """What ``health`` gathers from the autopilot's frames, one method per message (the table below)."""

    def __init__(self) -> None:
        self.vib: list[tuple[float, float, float]] = []
        self.clipping = [0, 0, 0]
        self.est_flags: list[int] = []
        self.est_t: list[Any] = []
        self.ratios: dict[str, float] = {}
        self.states: list[dict[str, Any]] = []
        self.unhealthy = 0
        self.load: list[float] = []
        self.sys_v: list[float] = []
        self.sys_rem: list[float] = []
        self.bat_v: list[float] = []
        self.bat_a: list[float] = []
        self.bat_rem: list[float] = []
        self.bat_faults = 0

    def vibration(self, m: Any, t_s: Any) -> None:
        self.vib.append((m.vibration_x, m.vibration_y, m.vibration_z))
        clips = (m.clipping_0, m.clipping_1, m.clipping_2)
        self.clipping = [max(c, int(x)) for c, x in zip(self.clipping, clips, strict=True)]

    def estimator(self, m: Any, t_s: Any) -> None:
        self.est_flags.append(int(m.flags))
        self.est_t.append(t_s)
        for r in _RATIOS:
            v = float(getattr(m, r))
            if math.isfinite(v):
                self.ratios[r] = max(self.ratios.get(r, 0.0), v)

    def heartbeat(self, m: Any, t_s: Any) -> None:
        if m.autopilot == 8:  # not an autopilot's heartbeat
            return
        state = _state_name(m.system_status)
        if not self.states or self.states[-1]["state"] != state:
            self.states.append({"t_s": t_s, "state": state})

    def sys_status(self, m: Any, t_s: Any) -> None:
        self.unhealthy |= int(m.onboard_control_sensors_enabled) & ~int(m.onboard_control_sensors_health)
        self.load.append(m.load / 10.0)
        self.sys_v.append(m.voltage_battery / 1000.0 if m.voltage_battery != 65535 else math.nan)
        self.sys_rem.append(float(m.battery_remaining) if m.battery_remaining >= 0 else math.nan)

    def battery(self, m: Any, t_s: Any) -> None:
        cells = [c for c in m.voltages if c != 65535]
        self.bat_v.append(sum(cells) / 1000.0 if cells else math.nan)
        self.bat_a.append(m.current_battery / 100.0 if m.current_battery >= 0 else math.nan)
        self.bat_rem.append(float(m.battery_remaining) if m.battery_remaining >= 0 else math.nan)
        self.bat_faults |= int(getattr(m, "fault_bitmask", 0) or 0)

    def empty(self) -> bool:
        return not (self.vib or self.est_flags or self.states or self.load or self.bat_v)

    def vibration_json(self) -> dict[str, Any]:
        axes = list(zip(*self.vib, strict=True))
        return {
            "samples": len(self.vib),
            "max_mps2": [max(a) for a in axes],
            "mean_mps2": [sum(a) / len(a) for a in axes],
            "clipping": self.clipping,
            "marginal": max(max(a) for a in axes) > VIBRATION_MARGINAL_MPS2,
        }

    def estimator_json(self) -> dict[str, Any]:
        always, ever = self.est_flags[0], 0
        for f in self.est_flags:
            always &= f
            ever |= f
        bad_at = [t for f, t in zip(self.est_flags, self.est_t, strict=True) if f & ESTIMATOR_BAD_FLAGS]
        return {
            "samples": len(self.est_flags),
            "flags_always": _flag_names("ESTIMATOR_STATUS_FLAGS", always),
            "flags_sometimes": _flag_names("ESTIMATOR_STATUS_FLAGS", ever & ~always),
            "bad_samples": len(bad_at),
            "first_bad_t_s": bad_at[0] if bad_at else None,
            "max_test_ratio": self.ratios,
        }

    def system_json(self) -> dict[str, Any]:
        return {
            "states": self.states,
            "failsafe": any(
                s["state"] in ("CRITICAL", "EMERGENCY", "FLIGHT_TERMINATION") for s in self.states
            ),
            "unhealthy_sensors": _flag_names("MAV_SYS_STATUS_SENSOR", self.unhealthy),
            "max_load_percent": max(self.load) if self.load else None,
        }

    def battery_json(self) -> dict[str, Any]:
        return {
            "voltage_v": _minmax(self.bat_v if self.bat_v else self.sys_v),
            "current_a": _minmax(self.bat_a),
            "remaining_percent": _minmax(self.bat_rem if self.bat_rem else self.sys_rem),
            "fault_bitmask": self.bat_faults,
            "source": "BATTERY_STATUS" if self.bat_v else "SYS_STATUS",
        }


_HEALTH_HANDLERS = {
    MSG_VIBRATION: _Health.vibration,
    MSG_ESTIMATOR_STATUS: _Health.estimator,
    MSG_HEARTBEAT: _Health.heartbeat,
    MSG_SYS_STATUS: _Health.sys_status,
    MSG_BATTERY_STATUS: _Health.battery,
}


def health(log: FlightLog) -> dict[str, Any] | None:
    """Vehicle health from the raw frames of the autopilot (compid 1); None without any of them."""
    h = _Health()
    for d in decoded_frames(log, HEALTH_MSGIDS):
        m = d.msg
        handler = _HEALTH_HANDLERS.get(m.get_msgId())
        if handler is not None and m.get_srcComponent() == 1:
            handler(h, m, d.t_s)
    if h.empty():
        return None
    out: dict[str, Any] = {}
    if h.vib:
        out["vibration"] = h.vibration_json()
    if h.est_flags:
        out["estimator"] = h.estimator_json()
    if h.states or h.load:
        out["system"] = h.system_json()
    if h.sys_v or h.bat_v:
        out["battery"] = h.battery_json()
    return out


# --- text (the review's Section tuples: title, headers, rows, note) -------------------------------------


def sections(r: dict[str, Any]) -> list[tuple[str, list[str], list[list[Any]], str]]:
    out: list[tuple[str, list[str], list[list[Any]], str]] = []
    p = r.get("parameters")
    if p:
        key = {k: v for k, v in p["values"].items() if is_key_parameter(k)}
        state = "complete" if p["complete"] else f"{len(p['missing_indices'])} missing"
        out.append(
            (
                f"Vehicle parameters: {p['received']} of {p['count']} read ({state}); the ones that matter "
                "to offboard flight (all with --json)",
                ["parameter", "value"],
                [[k, v] for k, v in key.items()],
                "",
            )
        )
    h = r.get("vehicle_health")
    if h:
        rows: list[list[Any]] = []
        if "vibration" in h:
            v = h["vibration"]
            rows.append(["vibration max x/y/z [m/s^2]", " / ".join(f"{x:.3g}" for x in v["max_mps2"])])
            rows.append(["accelerometer clipping (count)", " / ".join(str(c) for c in v["clipping"])])
        if "estimator" in h:
            e = h["estimator"]
            rows.append(["estimator flags always set", ", ".join(e["flags_always"]) or "-"])
            rows.append(["estimator flags that changed", ", ".join(e["flags_sometimes"]) or "-"])
            rows.append(["estimator GPS glitch / accel error samples", e["bad_samples"]])
            worst = max(e["max_test_ratio"].items(), key=lambda kv: kv[1], default=None)
            if worst is not None:
                rows.append(["largest innovation test ratio", f"{worst[1]:.3g} ({worst[0]})"])
        if "system" in h:
            s = h["system"]
            rows.append(["system status", " -> ".join(x["state"] for x in s["states"]) or "-"])
            rows.append(["failsafe state seen", s["failsafe"]])
            rows.append(["unhealthy sensors", ", ".join(s["unhealthy_sensors"]) or "-"])
        if "battery" in h:
            b = h["battery"]
            rows.append([f"battery voltage first/min [V] ({b['source']})", _pair(b["voltage_v"])])
            rows.append(["battery remaining first/min [%]", _pair(b["remaining_percent"])])
            if b["fault_bitmask"]:
                rows.append(["battery fault bitmask", b["fault_bitmask"]])
        rows = [[what, "yes" if v is True else "no" if v is False else str(v)] for what, v in rows]
        note = ""
        if h.get("vibration", {}).get("marginal"):
            note = f"vibration above {VIBRATION_MARGINAL_MPS2:g} m/s^2: check the mounting (PX4's guidance)"
        out.append(("Vehicle health (decoded from /mavlink/in)", ["what", "value"], rows, note))
    return out


def _pair(s: dict[str, Any]) -> str:
    if s["first"] is None:
        return "-"
    return f"{s['first']:.3g} / {s['min']:.3g}"
