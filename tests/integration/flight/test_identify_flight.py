"""``offboard identify`` on sim_bridge: the identification flight re-identifies the shipped profile
(flights/vehicles/sim_bridge.toml), in process (fast) and over loopback UDP with the CLI (the hover thrust
comes from ATTITUDE_TARGET, which only the MAVLink link records); plans take their actuator model from a
profile; a log without excitation is refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from offboard.cli import main
from offboard.config import load_plan
from offboard.errors import ConfigError
from offboard.flight.identify_flight import (
    IDENTIFY_PLAN,
    attitude_target_thrust,
    fly_identification,
    identification_data,
    identification_plan,
)
from offboard.flight.runner import FlightRunner
from offboard.flight.setup import controller_config
from offboard.identify import IdentifyError, Manoeuvre, identify
from offboard.transport.inprocess import InProcessLink
from offboard.vehicle import VehicleProfile, load_profile, profile_toml
from sim_bridge.estimator import EstimateErrorConfig
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import FLIGHTS

SIM_PROFILE = FLIGHTS / "vehicles" / "sim_bridge.toml"


def _inprocess_flight(tmp_path: Path, seed: int = 0) -> Path:
    # the estimator's white noise only (0.01 m, 0.02 m/s), which the fitted noise is compared with: the
    # PX4-like offset, wander and in-air velocity error are off (sim_bridge/estimator.py)
    sim = Simulation(SimConfig(seed=seed, estimate_error=EstimateErrorConfig()))
    link = InProcessLink(sim, position_rate_hz=50.0)
    log = tmp_path / "identify.mcap"
    res = fly_identification(load_plan(IDENTIFY_PLAN), link, log_path=log, record_raw=False)
    assert res.flown, res.reason
    assert res.envelope_violations == 0, res.to_json_dict()
    return log


def _close_to_profile(ident: object, prof: VehicleProfile, *, tol_lag_s: float = 0.04) -> None:
    for i, fit in enumerate(ident.axes):  # type: ignore[attr-defined]
        assert fit.problem() is None
        assert fit.equivalent_lag_s == pytest.approx(prof.tau_s[i] + prof.dead_time_s[i], abs=tol_lag_s), fit
        assert fit.gain == pytest.approx(prof.gain[i], abs=0.15), fit


def test_inprocess_identification_matches_the_shipped_profile(tmp_path: Path) -> None:
    log = _inprocess_flight(tmp_path)
    data = identification_data(log)
    ident = identify(data)
    ident.check()
    prof = load_profile(SIM_PROFILE)
    _close_to_profile(ident, prof)
    # the manoeuvre stayed inside its box, and the noise is sim_bridge's own (SimConfig defaults)
    offset = data.position_ned_m - data.position_ned_m[0]
    assert float(np.max(np.abs(offset))) < Manoeuvre().box_m
    assert ident.position_noise_m == pytest.approx((0.01,) * 3, rel=0.25)
    assert ident.velocity_noise_mps == pytest.approx((0.02,) * 3, rel=0.25)
    # horizontal responds with a lag plus dead time, vertical (thrust only) much faster
    assert ident.axes[0].equivalent_lag_s > 3 * ident.axes[2].equivalent_lag_s
    assert ident.hover_thrust is None  # the in-process link records no ATTITUDE_TARGET


def test_a_log_without_excitation_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sim = Simulation(SimConfig(seed=0))
    plan = identification_plan(load_plan(IDENTIFY_PLAN), Manoeuvre())
    log = tmp_path / "plain.mcap"
    res = FlightRunner(plan, InProcessLink(sim), log_path=log, record_raw=False).run()  # no excitation
    assert res.flown, res.reason
    with pytest.raises(IdentifyError, match="refusing the identification: axis x: excitation too small"):
        identify(identification_data(log)).check()
    assert main(["identify", "--from-log", str(log), "--out", str(tmp_path / "p.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "excitation too small" in err[0], err
    assert not (tmp_path / "p.toml").exists()


def test_a_short_flight_is_not_fitted(tmp_path: Path) -> None:
    sim = Simulation(SimConfig(seed=0))
    log = tmp_path / "hover.mcap"
    res = FlightRunner(
        load_plan(FLIGHTS / "hover.toml"), InProcessLink(sim), log_path=log, record_raw=False
    ).run()
    assert res.flown
    with pytest.raises(IdentifyError, match="shorter than the manoeuvre"):
        identification_data(log)


def test_identification_needs_a_hover_plan_and_acceleration_setpoints(tmp_path: Path) -> None:
    from offboard.errors import OffboardError

    with pytest.raises(OffboardError, match="needs a hover plan, not 'figure8'"):
        identification_plan(load_plan(FLIGHTS / "figure8.toml"), Manoeuvre())
    p = tmp_path / "p.toml"
    p.write_text(IDENTIFY_PLAN.read_text().replace('variant = "ppc"', 'variant = "px4"'))
    with pytest.raises(OffboardError, match="acceleration setpoints only, not variant 'px4'"):
        identification_plan(load_plan(p), Manoeuvre())


def test_attitude_target_frame_decoding() -> None:
    import os

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import common

    mav = common.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = common.MAVLink_attitude_target_message(123456, 0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.4875)
    frame = bytes(msg.pack(mav))
    assert attitude_target_thrust(frame) == (123456, pytest.approx(0.4875))
    other = common.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav)
    assert attitude_target_thrust(bytes(other)) is None


# --- profiles in plans -----------------------------------------------------------------------------------


def test_shipped_profiles_load_and_feed_a_plan(tmp_path: Path) -> None:
    for name in ("sim_bridge", "px4_sih"):
        prof = load_profile(FLIGHTS / "vehicles" / f"{name}.toml")
        assert prof.name == name and prof.hover_thrust is not None
        assert prof.identified_utc and prof.command.startswith("offboard identify --connect")
        plan_path = tmp_path / f"{name}.toml"
        plan_path.write_text(
            f'[vehicle]\nprofile = "{name}"\n[trajectory]\nkind = "hover"\n[plan]\nduration_s = 5.0\n'
        )
        plan = load_plan(plan_path)
        cfg = controller_config(plan)
        assert cfg.actuator_tau_s == pytest.approx(prof.actuator_model_tau_s)
        assert plan.limits.hover_thrust == pytest.approx(prof.hover_thrust)
        assert plan.flatten()["vehicle.profile"] == name
        # the text it was written as reads back to the same profile
        again = tmp_path / f"{name}_again.toml"
        again.write_text(profile_toml(prof))
        assert load_profile(again).tau_s == prof.tau_s


def test_a_plans_own_settings_win_over_the_profile(tmp_path: Path) -> None:
    p = tmp_path / "p.toml"
    p.write_text(
        '[vehicle]\nprofile = "sim_bridge"\n[trajectory]\nkind = "hover"\n[plan]\nduration_s = 5.0\n'
        "[controller.gains]\nactuator_tau_s = [0.3, 0.3, 0.2]\n[limits]\nhover_thrust = 0.6\n"
    )
    plan = load_plan(p)
    assert controller_config(plan).actuator_tau_s == (0.3, 0.3, 0.2)
    assert plan.limits.hover_thrust == 0.6


def test_a_plan_without_a_profile_is_unchanged() -> None:
    plan = load_plan(FLIGHTS / "hover.toml")
    assert plan.vehicle.profile is None and "vehicle.profile" not in plan.flatten()
    assert "actuator_tau_s" not in plan.controller.gains


@pytest.mark.parametrize(
    ("profile_text", "expect"),
    [
        (None, "[vehicle] profile: "),
        ("[vehicle]\nname = 'x'\n", "[response]: missing table"),
        (SIM_PROFILE.read_text().replace("tau_s = [", "tau_ms = ["), "[response] tau_ms: unknown key"),
        (SIM_PROFILE.read_text().replace("rate_hz = ", "rate_hz = 'fast' #"), "[response] rate_hz: expected"),
    ],
)
def test_bad_profiles_are_one_line_errors(tmp_path: Path, profile_text: str | None, expect: str) -> None:
    prof = tmp_path / "vehicles" / "v.toml"
    if profile_text is not None:
        prof.parent.mkdir()
        prof.write_text(profile_text)
    p = tmp_path / "p.toml"
    p.write_text(
        '[vehicle]\nprofile = "vehicles/v.toml"\n[trajectory]\nkind = "hover"\n[plan]\nduration_s = 5.0\n'
    )
    with pytest.raises(ConfigError) as exc:
        load_plan(p)
    msg = str(exc.value)
    assert "\n" not in msg and expect in msg and "[vehicle] profile" in msg, msg


# --- loopback UDP, the CLI end to end ---------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_cli_identifies_sim_bridge_over_loopback(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from offboard.flight.session import SimChild, sim_command
    from offboard.transport.mavlink import MavlinkLink

    probe = MavlinkLink("udpin://127.0.0.1:0")
    probe.bind()
    port = probe.local_port
    probe.close()
    child = SimChild(sim_command(port, 1.0, "none", 1))  # real time: a loaded machine shows as dead time
    try:
        child.wait_ready(60.0)
        out = tmp_path / "sim.toml"
        log = tmp_path / "identify.mcap"
        code = main(
            [
                "identify",
                "--connect",
                f"udpin://127.0.0.1:{port}",
                "--out",
                str(out),
                "--log",
                str(log),
                "--json",
            ]
        )
    finally:
        child.stop()
    assert code == 0, capsys.readouterr().err
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["problems"] == [] and result["profile"] == str(out)
    got, shipped = load_profile(out), load_profile(SIM_PROFILE)
    for i in range(3):
        assert got.tau_s[i] + got.dead_time_s[i] == pytest.approx(
            shipped.tau_s[i] + shipped.dead_time_s[i], abs=0.04
        )
    assert got.hover_thrust == pytest.approx(shipped.hover_thrust, abs=0.02)
    assert got.hover_thrust == pytest.approx(0.5, abs=0.02)  # sim_bridge's airframe hovers at half thrust
    assert "--connect" in got.command and got.log == str(log)
    # the log refits to the same numbers
    assert main(["identify", "--from-log", str(log), "--json"]) == 0
    refit = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert refit["axes"]["x"]["tau_s"] == pytest.approx(got.tau_s[0], abs=1e-3)
