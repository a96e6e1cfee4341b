"""The log's timeline (MCAP log time, Foxglove's) for a flight faster than real time follows the flight clock:
a real in-process flight (about 20x real time here) plays back at its real pace, its duration in the review
is its flight time, and the Foxglove timestamps inside the messages (/pose, /tf, /events) match the log
time. A flight at real time keeps the wall clock (Contract 4). Real MCAP files, written and read back."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from offboard.config import load_plan
from offboard.flight.runner import FlightRunner
from offboard.recording import Recorder
from offboard.recording.reader import read_log
from offboard.recording.recorder import LogClock
from offboard.review.summary import review
from offboard.transport.inprocess import InProcessLink
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import FLIGHTS


def _messages(path: Path, topic: str) -> list[tuple[int, dict]]:
    with path.open("rb") as f:
        return [
            (m.log_time, json.loads(m.data))
            for _, ch, m in make_reader(f).iter_messages(topics=[topic])
            if ch.topic == topic
        ]


def _stamp_ns(ts: dict) -> int:
    return int(ts["sec"]) * 1_000_000_000 + int(ts["nsec"])


def test_an_in_process_flight_is_logged_on_its_own_clock(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # ~20x real time on an idle machine, under 2x on one shared by many test runs: take over from 1.1x
    monkeypatch.setattr(LogClock, "FASTER", 1.1)
    plan = load_plan(FLIGHTS / "hover.toml")
    plan = dataclasses.replace(
        plan, plan=dataclasses.replace(plan.plan, takeoff_duration_s=3.0, duration_s=4.0)
    )
    log = tmp_path / "inprocess.mcap"
    sim = Simulation(SimConfig(seed=2))
    wall0 = time.monotonic()
    res = FlightRunner(plan, link=InProcessLink(sim), log_path=log).run()
    wall_s = time.monotonic() - wall0
    assert res.outcome == "completed", res.reason
    r = review(read_log(log))
    assert r["flight_time_s"] > 1.1 * wall_s  # (it did run faster than real time)
    # the log's span is the flight's, from the first position to the disarm (connecting took wall time only)
    positions = _messages(log, "/vehicle/local_position")
    flown_s = positions[-1][1]["t_s"] - positions[0][1]["t_s"]
    assert flown_s > r["flight_time_s"] + 3.0  # (prestream, landing and disarm beside the steps)
    # (the first second of flight time kept the wall clock's pace, until the flight clock took over)
    assert flown_s - LogClock.DECIDE_AFTER_S <= r["duration_s"] <= flown_s + 0.5
    summary = read_log(log).metadata["summary"]
    assert summary["log_clock"].startswith("flight (vehicle clock t_s; the flight ran")
    # every step: log time - t_s is one constant once the flight clock took over (after its first second)
    err = _messages(log, "/control/error")
    offsets = np.array([ns - round(m["t_s"] * 1e9) for ns, m in err if m["t_s"] > 1.5])
    assert offsets.size > 200 and int(offsets.max() - offsets.min()) <= 1
    # the Foxglove timestamps inside the messages are the log time (3D panel, Log panel)
    for topic, key in (("/pose", "timestamp"), ("/events", "timestamp")):
        msgs = _messages(log, topic)
        assert msgs and all(_stamp_ns(m[key]) == ns for ns, m in msgs), topic
    tf = _messages(log, "/tf")
    assert all(_stamp_ns(t["timestamp"]) == ns for ns, m in tf for t in m["transforms"])


def _synthetic(path: Path, speed: float, mode: str = "auto") -> list[int]:
    """4 s of steps at 50 Hz of flight time, stamped with a wall clock that runs 1/speed as fast."""
    rec = Recorder(path, {"run": {"plan": "synthetic"}}, log_clock=mode)
    wall0 = 1_700_000_000_000_000_000
    given = []
    for i in range(200):
        t_s = 0.02 * i
        ns = wall0 + round(t_s / speed * 1e9)
        given.append(ns)
        rec.write("/loop/timing", ns, {"t_s": t_s, "dt_s": 0.02, "compute_s": 1e-4, "missed": False})
        rec.event(
            ns + round(0.01 / speed * 1e9), "info", f"between steps {i} and {i + 1}"
        )  # no t_s of its own
    rec.finish({"outcome": "completed"})
    return given


def test_a_real_time_flight_keeps_the_wall_clock_and_a_fast_one_takes_the_flights(tmp_path: Path) -> None:
    given = _synthetic(tmp_path / "rt.mcap", 1.0)
    logged = [ns for ns, _ in _messages(tmp_path / "rt.mcap", "/loop/timing")]
    assert logged == given  # Contract 4: the caller's wall-clock times as they were
    assert read_log(tmp_path / "rt.mcap").metadata["summary"]["log_clock"] == "wall (receive/send time)"

    given = _synthetic(tmp_path / "fast.mcap", 20.0)
    msgs = _messages(tmp_path / "fast.mcap", "/loop/timing")
    logged = [ns for ns, _ in msgs]
    assert logged[:51] == given[:51]  # the wall clock for the first second of flight time ...
    span_s = (logged[-1] - logged[0]) * 1e-9
    assert span_s == pytest.approx(1.0 / 20.0 + 2.98, abs=1e-6)  # ... then the flight's: 3.98 s in all
    assert "20x faster" in read_log(tmp_path / "fast.mcap").metadata["summary"]["log_clock"]
    # a message without a t_s of its own lies half way between its steps on the flight clock too
    events = _messages(tmp_path / "fast.mcap", "/events")
    for (ns, m), step in zip(events[100:110], logged[100:110], strict=True):
        assert ns - step == pytest.approx(10_000_000, abs=1_000) and m["t_s"] == pytest.approx(
            msgs[logged.index(step)][1]["t_s"] + 0.01, abs=1e-6
        )

    forced = _synthetic(tmp_path / "forced.mcap", 20.0, mode="flight")
    logged = [ns for ns, _ in _messages(tmp_path / "forced.mcap", "/loop/timing")]
    assert logged[0] == forced[0] and (logged[-1] - logged[0]) * 1e-9 == pytest.approx(3.98, abs=1e-6)


def test_the_log_clock_decides_once_from_the_flight_clock_moving() -> None:
    c = LogClock()
    c.explicit(0, 0.0)
    c.explicit(3_000_000_000, 0.0)  # connecting: 3 s of wall time at flight time 0 do not count
    c.explicit(3_100_000_000, 1.0)  # then 1 s of flight in 0.1 s: 10x
    assert c.clock == "flight" and c.speed == pytest.approx(10.0)
    assert c.log_time(3_200_000_000, 2.0) == 4_100_000_000
    with pytest.raises(ValueError, match="log clock"):
        LogClock("vehicle")
