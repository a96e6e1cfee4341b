"""One flight in wind on real PX4 v1.16 SITL (SIH): the wind player (offboard/px4wind.py) sets SIH_WIND_N/E
during the flight through ``run_flight``, as ``offboard demo --px4 --disturbance`` does. PX4 instance 0.

A 3 m/s wind FROM the east (SIH_WIND_E = 3) pushes the vehicle west; holding its position, it rolls right
by about atan(3 / 9.81) = 17 deg (SIH's drag: 1 N per m/s on 1 kg). The log's /wind shows the commanded
and echoed value and the wind felt, estimated from the ground truth's motion alone; after the flight PX4
is back in calm air."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from offboard.config import load_plan
from offboard.flight.session import run_flight
from offboard.flight.setup import controller_config
from offboard.px4wind import player_for
from offboard.recording.reader import read_log
from offboard.transport.mavlink import MavlinkLink
from offboard.transport.truth import GroundTruth
from offboard.wind import SIH_KDV, SIH_MASS_KG, parse_wind_spec
from tests.helpers.paths import ROOT

pytestmark = [pytest.mark.slow, pytest.mark.timeout(150)]


def _roll_deg(q: list[float]) -> float:
    w, x, y, z = q
    return math.degrees(math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)))


def test_px4_flies_in_wind_from_the_player_and_ends_in_calm_air(
    px4_sitl: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    px4 = px4_sitl(0)
    base = load_plan(ROOT / "flights" / "hover.toml")
    plan = dataclasses.replace(
        base, plan=dataclasses.replace(base.plan, takeoff_duration_s=3.0, settle_s=0.5, duration_s=8.0)
    )
    spec = parse_wind_spec("wind=0,3")
    wind = player_for(
        spec, sysid=px4.sysid, gcs_port=px4.gcs_port, mass_kg=SIH_MASS_KG, kdv_n_per_mps=SIH_KDV, speed=1.0
    )
    truth = GroundTruth(px4.truth_url)
    truth.bind()
    link = MavlinkLink(px4.offboard_url, vehicle_sysid=px4.sysid)
    link.bind()
    log = tmp_path / "wind.mcap"
    code = run_flight(
        plan,
        link,
        controller_cfg=controller_config(plan),
        log_path=log,
        speed=1.0,
        connection=px4.offboard_url,
        json_out=True,
        command="test",
        truth=truth,
        wind=wind,
    )
    capsys.readouterr()
    assert code in (0, 3), "the flight did not complete"
    assert wind.error is None
    assert px4.param("SIH_WIND_E") == "0.0000" and px4.param("SIH_WIND_N") == "0.0000"  # calm again
    fl = read_log(log, topics=["/wind", "/flight/phase", "/vehicle/ground_truth", "/events"])
    assert fl.metadata["summary"]["reason"] == "landed and disarmed"
    assert any("wind on PX4 SIH" in m["message"] for m in fl.messages("/events"))
    # the hold, from 2 s into the track phase to the landing (by log time: t_s restarts at take-off)
    phases = fl.topics["/flight/phase"]
    assert phases.messages is not None
    at = {m["phase"]: int(ns) for m, ns in zip(phases.messages, phases.log_time_ns, strict=True)}
    t0_ns, t1_ns = at["track"] + 2_000_000_000, at["land"]

    def held(topic: str) -> list[dict[str, Any]]:
        data = fl.topics[topic]
        assert data.messages is not None
        return [m for m, ns in zip(data.messages, data.log_time_ns, strict=True) if t0_ns <= ns <= t1_ns]

    w = held("/wind")
    assert len(w) > 10 * 4  # 10 Hz
    assert all(m["commanded_from_ne_mps"] == [0.0, 3.0] for m in w)
    assert all(m["echoed_from_ne_mps"] == [0.0, 3.0] for m in w)  # PX4 said it has it
    felt = np.array([m["felt_from_ne_mps"] for m in w], dtype=float)
    known = np.all(
        np.isfinite(felt), axis=1
    )  # (none while the truth's samples come too sparse: a load burst)
    assert np.mean(known) > 0.8, np.mean(known)
    # what the physics applied, from the truth's motion alone (velocity, attitude): the wind commanded
    med = np.median(felt[known], axis=0)
    assert med == pytest.approx([0.0, 3.0], abs=0.4), med
    # the vehicle leans into it: rolled right by ~17 deg while holding its position
    roll = np.median([_roll_deg(m["q_ned_frd"]) for m in held("/vehicle/ground_truth")])
    assert 12.0 < roll < 22.0, roll
