"""The [failsafe] link-loss keys (docs/safety.md): defaults and one-line errors naming file, table, key."""

from __future__ import annotations

from pathlib import Path

import pytest

from offboard.config import load_plan
from offboard.errors import ConfigError
from offboard.flight.failsafe import implausible, vehicle_left

MIN = '[plan]\nduration_s = 5.0\n[trajectory]\nkind = "hover"\n'


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "p.toml"
    p.write_text(text)
    return p


def test_link_loss_defaults(tmp_path: Path) -> None:
    fs = load_plan(_write(tmp_path, MIN)).failsafe
    assert (fs.link_loss_timeout_s, fs.resume_on_link, fs.link_loss_action) == (5.0, True, "land")
    fs = load_plan(
        _write(
            tmp_path,
            MIN
            + '[failsafe]\nlink_loss_timeout_s = 2\nresume_on_link = false\nlink_loss_action = "return"\n',
        )
    ).failsafe
    assert (fs.link_loss_timeout_s, fs.resume_on_link, fs.link_loss_action) == (2.0, False, "return")


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ('link_loss_action = "rtl"', '[failsafe] link_loss_action: must be "hold", "land" or "return"'),
        ("link_loss_timeout_s = 0.1", "[failsafe] link_loss_timeout_s: must be in [stale_telemetry_s = 0.5"),
        ("link_loss_timeout_s = nan", "[failsafe] link_loss_timeout_s: must be in"),
        ("link_loss_timeout_s = 1e9", "[failsafe] link_loss_timeout_s: must be in"),
        ('resume_on_link = "yes"', "[failsafe] resume_on_link: expected true or false"),
        ("link_los_timeout_s = 3", "[failsafe] link_los_timeout_s: unknown key"),
    ],
)
def test_bad_link_loss_keys_are_one_line_errors(tmp_path: Path, text: str, expect: str) -> None:
    with pytest.raises(ConfigError) as ei:
        load_plan(_write(tmp_path, MIN + "[failsafe]\n" + text + "\n"))
    msg = str(ei.value)
    assert expect in msg and "\n" not in msg and "p.toml" in msg


@pytest.mark.parametrize(
    ("p", "v", "why"),
    [
        ((0.0, 0.0, -2.0), (0.0, 0.0, 0.0), ""),
        ((1e5, -1e5, 0.0), (1e3, -1e3, 0.0), ""),
        ((1e38, 0.0, 0.0), (0.0, 0.0, 0.0), "position beyond"),
        ((float("nan"), 0.0, 0.0), (0.0, 0.0, 0.0), "non-finite position"),
        ((0.0, 0.0, 0.0), (0.0, float("inf"), 0.0), "non-finite velocity"),
        ((0.0, 0.0, 0.0), (0.0, 0.0, -1001.0), "velocity beyond"),
    ],
)
def test_implausible_telemetry(p: tuple[float, ...], v: tuple[float, ...], why: str) -> None:
    got = implausible(p, v)
    assert (why in got) if why else got == ""


def test_vehicle_left_lines() -> None:
    assert vehicle_left(seen=False, age_s=0.0, mode="", armed=False, landed=None) == "unknown (no telemetry)"
    assert (
        vehicle_left(seen=True, age_s=0.1, mode="AUTO.LOITER", armed=False, landed=True) == "landed, disarmed"
    )
    assert (
        vehicle_left(seen=True, age_s=0.1, mode="AUTO.LOITER", armed=True, landed=False)
        == "holding in Hold mode, armed"
    )
    assert vehicle_left(seen=True, age_s=6.0, mode="OFFBOARD", armed=True, landed=False) == (
        "unknown (no telemetry for 6.0 s; last seen in OFFBOARD, armed)"
    )
