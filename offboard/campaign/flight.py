"""One campaign run on the in-process sim_bridge (composition: it builds a Simulation and flies it).

``fly_sim(task)`` flies one (plan, variant, run) with the run's sampled conditions through the public
flight path: ``InProcessLink`` on a ``sim_bridge`` Simulation, ``FlightRunner`` (the same machine,
controller and recorder as a real flight), and returns the run's row (docs/campaigns.md "Per-run rows").

The conditions map onto the simulation as follows: the airframe's mass and inertia, drag and motor time
constants scaled; PX4's hover thrust (MPC_THR_HOVER) = the true hover thrust x ``hover_thrust_scale``
(sim_bridge models PX4's hover-thrust estimator as converged, so 1 means no error); the paper's d_v, a
constant wind and gusts; estimate noise (white, added to the airframe's own estimate error: for
``sihsim_quadx`` EKF2's wander, velocity and attitude errors, as ``sim-bridge --airframe sihsim_quadx``);
the start position and heading; the added loop delay by
:class:`DelayedSim` (every setpoint reaches the autopilot ``loop_delay_s`` of simulated time after it was
sent); the link faults by the in-process link's fault model (``link_fault_spec``).

Ground truth: at every control step the plant's true position minus the reference, with the estimate's
offset at the start (where the references were anchored) removed, as ``offboard review`` does with PX4
SIH's truth (offboard/review/summary.py ``truth_review``).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from offboard.config import FlightPlan, plan_from_dict
from offboard.errors import ConfigError
from offboard.flight.machine import Phase
from offboard.flight.runner import FlightRunner
from offboard.transport.inprocess import InProcessLink

ANCHOR_STEPS = 10  # control steps on the ground at the start: the estimate's offset from the truth

_plans: dict[tuple[str, str, str | None], FlightPlan] = {}


def build_plan(plan_path: str, variant: str, profile: str | None) -> FlightPlan:
    """The plan file with ``[controller] variant`` and ``[vehicle] profile`` replaced (cached)."""
    key = (plan_path, variant, profile)
    plan = _plans.get(key)
    if plan is None:
        p = Path(plan_path)
        try:
            data = tomllib.loads(p.read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{p}: cannot read the plan: {exc}") from None
        data.setdefault("controller", {})["variant"] = variant
        if profile is not None:
            data.setdefault("vehicle", {})["profile"] = profile
        plan = _plans[key] = plan_from_dict(data, p)
    return plan


class DelayedSim:
    """A Simulation whose setpoints reach the autopilot ``delay_s`` of simulated time late (Contract 3's
    methods forwarded; ``step`` delivers each queued setpoint at its due time)."""

    def __init__(self, sim: Any, delay_s: float) -> None:
        self._sim = sim
        self._delay_s = float(delay_s)
        self._queue: deque[tuple[float, tuple[Any, ...]]] = deque()
        self._t_s = float(sim.time_s)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sim, name)

    def set_position_target_local_ned(self, *args: Any) -> None:
        self._queue.append((self._t_s + self._delay_s, args))

    def step(self, dt_s: float) -> int:
        if not math.isfinite(dt_s) or dt_s <= 0.0:
            return 0
        end = self._t_s + dt_s
        n = 0
        q = self._queue
        while q and q[0][0] <= end:
            due, args = q.popleft()
            if due > self._t_s:
                n += self._sim.step(due - self._t_s)
                self._t_s = due
            self._sim.set_position_target_local_ned(*args)
        if end > self._t_s:
            n += self._sim.step(end - self._t_s)
        self._t_s = end
        return n


def link_fault_spec(tokens: Sequence[str], where: str = "") -> Any:
    """The run's link faults (docs/campaigns.md "Link faults"): its sim_bridge ``--fault`` tokens (sampled
    by sampling.py ``fault_tokens``) as a ``sim_bridge.faults.FaultSpec`` for ``InProcessLink``, or None
    without faults. A bad token is a ConfigError naming it (after ``where``, e.g. the spec's path)."""
    if not tokens:
        return None
    from sim_bridge.faults import FaultSpecError, parse_faults

    try:
        return parse_faults(list(tokens))
    except FaultSpecError as exc:
        raise ConfigError(f"{where}[link.faults]: {exc}") from None


def _scaled(v: tuple[float, float, float], k: float) -> tuple[float, float, float]:
    return (v[0] * k, v[1] * k, v[2] * k)


def sim_config(conditions: Mapping[str, float], airframe: str) -> Any:
    """The SimConfig of one run's conditions (module docstring)."""
    from offboard.campaign.sampling import disturbance_names, start_ned_m, wind_ned_mps
    from sim_bridge.estimator import estimate_error_for
    from sim_bridge.params import HomeConfig, airframe_by_name
    from sim_bridge.simulation import SimConfig

    c = conditions
    base = airframe_by_name(airframe)
    m, d, t = c["airframe.mass_scale"], c["airframe.drag_scale"], c["airframe.motor_tau_scale"]
    af = dataclasses.replace(
        base,
        name=f"{base.name}_campaign",
        mass_kg=base.mass_kg * m,
        ixx_kgm2=base.ixx_kgm2 * m,
        iyy_kgm2=base.iyy_kgm2 * m,
        izz_kgm2=base.izz_kgm2 * m,
        drag_linear_n_per_mps=_scaled(base.drag_linear_n_per_mps, d),
        drag_quadratic_n_per_mps2=_scaled(base.drag_quadratic_n_per_mps2, d),
        motor_tau_up_s=base.motor_tau_up_s * t,
        motor_tau_down_s=base.motor_tau_down_s * t,
    )
    hover = min(max(af.hover_thrust * c["airframe.hover_thrust_scale"], 0.05), 0.95)
    if af.hover_thrust >= 0.95:
        raise ConfigError(
            f"[airframe] mass_scale {m:.3g}: the {base.name} airframe cannot hover with that mass "
            f"(hover thrust {af.hover_thrust:.2f})"
        )
    return SimConfig(
        airframe=af,
        disturbance=disturbance_names(c),
        wind_ned_mps=wind_ned_mps(c),
        gust_sigma_mps=c["disturbance.gust_sigma_mps"],
        paper_scale=c["disturbance.paper_scale"],
        position_noise_m=c["sensor.position_noise_m"],
        velocity_noise_mps=c["sensor.velocity_noise_mps"],
        # the airframe's estimate error, as `sim-bridge --airframe NAME` flies it (sihsim_quadx: EKF2's)
        estimate_error=estimate_error_for(base.name),
        seed=int(c["sim_seed"]),
        params={"MPC_THR_HOVER": round(hover, 4)},
        home=HomeConfig(start_ned_m=start_ned_m(c), start_yaw_rad=math.radians(c["initial.yaw_deg"])),
    )


class StepMetrics:
    """Collects, per control step: the truth error (``truth`` gives the true position then), J_common's
    and the effort's integrands while tracking, and the estimate's offset at the start."""

    def __init__(
        self, truth: Callable[[], tuple[float, float, float] | None], anchor_steps: int = ANCHOR_STEPS
    ) -> None:
        self.truth = truth
        self.anchor_steps = anchor_steps  # the first control steps that give the estimate's start offset
        self.anchor: list[np.ndarray] = []
        self.err: list[np.ndarray] = []  # truth - reference while tracking (raw, before the anchor)
        self.t: list[float] = []
        self.j: list[float] = []
        self.effort: list[float] = []

    def __call__(self, t_s: float, phase: Phase, ref: Any, out: Any) -> None:
        p_true = self.truth()
        p_ref = np.asarray(ref.p_ned_m, dtype=float)
        if p_true is not None and len(self.anchor) < self.anchor_steps:
            p_est = p_ref + np.asarray(out.e_p_m, dtype=float)
            self.anchor.append(p_est - np.asarray(p_true))
        if phase is not Phase.TRACK or not out.valid:
            return
        e_p, e_v, u = out.e_p_m, out.e_v_mps, out.u_star_mps2
        a = out.accel_sp_ned_mps2
        self.t.append(t_s)
        self.j.append(float(np.dot(e_p, e_p) + np.dot(e_v, e_v) + np.dot(u, u)))  # Q = R = I
        self.effort.append(float(np.dot(a, a)))
        if p_true is not None:
            self.err.append(np.asarray(p_true) - p_ref)

    def result(self) -> dict[str, float | None]:
        t = np.array(self.t)
        j = float(np.trapezoid(self.j, t)) if len(t) > 1 else math.nan
        eff = float(np.trapezoid(self.effort, t)) if len(t) > 1 else math.nan
        rms: float | None = None
        rms_axes: list[float | None] = [None, None, None]
        if self.err:
            e = np.array(self.err)
            if self.anchor:
                e = e + np.mean(self.anchor, axis=0)
            rms = float(np.sqrt(np.mean(np.sum(e**2, axis=1))))
            rms_axes = [float(x) for x in np.sqrt(np.mean(e**2, axis=0))]
        return {
            "rms_truth_m": rms,
            "rms_truth_x_m": rms_axes[0],
            "rms_truth_y_m": rms_axes[1],
            "rms_truth_z_m": rms_axes[2],
            "J_common": j,
            "effort": eff,
        }


def result_row(res: Any, metrics: StepMetrics, wall_s: float, sim_s: float) -> dict[str, Any]:
    """The measured part of a run's row from the FlightResult and the collected step metrics."""
    est = res.rms_position_m
    row: dict[str, Any] = {
        "outcome": res.outcome,
        "reason": res.reason,
        "aborted": res.outcome == "aborted",  # completed_with_breach flew the plan: its violations count
        "violations": int(res.envelope_violations),
        "violated": int(res.envelope_violations) > 0,
        **res.breach,  # the breach vocabulary (flight/breach.py): steps_outside, time_outside_s, ...
        "rms_est_m": float(math.sqrt(sum(x * x for x in est))) if res.samples else None,
        **metrics.result(),
        "samples": int(res.samples),
        "missed_steps": int(res.extra.get("missed_steps", 0)),
        "flight_s": float(res.duration_s),
        "sim_s": sim_s,
        "wall_s": wall_s,
        "log": res.log,
    }
    if row["rms_truth_m"] is not None:
        row["rms_position_m"] = row["rms_truth_m"]
        row["position_source"] = "truth"
    else:  # no ground truth: the estimate's error against the reference
        row["rms_position_m"] = row["rms_est_m"]
        row["position_source"] = "estimate"
    return row


def fly_sim(task: Mapping[str, Any]) -> dict[str, Any]:
    """One in-process run. ``task``: plan, variant, profile, run, conditions, airframe, log (path or None),
    faults. Returns the row (task keys + conditions + measurements)."""
    import time

    from sim_bridge.simulation import Simulation

    t0 = time.perf_counter()
    plan = build_plan(task["plan"], task["variant"], task.get("profile"))
    c = task["conditions"]
    sim = Simulation(sim_config(c, task.get("airframe", "quad_x_2kg")))
    plant = sim.plant
    delay = float(c["link.loop_delay_s"])
    vehicle: Any = DelayedSim(sim, delay) if delay > 0.0 else sim
    faults = link_fault_spec(task.get("faults") or ())
    link = InProcessLink(
        vehicle, position_rate_hz=plan.controller.rate_hz, faults=faults, fault_seed=int(c["sim_seed"])
    )
    metrics = StepMetrics(lambda: (plant.px, plant.py, plant.pz), anchor_steps=1)
    lp = sim.local_position()  # on the ground before the flight: where the references are anchored
    metrics.anchor.append(np.array([lp.x - plant.px, lp.y - plant.py, lp.z - plant.pz]))
    log = Path(task["log"]) if task.get("log") else None
    if log is not None:
        log.parent.mkdir(parents=True, exist_ok=True)
        if log.exists():
            log.unlink()  # a re-flown run (resume, --logs worst) replaces its old log
    runner = FlightRunner(plan, link, log_path=log, record_raw=False, on_step=metrics)
    res = runner.run()
    row = result_row(res, metrics, time.perf_counter() - t0, float(sim.time_s))
    if faults is not None:
        row["faults"] = faults.describe()
    return row
