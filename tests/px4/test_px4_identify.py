"""``offboard identify`` on real PX4 v1.16 SITL (SIH): the identification flight re-identifies the shipped
profile flights/vehicles/px4_sih.toml. Needs the ``px4_sitl`` fixture (tests/conftest.py) and a PX4 SITL;
skips without them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from offboard.config import load_plan
from offboard.flight.identify_flight import IDENTIFY_PLAN, fly_identification, identification_data
from offboard.flight.session import CONTROL_PRIORITY
from offboard.identify import identify
from offboard.transport.mavlink import MavlinkLink
from offboard.vehicle import load_profile
from tests.helpers.paths import FLIGHTS

PROFILE = FLIGHTS / "vehicles" / "px4_sih.toml"
INSTANCE = 8  # tests/px4/test_px4_flights.py uses 1..7
pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]


def test_px4_sih_identification_matches_the_shipped_profile(
    request: pytest.FixtureRequest, tmp_path: Path
) -> None:
    try:
        px4_sitl: Any = request.getfixturevalue("px4_sitl")
    except pytest.FixtureLookupError:
        pytest.skip("no px4_sitl fixture (tests/conftest.py)")
    px4 = px4_sitl(INSTANCE)
    plan = load_plan(IDENTIFY_PLAN)
    link = MavlinkLink(
        px4.offboard_url,
        command_timeout_s=plan.failsafe.command_timeout_s,
        command_retries=plan.failsafe.command_retries,
        control_priority=CONTROL_PRIORITY,  # as offboard identify flies: a late step is dead time
    )
    link.bind()
    log = tmp_path / "identify.mcap"
    res = fly_identification(plan, link, log_path=log, connection=px4.offboard_url)
    assert res.flown, res.reason
    ident = identify(identification_data(log))
    ident.check()  # enough excitation, residuals within bounds
    prof = load_profile(PROFILE)
    for i, fit in enumerate(ident.axes):
        assert fit.equivalent_lag_s == pytest.approx(prof.tau_s[i] + prof.dead_time_s[i], abs=0.05), fit
        assert fit.gain == pytest.approx(prof.gain[i], abs=0.2), fit
    # horizontal: PX4's attitude loop plus the link; vertical: thrust only, much faster
    assert ident.axes[0].equivalent_lag_s > 2 * ident.axes[2].equivalent_lag_s
    assert ident.hover_thrust is not None and prof.hover_thrust is not None
    assert ident.hover_thrust == pytest.approx(prof.hover_thrust, abs=0.03)
