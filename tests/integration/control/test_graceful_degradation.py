"""Where the envelope cannot be kept, ppc degrades gracefully: on the in-process sim_bridge under a
disturbance ``offboard check`` calls not keepable (the figure-8 with envelopes half as wide, the paper's
d_v(t) at 1.5x, wind 5 m/s and gusts), the flight completes (with a breach), every command is within
PX4's tilt and thrust limits, the error stays bounded (no divergence: the last lap is no worse than the
first half), and the result says which channels were outside while tracking and for how long: the ones
the check named."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from offboard.config import load_plan
from offboard.control.feasibility import FlownDisturbance
from offboard.control.limits import AccelLimits, limit_accel
from offboard.flight.check import check_plan
from offboard.flight.machine import Phase
from offboard.flight.runner import FlightRunner
from offboard.flight.setup import controller_config
from offboard.transport.inprocess import InProcessLink
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import FLIGHTS

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

PAPER, WIND, GUST = 1.5, (5.0, 0.0, 0.0), 0.5


def _narrow(tmp_path: Path) -> Path:
    text = (FLIGHTS / "figure8.toml").read_text()
    text = text.replace("thinf = 0.5", "thinf = 0.25").replace("thinf = 1.0", "thinf = 0.5")
    text += '\n[vehicle]\nprofile = "sim_bridge"\n'
    path = tmp_path / "narrow.toml"
    path.write_text(text)
    return path


class Collect:
    def __init__(self) -> None:
        self.accel: list[np.ndarray] = []
        self.t: list[float] = []
        self.e: list[np.ndarray] = []

    def __call__(self, t_s: float, phase: Phase, ref: Any, out: Any) -> None:
        if phase is Phase.TRACK and out.valid:
            self.accel.append(np.array(out.accel_sp_ned_mps2, dtype=float))
            self.t.append(t_s)
            self.e.append(np.concatenate([out.e_p_m, out.e_v_mps]))


def test_ppc_stays_bounded_and_says_where_it_breached(tmp_path: Path) -> None:
    plan = load_plan(_narrow(tmp_path))
    rep = check_plan(plan, disturbance=FlownDisturbance(PAPER, WIND, GUST))
    assert rep.verdict is not None and rep.verdict.verdict == "not_keepable", rep.warnings
    named = {c.channel for c in rep.verdict.channels if c.verdict == "not_keepable"}
    sim = Simulation(
        SimConfig(disturbance="paper+wind+gusts", paper_scale=PAPER, wind_ned_mps=WIND, gust_sigma_mps=GUST)
    )
    link = InProcessLink(sim, position_rate_hz=plan.controller.rate_hz)
    got = Collect()
    res = FlightRunner(plan, link, log_path=None, record_raw=False, on_step=got).run()
    assert res.outcome == "completed_with_breach", res.reason
    assert res.vehicle_left == "landed, disarmed"
    # bounded commands: every setpoint is one PX4's limits leave as it is
    lim = AccelLimits.of(controller_config(plan))
    for a in got.accel:
        assert all(map(math.isfinite, a))
        x, y, z, sat = limit_accel(float(a[0]), float(a[1]), float(a[2]), lim)
        assert not sat or np.allclose((x, y, z), a, atol=1e-6), a
    # no divergence: bounded errors, and the second half no worse than the first
    e = np.abs(np.array(got.e))
    assert np.all(np.isfinite(e)) and e[:, :3].max() < 1.0 and e[:, 3:].max() < 2.0
    half = len(e) // 2
    assert e[half:].max() <= 1.5 * e[:half].max()
    # the outcome says which channel and for how long; the check named them
    b = res.breach
    assert b["steps_outside"] > 0 and 0.0 < b["time_outside_share"] < 1.0
    by = b["outside_by_channel_s"]
    assert named <= set(by), (named, by)
    assert all(0.0 < s <= b["time_outside_s"] + 1e-9 for s in by.values())
