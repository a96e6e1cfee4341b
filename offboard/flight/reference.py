"""The references a plan flies, built from offboard.trajectory (Contract 1, docs/architecture.md).

All positions are relative until the runner knows where the vehicle is: ``FlightReferences.at(start)``
offsets them to the vehicle's position when the plan starts (never absolute zeros).

- takeoff: after the ground hold (``[takeoff] ground_hold_s``, ``ground_hold_accel``), a rest-to-rest
  min-jerk climb of ``takeoff_height_m`` over ``takeoff_duration_s``, then a hold at the top for ``settle_s``;
- track: the plan's trajectory relative to the top of the climb, preceded by a min-jerk move to the
  trajectory's first point when it does not start there (e.g. a circle starts on its rim).

Each kind's trajectory comes from its registration in offboard.trajectory (PLAN_KINDS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import offboard.trajectory as tr
from offboard.config import FlightPlan

LEAD_IN_SPEED_MPS = 1.0
LEAD_IN_MIN_S = 2.0

# The take-off's ground hold (docs/takeoff.md): pressed onto the ground below hover thrust (NED, gravity
# excluded: +1.5 m/s^2 down is 85 % of the hover thrust), with one upward setpoint every
# TAKEOFF_REQUEST_EVERY steps, which starts PX4's take-off ramp (mc_pos_control wants a setpoint pointing
# up) and is far too short to lift the vehicle.
GROUND_PRESS_MPS2 = 1.5
TAKEOFF_REQUEST_MPS2 = -0.5
TAKEOFF_REQUEST_EVERY = 5


def ground_hold_accel(step: int) -> np.ndarray:
    """The acceleration setpoint of the ground hold's ``step``-th control step (0 first)."""
    up = step % TAKEOFF_REQUEST_EVERY == 0
    return np.array([0.0, 0.0, TAKEOFF_REQUEST_MPS2 if up else GROUND_PRESS_MPS2])


def plan_trajectory(plan: FlightPlan) -> tr.Trajectory:
    """The plan's trajectory, relative to the top of the climb, without lead-in."""
    t = plan.trajectory
    return tr.PLAN_KINDS[t.kind].build(t.values, plan.plan.duration_s)


def track_trajectory(plan: FlightPlan) -> tr.Trajectory:
    """The plan's trajectory with a min-jerk lead-in from the hover point when it starts elsewhere."""
    traj = plan_trajectory(plan)
    p0 = traj.sample(0.0).p_ned_m
    dist = float(np.linalg.norm(p0))
    if dist < 1e-6:
        return traj
    lead_s = max(LEAD_IN_MIN_S, tr.MIN_JERK_PEAK_SPEED_FACTOR * dist / LEAD_IN_SPEED_MPS)
    return tr.Sequence([tr.min_jerk(np.zeros(3), p0, lead_s), traj])


def track_duration_s(plan: FlightPlan) -> float:
    traj = track_trajectory(plan)
    if plan.plan.duration_s is not None:
        return plan.plan.duration_s
    d = float(traj.duration_s)
    return d if math.isfinite(d) else 10.0


@dataclass(frozen=True)
class FlightReferences:
    takeoff: tr.Trajectory  # from the start position up to the hover point (absolute NED)
    track: tr.Trajectory  # the plan, absolute NED
    start_ned_m: np.ndarray
    hover_ned_m: np.ndarray


def references_at(plan: FlightPlan, start_ned_m: np.ndarray) -> FlightReferences:
    start = np.asarray(start_ned_m, dtype=float).copy()
    hover = start + np.array([0.0, 0.0, -plan.plan.takeoff_height_m])
    takeoff = tr.min_jerk(start, hover, plan.plan.takeoff_duration_s)
    track = tr.Offset(track_trajectory(plan), hover)
    return FlightReferences(takeoff=takeoff, track=track, start_ned_m=start, hover_ned_m=hover)


def peak_speeds_and_accel(
    traj: tr.Trajectory, duration_s: float, dt_s: float = 0.02
) -> tuple[float, float, float, float]:
    """(max horizontal speed, max climb speed, max descent speed, max acceleration) over the duration."""
    n = max(2, int(duration_s / dt_s) + 1)
    vxy = vup = vdn = acc = 0.0
    for i in range(n):
        s = traj.sample(i * dt_s)
        vxy = max(vxy, float(np.hypot(s.v_ned_mps[0], s.v_ned_mps[1])))
        vup = max(vup, float(-s.v_ned_mps[2]))
        vdn = max(vdn, float(s.v_ned_mps[2]))
        acc = max(acc, float(np.linalg.norm(s.a_ned_mps2)))
    return vxy, vup, vdn, acc
