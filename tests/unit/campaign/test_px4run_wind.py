"""A campaign run's [disturbance] on PX4 SIH: flown as SIH wind, only the vertical parts not applied."""

from __future__ import annotations

import pytest

from offboard.campaign.px4run import not_applied, px4_params
from offboard.wind import spec_of_conditions

BASE = {
    "airframe.mass_scale": 1.2,
    "airframe.hover_thrust_scale": 1.0,
    "airframe.drag_scale": 0.8,
    "airframe.motor_tau_scale": 1.0,
    "wind_dir_rad": 0.0,
    "sim_seed": 5.0,
}


def test_wind_and_gusts_and_paper_are_applied_but_not_their_vertical_parts() -> None:
    c = {
        **BASE,
        "disturbance.wind_speed_mps": 3.0,
        "disturbance.gust_sigma_mps": 0.5,
        "disturbance.paper_scale": 0.0,
        "initial.offset_m": 2.0,
    }
    assert not_applied(c) == ["disturbance.gust_sigma_mps:vertical", "initial.offset_m"]
    c2 = {**BASE, "disturbance.wind_speed_mps": 2.0, "disturbance.paper_scale": 0.5}
    assert not_applied(c2) == ["disturbance.paper_scale:vertical"]
    assert not_applied({**BASE, "disturbance.wind_speed_mps": 4.0}) == []


def test_the_run_flies_its_wind_with_its_own_mass_and_drag() -> None:
    c = {**BASE, "disturbance.wind_speed_mps": 3.0, "disturbance.paper_scale": 1.0}
    spec = spec_of_conditions(c)
    p = px4_params(c)
    sched = spec.schedule(p["SIH_MASS"], p["SIH_KDV"])
    # wind_dir_rad 0: the air moves north, so it blows FROM the south (SIH_WIND_N = -3); at t = 0 the
    # paper's d_v is (1, 0, ...) m/s^2: the wind of its force is -m d_v / KDV
    n, e = sched.wind_from(0.0)
    assert n == pytest.approx(-3.0 - 1.2 * 1.0 / 0.8)
    assert e == pytest.approx(0.0, abs=1e-12)
