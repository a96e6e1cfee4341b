"""The breach vocabulary (flight/breach.py): steps, time, share and episodes, counted per phase."""

from __future__ import annotations

import pytest

from offboard.flight.breach import BREACH_KEYS, count_breaches


def test_counts_steps_time_and_episodes_per_phase() -> None:
    t = [0.0, 0.02, 0.04, 0.06, 0.08, 0.10, 0.12, 0.14, 0.16, 0.20]
    ph = ["takeoff", "takeoff", "track", "track", "track", "track", "track", "track", "track", "land"]
    ins = [True, False, False, True, False, False, True, True, False, False]
    c = count_breaches(t, ph, ins)
    j = c.to_json()
    assert list(j) == list(BREACH_KEYS)
    assert j["steps_outside"] == 4  # t = 0.04, 0.08, 0.10, 0.16
    assert j["steps_outside_takeoff"] == 1
    assert c.steps_outside_total == 6  # the landing's too
    assert j["episodes_outside"] == 3  # [0.04], [0.08, 0.10], [0.16]
    assert j["time_outside_s"] == pytest.approx(4 * 0.02)  # each step: the time since the previous one
    assert c.tracking_time_s == pytest.approx(7 * 0.02)
    assert j["time_outside_share"] == pytest.approx(4 / 7)


def test_empty_and_all_inside() -> None:
    assert count_breaches([], [], []).to_json()["time_outside_share"] == 0.0
    c = count_breaches([0.0, 0.02], ["track", "track"], [True, True])
    assert c.to_json() == dict.fromkeys(BREACH_KEYS, 0) | {"time_outside_s": 0.0, "time_outside_share": 0.0}
