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
from offboard.control import StepOutput, make_position_controller
from offboard.errors import ConfigError
from tests.helpers.paths import FLIGHTS, ROOT

DT_S = 0.02
INPUTS: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # id(step) -> the (p, v) it was given


def _short(name: str, **plan_kw: float):
    plan = load_plan(FLIGHTS / f"{name}.toml")
    kw = {"takeoff_duration_s": 3.0, "settle_s": 0.5, **plan_kw}
    return dataclasses.replace(plan, plan=dataclasses.replace(plan.plan, **kw))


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
        v = v + DT_S * (out.accel_sp_ned_mps2 + push)
        p = p + DT_S * v
        t += DT_S
    return outs


def test_the_phases_follow_the_plans_schedule_and_the_square_is_tracked() -> None:
    plan = _short("square")
    ctl = Controller.from_plan(plan)
    assert ctl.variant == "ppc" and ctl.phase == "takeoff" and not ctl.started
    outs = _fly_point_mass(ctl, [4.0, -3.0, 0.0])
    t0 = outs[0].t_s
    first = {}
    for o in outs:
        first.setdefault(o.phase, o.t_s - t0)
    assert list(first) == ["takeoff", "settle", "track", "done"]
    assert first["settle"] == pytest.approx(3.0, abs=DT_S)
    assert first["track"] == pytest.approx(3.5, abs=DT_S)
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


def test_steps_are_the_controllers_own_with_the_runners_recipe() -> None:
    """The facade is the recipe a user would copy from the runner, exactly: reset at the first step, the
    envelope restarted at takeoff + settle, the trajectory's clock from there, the velocity filter."""
    plan = _short("square")
    ctl = Controller.from_plan(plan)
    raw = make_position_controller(ctl.config)
    from offboard.control.velocity import VelocityConsistency

    vc = VelocityConsistency(ctl.config.velocity_consistency_tau_s)
    outs = _fly_point_mass(ctl, [1.0, 2.0, 0.0])
    refs = ctl.references
    assert refs is not None
    t0 = outs[0].t_s
    for i, o in enumerate(outs):
        p, v_reported = INPUTS[id(o)]
        if i == 0:
            raw.reset(o.t_s, p, np.zeros(3), refs.takeoff.sample(0.0))
        since = o.t_s - t0
        if o.phase == "track" and outs[i - 1].phase == "settle":
            raw.restart_envelope(o.t_s)
            t_track = o.t_s
        ref = refs.takeoff.sample(since) if since < 3.5 else refs.track.sample(o.t_s - t_track)
        assert np.array_equal(ref.p_ned_m, o.reference.p_ned_m)
        y = raw.step(o.t_s, p, vc.update(o.t_s, p, v_reported), ref)
        assert np.array_equal(y.accel_sp_ned_mps2, o.accel_sp_ned_mps2), (i, o.phase)
        assert np.array_equal(y.upper, o.upper)


def test_outputs_are_copies_and_a_step_output() -> None:
    ctl = Controller.from_plan(FLIGHTS / "hover.toml")
    a = ctl.step(1.0, np.zeros(3), np.zeros(3))
    kept = a.accel_sp_ned_mps2.copy(), a.e_p_m.copy()
    b = ctl.step(1.02, np.array([0.1, 0.0, 0.0]), np.zeros(3))
    assert isinstance(a, StepOutput) and isinstance(a, ControllerStep)
    assert np.array_equal(a.accel_sp_ned_mps2, kept[0]) and np.array_equal(a.e_p_m, kept[1])
    assert not np.array_equal(a.e_p_m, b.e_p_m)
    assert a.phase == "takeoff" and a.t_s == 1.0 and a.reference is not None


def test_non_finite_input_holds_the_setpoint_as_contract_2_says() -> None:
    ctl = Controller.from_plan(FLIGHTS / "hover.toml")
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
    px4 = Controller.from_plan(FLIGHTS / "square.toml", "px4").step(0.0, np.zeros(3), np.zeros(3))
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
