"""One campaign run on a real PX4 SITL (SIH) instance (composition: a child process and sockets).

Each run boots a fresh PX4 on the worker's own instance number (factory parameters plus the run's
conditions as PX4_PARAM_* overrides), flies the plan over MAVLink with ``FlightRunner`` while the SIH
display link's ground truth (offboard/transport/truth.py) is collected beside, stops PX4, and returns the
run's row. docs/campaigns.md ("PX4 SIH").

What PX4 v1.16 SIH can take (its parameters): mass and inertia (SIH_MASS, SIH_IXX/IYY/IZZ), drag
(SIH_KDV), motor lag (SIH_T_TAU) and the hover thrust PX4 starts from (MPC_THR_HOVER; PX4's hover-thrust
estimator then adapts it). The run's ``[disturbance]`` is flown as SIH wind (SIH_WIND_N/E, set in flight
by the wind player, offboard/px4wind.py): the steady wind, the gusts' horizontal part and the paper's d_v
as the wind of the same drag force, the same profile sim_bridge's sihsim_quadx flies. SIH has no vertical
wind: the gusts' vertical part and d_v's z are not applied (``disturbance.gust_sigma_mps:vertical``,
``disturbance.paper_scale:vertical``). SIH has no sensor-noise parameters and the start position is SIH's
home: those conditions, the added loop delay and link faults are not applied on PX4 either; the row lists
them all in ``not_applied`` (non-zero values only).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from offboard.campaign.flight import ANCHOR_STEPS, StepMetrics, build_plan, result_row
from offboard.flight.machine import Phase
from offboard.wind import spec_of_conditions

_instance: int | None = None  # this worker's PX4 instance number (set by the pool's initializer)

# PX4 1.16 SIH's sihsim_quadx defaults (sim_bridge/params.py "sihsim_quadx" has the same values)
SIH_MASS_KG = 1.0
SIH_I_KGM2 = (0.025, 0.025, 0.03)
SIH_KDV = 1.0
SIH_T_TAU_S = 0.05
SIH_T_MAX_N = 5.0
G_MPS2 = 9.80665
NEUTRAL = {
    "initial.offset_m": 0.0,
    "initial.yaw_deg": 0.0,
    "link.loop_delay_s": 0.0,
}


def set_instance(instance: int) -> None:
    global _instance
    _instance = int(instance)


def px4_params(c: Mapping[str, float]) -> dict[str, float]:
    m = c["airframe.mass_scale"]
    hover = SIH_MASS_KG * m * G_MPS2 / (4.0 * SIH_T_MAX_N) * c["airframe.hover_thrust_scale"]
    return {
        "SIH_MASS": round(SIH_MASS_KG * m, 4),
        "SIH_IXX": round(SIH_I_KGM2[0] * m, 5),
        "SIH_IYY": round(SIH_I_KGM2[1] * m, 5),
        "SIH_IZZ": round(SIH_I_KGM2[2] * m, 5),
        "SIH_KDV": round(SIH_KDV * c["airframe.drag_scale"], 4),
        "SIH_T_TAU": round(SIH_T_TAU_S * c["airframe.motor_tau_scale"], 4),
        "MPC_THR_HOVER": round(min(max(hover, 0.1), 0.8), 4),
    }


VERTICAL = ("disturbance.paper_scale", "disturbance.gust_sigma_mps")  # flown horizontally only


def not_applied(c: Mapping[str, float]) -> list[str]:
    vertical = [f"{k}:vertical" for k in VERTICAL if c.get(k, 0.0) != 0.0]
    return vertical + [k for k, neutral in NEUTRAL.items() if c.get(k, neutral) != neutral]


class _TruthSink:
    """Collects the ground truth's samples (wall ns, position) and forwards them to the log, if any."""

    def __init__(self, rec: Any) -> None:
        self.rec = rec
        self.ns: list[int] = []
        self.p: list[list[float]] = []

    def write(self, topic: str, log_time_ns: int, msg: dict[str, Any]) -> None:
        p = msg.get("position_ned_m")
        if p is not None and all(isinstance(x, float) and math.isfinite(x) for x in p):
            self.ns.append(log_time_ns)
            self.p.append(list(p))
        if self.rec is not None:
            self.rec.write(topic, log_time_ns, msg)

    def event(self, log_time_ns: int, level: str, text: str, *, t_s: float | None = None) -> None:
        if self.rec is not None:
            self.rec.event(log_time_ns, level, text, t_s=t_s)


class _Steps(StepMetrics):
    """StepMetrics whose truth comes after the flight: each step keeps its wall time, reference and
    estimate; ``pair`` interpolates the truth samples at the steps' times."""

    def __init__(self) -> None:
        super().__init__(lambda: None)
        self.steps: list[tuple[int, bool, np.ndarray, np.ndarray]] = []

    def __call__(self, t_s: float, phase: Phase, ref: Any, out: Any) -> None:
        super().__call__(t_s, phase, ref, out)
        if out.valid:
            p_ref = np.asarray(ref.p_ned_m, dtype=float).copy()
            self.steps.append((time.time_ns(), phase is Phase.TRACK, p_ref, p_ref + out.e_p_m))

    def pair(self, sink: _TruthSink) -> None:
        if len(sink.ns) < 2 or not self.steps:
            return
        t = np.array(sink.ns, dtype=float)
        p = np.array(sink.p)
        ns = np.array([s[0] for s in self.steps], dtype=float)
        ok = (ns >= t[0]) & (ns <= t[-1])
        truth = np.column_stack([np.interp(ns, t, p[:, i]) for i in range(3)])
        first = [i for i in range(len(self.steps)) if ok[i]][:ANCHOR_STEPS]
        self.anchor = [self.steps[i][3] - truth[i] for i in first]
        self.err = [truth[i] - self.steps[i][2] for i in range(len(self.steps)) if ok[i] and self.steps[i][1]]


def fly_px4(task: Mapping[str, Any]) -> dict[str, Any]:
    """One run on PX4 SITL: ``task`` as for flight.fly_sim, plus px4 (build dir or archive), px4_speed."""
    from offboard.errors import OffboardError
    from offboard.flight.runner import FlightRunner
    from offboard.px4sitl import Px4Sitl, find_sitl, free_instance
    from offboard.px4wind import player_for
    from offboard.transport.mavlink import MavlinkLink
    from offboard.transport.truth import GroundTruth

    t0 = time.perf_counter()
    plan = build_plan(task["plan"], task["variant"], task.get("profile"))
    c = task["conditions"]
    speed = float(task.get("px4_speed", 1.0))
    root = find_sitl(task["px4"])
    inst = _instance if _instance is not None else free_instance()
    log = Path(task["log"]) if task.get("log") else None
    if log is not None:
        log.parent.mkdir(parents=True, exist_ok=True)
        if log.exists():
            log.unlink()
    steps = _Steps()
    params = px4_params(c)
    wind = spec_of_conditions(c)
    player = None
    with Px4Sitl(root, inst, params=params, speed_factor=speed) as sitl:
        truth = GroundTruth(sitl.truth_url)
        truth.bind()
        try:
            if wind.active:
                player = player_for(
                    wind,
                    sysid=sitl.sysid,
                    gcs_port=sitl.gcs_port,
                    mass_kg=params["SIH_MASS"],
                    kdv_n_per_mps=params["SIH_KDV"],
                    speed=speed,
                )
            link = MavlinkLink(
                sitl.offboard_url,
                command_timeout_s=plan.failsafe.command_timeout_s,
                command_retries=plan.failsafe.command_retries,
                control_priority=0,
                vehicle_sysid=sitl.sysid,
            )
            link.bind()
            runner = FlightRunner(
                plan,
                link,
                log_path=log,
                speed=speed,
                connection=f"{sitl.offboard_url} (PX4 SITL SIH instance {inst}, campaign)",
                on_step=steps,
            )
            runner.open_log()
            # the truth goes into the flight's log too, as in offboard/flight/session.py
            sink = _TruthSink(runner.recorder)
            truth.start(sink if player is None else player.tap(sink))
            if player is not None:  # the wind from the flight's start (on the ground) to its end
                player.start(runner.recorder)
            res = runner.run()
        except OffboardError as exc:
            raise OffboardError(f"PX4 instance {inst}: {exc}") from None
        finally:
            if player is not None:
                player.stop()
            truth.stop()
    steps.pair(sink)
    row = result_row(res, steps, time.perf_counter() - t0, float(res.duration_s))
    row["px4_instance"] = inst
    row["not_applied"] = ";".join(not_applied(c))
    row["px4_wind"] = wind.describe()
    row["px4_wind_sets"] = 0 if player is None else player.sets
    row["px4_wind_unechoed"] = 0 if player is None else player.sets - player.echoes
    return row
