"""offboard.Controller (offboard/library.py): a plan's controller, references and envelope restart behind
one step(t, p, v), on a point mass (the flight runner's schedule itself: tests/integration/flight/
test_library_replay.py)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

import offboard
from offboard import Controller, ControllerStep
from offboard.config import load_plan
from offboard.control import StepOutput
from offboard.errors import ConfigError
from offboard.flight.reference import ground_hold_accel
from tests.helpers.paths import FLIGHTS, ROOT

DT_S = 0.02
INPUTS: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # id(step) -> the (p, v) it was given


def _short(name: str, ground_hold_s: float | None = None, **plan_kw: float):
    plan = load_plan(FLIGHTS / f"{name}.toml")
    kw = {"takeoff_duration_s": 3.0, "settle_s": 0.5, **plan_kw}
    plan = dataclasses.replace(plan, plan=dataclasses.replace(plan.plan, **kw))
    if ground_hold_s is not None:
        plan = dataclasses.replace(
            plan, takeoff=dataclasses.replace(plan.takeoff, ground_hold_s=ground_hold_s)
        )
    return plan


def _fly_point_mass(ctl: Controller, p0, t0_s: float = 7.0):
    """Steps until done on a point mass with a constant push (the setpoint is the acceleration)."""
    p, v, t = np.asarray(p0, dtype=float), np.zeros(3), t0_s
    push = np.array([0.3, -0.2, 0.1])
    outs: list[ControllerStep] = []
    for _ in range(100_000):
        out = ctl.step(t, p, v)
        outs.append(out)
        INPUTS[id(out)] = (p.copy(), v.copy())
        if out.done:
            break
        if out.phase == "ground":  # pressed onto the ground: it stays
            t += DT_S
            continue
        v = v + DT_S * (out.accel_sp_ned_mps2 + push)
        p = p + DT_S * v
        t += DT_S
    return outs


def test_the_phases_follow_the_plans_schedule_and_the_square_is_tracked() -> None:
    plan = _short("square")
    ctl = Controller.from_plan(plan)
    assert ctl.variant == "ppc" and ctl.phase == "ground" and not ctl.started
    hold = ctl.ground_hold_s
    assert hold > 0  # the plan's default (docs/takeoff.md)
    outs = _fly_point_mass(ctl, [4.0, -3.0, 0.0])
    t0 = outs[0].t_s
    first = {}
    for o in outs:
        first.setdefault(o.phase, o.t_s - t0)
    assert list(first) == ["ground", "takeoff", "settle", "track", "done"]
    assert first["takeoff"] == pytest.approx(hold, abs=DT_S)
    assert first["settle"] == pytest.approx(hold + 3.0, abs=DT_S)
    assert first["track"] == pytest.approx(hold + 3.5, abs=DT_S)
    assert first["done"] == pytest.approx(ctl.duration_s, abs=2 * DT_S)  # (t summed in steps of 0.02)
    tracking = [o for o in outs if o.tracking]
    assert len(tracking) == pytest.approx(ctl.track_s / DT_S, abs=2)
    err = max(float(np.linalg.norm(o.e_p_m)) for o in tracking)
    assert err < 0.15, err  # the USDE takes the push out
    assert all(o.valid for o in outs)
    # the references are relative to where the vehicle stood: the square's corner 3 m north of the hover point
    refs = ctl.references
    assert refs is not None
    assert np.allclose(refs.hover_ned_m, [4.0, -3.0, -2.0])
    far = max(tracking, key=lambda o: o.reference.p_ned_m[0])
    assert far.reference.p_ned_m[0] == pytest.approx(7.0, abs=1e-6)


def test_the_envelope_restarts_when_the_trajectory_starts() -> None:
    ctl = Controller.from_plan(_short("hover", duration_s=3.0))
    outs = _fly_point_mass(ctl, [0.0, 0.0, 0.0])
    env = ctl.config.envelopes
    start_bounds = np.array([e.th0 * e.l_up for e in env])
    before = next(o for o in reversed(outs) if o.phase == "settle")
    at = next(o for o in outs if o.phase == "track")
    assert np.all(before.upper < start_bounds - 0.05)  # the envelopes had shrunk over the takeoff
    assert np.allclose(at.upper, start_bounds, atol=1e-9)  # eq. (4): th(0) = th0 again
    # ... and what was learnt stays: the disturbance estimate does not start from zero again
    assert np.linalg.norm(at.delta_hat_mps2) > 0.1


def test_the_ground_hold_sends_its_setpoints_then_the_climb_starts_from_there() -> None:
    """docs/takeoff.md: pressed onto the ground through PX4's take-off ramp, one upward request every few
    steps, no controller; then the references from where the vehicle stands, under the take-off envelope."""
    ctl = Controller.from_plan(_short("square"))
    outs = _fly_point_mass(ctl, [1.0, 2.0, 0.0])
    ground = [o for o in outs if o.phase == "ground"]
    assert len(ground) == pytest.approx(ctl.ground_hold_s / DT_S, abs=1)
    assert [o.accel_sp_ned_mps2.tolist() for o in ground] == [
        ground_hold_accel(k).tolist() for k in range(len(ground))
    ]
    assert all(o.reference is None and np.all(np.isnan(o.e_p_m)) and o.valid for o in ground)
    climb = next(o for o in outs if o.phase == "takeoff")
    refs = ctl.references
    assert refs is not None and np.allclose(refs.start_ned_m, [1.0, 2.0, 0.0])
    half = np.array([e.th0 for e in ctl.takeoff_envelopes])  # constant half-widths while climbing
    assert np.allclose(climb.upper, half) and np.allclose(climb.lower, -half)
    track = next(o for o in outs if o.phase == "track")
    assert np.allclose(track.upper, [e.th0 * e.l_up for e in ctl.track_envelopes])


def test_outputs_are_copies_and_a_step_output() -> None:
    ctl = Controller.from_plan(_short("hover", ground_hold_s=0.0))
    a = ctl.step(1.0, np.zeros(3), np.zeros(3))
    kept = a.accel_sp_ned_mps2.copy(), a.e_p_m.copy()
    b = ctl.step(1.02, np.array([0.1, 0.0, 0.0]), np.zeros(3))
    assert isinstance(a, StepOutput) and isinstance(a, ControllerStep)
    assert np.array_equal(a.accel_sp_ned_mps2, kept[0]) and np.array_equal(a.e_p_m, kept[1])
    assert not np.array_equal(a.e_p_m, b.e_p_m)
    assert a.phase == "takeoff" and a.t_s == 1.0 and a.reference is not None  # (no ground hold)


def test_non_finite_input_holds_the_setpoint_as_contract_2_says() -> None:
    ctl = Controller.from_plan(_short("hover", ground_hold_s=0.0))
    good = ctl.step(1.0, np.zeros(3), np.zeros(3))
    bad = ctl.step(1.02, np.array([np.nan, 0.0, 0.0]), np.zeros(3))
    assert good.valid and not bad.valid
    assert np.array_equal(bad.accel_sp_ned_mps2, good.accel_sp_ned_mps2)
    with pytest.raises(ValueError, match="finite"):
        Controller.from_plan(FLIGHTS / "hover.toml").step(1.0, np.array([np.nan, 0, 0]), np.zeros(3))


def test_resume_goes_on_where_the_reference_stopped() -> None:
    ctl = Controller.from_plan(_short("square"))
    outs = _fly_point_mass(ctl, [0.0, 0.0, 0.0])
    half = len(outs) // 2
    ctl2 = Controller.from_plan(_short("square"))
    for o in outs[:half]:
        ctl2.step(o.t_s, *INPUTS[id(o)])
    mid = outs[half - 1]  # the last step before the pause
    p = INPUTS[id(mid)][0]
    ctl2.resume(mid.t_s + 5.0, p, np.zeros(3))  # 5 s without control
    after = ctl2.step(mid.t_s + 5.0, p, np.zeros(3))
    assert np.allclose(after.reference.p_ned_m, mid.reference.p_ned_m, atol=1e-9)
    assert after.phase == mid.phase


def test_variants_and_bad_input() -> None:
    assert Controller.from_plan(FLIGHTS / "square.toml", "pid").variant == "pid"
    assert Controller.from_plan(FLIGHTS / "square.toml", None).variant == "ppc"  # the plan's own
    with pytest.raises(ConfigError, match="variant must be one of"):
        Controller.from_plan(FLIGHTS / "square.toml", "lqr")
    with pytest.raises(ConfigError, match=r"nope\.toml"):
        Controller.from_plan(ROOT / "nope.toml")
    px4 = Controller.from_plan(_short("square", ground_hold_s=0.0), "px4").step(0.0, np.zeros(3), np.zeros(3))
    assert px4.pos_sp_ned_m is not None  # PX4's own controller flies the reference (type_mask 3072)


def test_import_offboard_stays_light() -> None:
    code = "import sys, offboard; assert 'offboard.library' not in sys.modules; offboard.Controller"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
    assert offboard.Controller is Controller
    with pytest.raises(AttributeError):
        _ = offboard.NoSuchThing  # type: ignore[attr-defined]


@pytest.mark.parametrize("name", ["mavsdk_ppc.py", "pymavlink_ppc.py"])
def test_docs_show_the_examples_as_shipped(name: str) -> None:
    """docs/library.md shows each example in full: the file that the tests fly, never a drifted copy."""
    doc = (ROOT / "docs" / "library.md").read_text()
    code = (ROOT / "examples" / name).read_text()
    assert f"```python\n{code}```\n" in doc
