"""Campaign specs: the shipped ones parse; every mistake is one line naming file, table and key; the paired
sampling is a function of (seed, run index, quantity) only; the pure modules stay pure."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from offboard.campaign.sampling import disturbance_names, sample_conditions, start_ned_m, wind_ned_mps
from offboard.campaign.spec import load_spec, parse_spec
from offboard.errors import ConfigError
from tests.helpers.paths import FLIGHTS, ROOT
from tests.test_architecture import FORBIDDEN_IN_PURE, _imports

BASE = {"campaign": {"plans": ["hover"], "variants": ["ppc", "px4"]}}


def _spec(**tables: object) -> object:
    data = {**BASE, **tables}
    return parse_spec(data, Path("/somewhere/spec.toml"))


def test_the_shipped_specs_parse() -> None:
    paper = load_spec(FLIGHTS / "campaigns" / "paper_disturbance.toml")
    assert paper.runs == 200 and paper.variants == ("ppc", "paper", "wppc", "pid", "px4")
    assert [p.name for p in paper.plans] == ["paper_example2.toml"]
    assert paper.dist("airframe", "mass_scale").args == (0.8, 1.2)
    assert paper.dist("disturbance", "paper_scale").kind == "uniform"
    assert paper.dist("sensor", "position_noise_m").kind == "uniform"
    assert paper.dist("disturbance", "gust_sigma_mps").args[1] > 0
    px4 = load_spec(FLIGHTS / "campaigns" / "px4_sih.toml")
    assert px4.runs == 20 and px4.variants == ("ppc", "wppc", "px4") and px4.vehicle == "px4"
    assert [p.stem for p in px4.plans] == ["figure8", "square"]
    assert len(paper.digest) == 16 and paper.digest != px4.digest
    sih = load_spec(FLIGHTS / "campaigns" / "sihsim_figure8.toml")
    assert sih.runs == 30 and sih.variants == ("ppc", "px4") and sih.airframe == "sihsim_quadx"


@pytest.mark.parametrize(
    ("tables", "message"),
    [
        ({"campaign": {"plans": ["hover"], "variants": ["ppc"], "runz": 3}}, "[campaign] runz: unknown key"),
        (
            {"campaign": {"plans": ["hover"], "variants": ["lqr"]}},
            "[campaign] variants: unknown variant 'lqr'",
        ),
        ({"campaign": {"plans": [], "variants": ["ppc"]}}, "[campaign] plans: expected a non-empty list"),
        ({"campaign": {"plans": ["nope"], "variants": ["ppc"]}}, "[campaign] plans: no plan 'nope'"),
        ({"campaign": {"plans": ["hover"], "variants": ["ppc"], "runs": 0}}, "[campaign] runs: must be in"),
        (
            {"campaign": {"plans": ["hover"], "variants": ["ppc"], "runs": True}},
            "[campaign] runs: expected int",
        ),
        (
            {"airframe": {"mass_scale": {"uniform": [0.8]}}},
            "[airframe] mass_scale: uniform: expected [lo, hi]",
        ),
        ({"airframe": {"mass_scale": {"uniform": [0.0, 1.2]}}}, "[airframe] mass_scale: 0 is outside"),
        ({"airframe": {"mass": 1.2}}, "[airframe] mass: unknown key"),
        ({"sensor": {"position_noise_m": {"normal": [0.01, 0.01]}}}, "normal: needs clip"),
        ({"sensor": {"position_noise_m": "high"}}, "[sensor] position_noise_m: expected a number or"),
        ({"wind": {}}, "[wind]: unknown table"),
        ({"link": {"faults": 3}}, "[link] faults: expected a table"),
        ({"link": {"faults": {"drop": 0.1}}}, "[link.faults] drop: unknown link fault (allowed: loss,"),
        ({"link": {"faults": {"loss": 1.5}}}, "[link.faults] loss: 1.5 is outside [0, 1]"),
        ({"link": {"faults": {"outage": 3}}}, '[link.faults] outage: expected "START:DURATION'),
    ],
)
def test_a_bad_spec_is_one_line_naming_file_table_and_key(tables: dict[str, object], message: str) -> None:
    data = {**BASE, **tables}
    with pytest.raises(ConfigError) as info:
        parse_spec(data, Path("/somewhere/spec.toml"))
    text = str(info.value)
    assert text.startswith("/somewhere/spec.toml: ") and "\n" not in text
    assert message in text, text


def test_a_missing_or_broken_file_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read the campaign spec"):
        load_spec(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[campaign\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: invalid TOML"):
        load_spec(bad)


def test_paired_conditions_depend_on_seed_run_and_name_only() -> None:
    a = _spec(airframe={"mass_scale": {"uniform": [0.8, 1.2]}})
    b = _spec(
        airframe={"mass_scale": {"uniform": [0.8, 1.2]}, "drag_scale": {"uniform": [0.5, 1.5]}},
        disturbance={"gust_sigma_mps": {"choice": [0.0, 1.0]}},
    )
    for run in range(5):
        ca, cb = sample_conditions(a, run), sample_conditions(b, run)  # type: ignore[arg-type]
        assert ca == sample_conditions(a, run)  # type: ignore[arg-type]
        # adding quantities leaves the others' draws as they were
        assert ca["airframe.mass_scale"] == cb["airframe.mass_scale"]
        assert ca["sim_seed"] == cb["sim_seed"] and ca["wind_dir_rad"] == cb["wind_dir_rad"]
        assert ca["airframe.drag_scale"] == 1.0 and 0.5 <= cb["airframe.drag_scale"] <= 1.5
        assert cb["disturbance.gust_sigma_mps"] in (0.0, 1.0)
    masses = [sample_conditions(a, r)["airframe.mass_scale"] for r in range(400)]  # type: ignore[arg-type]
    assert min(masses) >= 0.8 and max(masses) <= 1.2
    assert len(set(masses)) == 400
    assert 0.97 < float(np.mean(masses)) < 1.03  # uniform on [0.8, 1.2]: mean 1, sd of the mean 0.006
    other_seed = parse_spec(
        {
            "campaign": {**BASE["campaign"], "seed": 9},
            **{"airframe": {"mass_scale": {"uniform": [0.8, 1.2]}}},
        },
        Path("/s.toml"),
    )
    assert sample_conditions(other_seed, 0)["airframe.mass_scale"] != masses[0]


def test_normal_is_clipped_and_directions_make_vectors() -> None:
    s = _spec(
        sensor={"position_noise_m": {"normal": [0.0, 1.0], "clip": [0.0, 0.02]}},
        disturbance={"wind_speed_mps": 2.0, "paper_scale": 1.0},
        initial={"offset_m": 3.0},
    )
    for run in range(20):
        c = sample_conditions(s, run)  # type: ignore[arg-type]
        assert 0.0 <= c["sensor.position_noise_m"] <= 0.02
        w = wind_ned_mps(c)
        assert math.hypot(w[0], w[1]) == pytest.approx(2.0) and w[2] == 0.0
        assert math.hypot(*start_ned_m(c)[:2]) == pytest.approx(3.0)
        assert disturbance_names(c) == ("paper", "wind")
    assert disturbance_names(sample_conditions(_spec(), 0)) == ("none",)  # type: ignore[arg-type]


def test_the_campaigns_pure_modules_import_no_io_or_concurrency() -> None:
    for name in ("spec.py", "sampling.py", "summary.py"):
        path = ROOT / "offboard" / "campaign" / name
        bad = {n for n in _imports(path) if n.split(".")[0] in FORBIDDEN_IN_PURE | {"sim_bridge"}}
        assert not bad, f"{name} imports {bad}"


def test_link_faults_sampled_per_run_and_written_as_sim_bridge_tokens() -> None:
    from offboard.campaign.sampling import fault_tokens
    from sim_bridge.faults import parse_faults

    spec = _spec(
        link={"faults": {"loss": {"uniform": [0.0, 0.2]}, "latency": 40, "outage": ["5:1@up", "9:1"]}}
    )
    assert spec.link_faults["outage"] == ("5:1@up", "9:1")  # type: ignore[attr-defined]
    draws = []
    for run in range(3):
        c = sample_conditions(spec, run)  # type: ignore[arg-type]
        assert c == sample_conditions(spec, run)  # type: ignore[arg-type]
        tokens = fault_tokens(spec.link_faults, c)  # type: ignore[attr-defined]
        assert tokens[1:] == ["latency=40.0", "outage=5:1@up", "outage=9:1"]
        f = parse_faults(tokens)
        assert f.up.loss == f.down.loss == c["link.faults.loss"] and 0.0 <= f.up.loss <= 0.2
        assert f.up.outages == ((5.0, 1.0), (9.0, 1.0)) and f.down.outages == ((9.0, 1.0),)
        draws.append(f.up.loss)
    assert len(set(draws)) == 3
    plain = sample_conditions(_spec(), 0)  # type: ignore[arg-type]
    assert {k: v for k, v in sample_conditions(spec, 0).items() if not k.startswith("link.faults")} == plain  # type: ignore[arg-type]


def test_a_bad_link_fault_text_is_one_line_naming_the_spec_and_the_fault() -> None:
    from offboard.campaign.flight import link_fault_spec

    assert link_fault_spec([]) is None
    for tokens, message in (
        (["loss=0.1@sideways"], "'loss=0.1@sideways'"),
        (["outage=10"], "START:DURATION"),
    ):
        with pytest.raises(ConfigError) as info:
            link_fault_spec(tokens, "/somewhere/spec.toml: ")
        text = str(info.value)
        assert text.startswith("/somewhere/spec.toml: [link.faults]: fault") and message in text, text


def test_a_campaigns_airframe_flies_with_that_airframes_estimate_error() -> None:
    """`airframe = "sihsim_quadx"` in a spec is the vehicle `sim-bridge --airframe sihsim_quadx` is: with
    EKF2's horizontal wander and attitude error, not only the default airframe's height errors."""
    from offboard.campaign.flight import sim_config
    from sim_bridge.estimator import PX4_SIH_ESTIMATE_ERROR, SIH_EKF2_ESTIMATE_ERROR

    c = sample_conditions(_spec(), 0)  # type: ignore[arg-type]
    assert sim_config(c, "sihsim_quadx").estimate_error == SIH_EKF2_ESTIMATE_ERROR
    assert sim_config(c, "quad_x_2kg").estimate_error == PX4_SIH_ESTIMATE_ERROR
