"""The shipped plans, campaign specs and vehicle profiles (offboard/plans.py): package data found by name."""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path

import pytest

from offboard import plans
from offboard.cli import main
from tests.helpers.paths import FLIGHTS, ROOT


def test_the_package_data_is_the_checkouts_flights_directory() -> None:
    # offboard/flights links to flights/, so a checkout ships (and finds) exactly what is in flights/
    assert plans.data_dir("plan").resolve() == FLIGHTS.resolve()
    assert plans.data_dir("vehicle").resolve() == (FLIGHTS / "vehicles").resolve()
    assert plans.shipped("plan") == sorted(p.stem for p in FLIGHTS.glob("*.toml"))
    assert plans.shipped("campaign") == sorted(p.stem for p in (FLIGHTS / "campaigns").glob("*.toml"))
    assert {"figure8", "identify"} <= set(plans.shipped("plan"))
    assert "sim_bridge" in plans.shipped("vehicle")


def test_pyproject_ships_every_kind_and_no_logs() -> None:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    kinds = {plans.DATA_PACKAGE, *(f"{plans.DATA_PACKAGE}.{d}" for d in plans.KINDS.values() if d)}
    assert kinds <= set(cfg["package-data"])
    assert f"{plans.DATA_PACKAGE}.logs*" in cfg["packages"]["find"]["exclude"]


def test_a_name_finds_the_shipped_file_from_any_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert plans.find("plan", "figure8") == plans.data_dir("plan") / "figure8.toml"
    assert plans.find("plan", "figure8.toml") == plans.data_dir("plan") / "figure8.toml"
    assert plans.find("campaign", "px4_sih") == plans.data_dir("campaign") / "px4_sih.toml"


def test_a_path_wins_over_a_name_and_an_unknown_name_is_left_as_typed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "figure8").write_text("not a plan")
    assert plans.find("plan", "figure8") == Path("figure8")  # the file here, as typed
    assert plans.find("plan", "nosuch") == Path("nosuch")
    assert plans.find("plan", "sub/figure8") == Path("sub/figure8")  # a path, never a name
    assert plans.find("plan", "x" * (os.pathconf(".", "PC_NAME_MAX") + 10)).name.startswith("x")


def test_offboard_plans_lists_them(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plans", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["plan"]["names"] == plans.shipped("plan")
    assert out["vehicle"]["names"] == plans.shipped("vehicle")
    assert main(["plans"]) == 0
    assert "figure8" in capsys.readouterr().out


def test_check_by_name_from_another_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["check", "figure8", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ok"] is True
    assert main(["check", "nosuch"]) == 2
    assert "nosuch: no such flight plan" in capsys.readouterr().err
