"""The feasibility verdict (control/feasibility.py): the disturbance SPEC, the channel classes, and that
more disturbance or a narrower envelope never makes a verdict better."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from offboard.config import load_plan
from offboard.control.feasibility import (
    KEEPABLE,
    MARGINAL,
    MARGINAL_BAND,
    NOT_KEEPABLE,
    FlownDisturbance,
    Verdict,
    parse_flown,
)
from offboard.flight.check import check_plan, plan_verdict, vehicle_model
from offboard.flight.setup import controller_config

FLIGHTS = Path(__file__).resolve().parents[3] / "flights"
ORDER = (KEEPABLE, MARGINAL, NOT_KEEPABLE)


def test_spec_parses_like_demo_and_takes_values() -> None:
    assert parse_flown("none") == FlownDisturbance()
    assert parse_flown("paper") == FlownDisturbance(paper_scale=1.0)
    assert parse_flown("paper,gusts") == FlownDisturbance(paper_scale=1.0, gust_sigma_mps=1.0)
    d = parse_flown("paper=0.5+wind=3,1.5+gusts=0.2")
    assert d == FlownDisturbance(0.5, (3.0, 1.5, 0.0), 0.2)
    assert d.describe() == "paper d_v x0.5 + wind 3.4 m/s + gusts sigma 0.2 m/s"
    for bad, what in (("tornado", "unknown disturbance"), ("paper=x", "not a number"), ("gusts=-1", ">= 0")):
        with pytest.raises(ValueError, match=what):
            parse_flown(bad)


def _verdict(scale: float, wind: float = 0.0, gust: float = 0.0) -> Verdict:
    plan = load_plan(FLIGHTS / "figure8.toml")
    return plan_verdict(
        plan, controller_config(plan), FlownDisturbance(scale, (wind, 0.0, 0.0), gust), vehicle_model(plan)
    )


def test_more_disturbance_never_makes_a_channel_better() -> None:
    prev = None
    for scale in (0.0, 0.5, 1.0, 1.5, 2.0, 3.0):
        v = _verdict(scale, wind=2.0, gust=0.5)
        if prev is not None:
            for a, b in zip(prev.channels, v.channels, strict=True):
                assert b.error_nominal >= a.error_nominal and b.error_ceiling >= a.error_ceiling
                assert ORDER.index(b.verdict) >= ORDER.index(a.verdict), (scale, b)
            assert v.margin <= prev.margin
        prev = v
    assert _verdict(0.0).verdict == KEEPABLE
    assert _verdict(3.0).verdict == NOT_KEEPABLE  # figure-8's +-1 m/s against three times d_v(t)


def test_classes_follow_where_the_barrier_settles() -> None:
    seen = set()
    for scale in (0.5, 1.0, 1.5, 2.0, 2.5):
        for ch in _verdict(scale, gust=1.0).channels:
            assert ch.error_ceiling <= ch.error_nominal + 1e-12  # the barrier only adds gain
            assert ch.error_barrier <= ch.error_nominal + 1e-9
            x = ch.error_barrier / ch.half_width
            want = (
                NOT_KEEPABLE
                if x >= 1.0 + MARGINAL_BAND or ch.cause.startswith("needs")
                else MARGINAL
                if x > 1.0 - MARGINAL_BAND
                else KEEPABLE
            )
            assert ch.verdict == want, ch
            assert math.isclose(ch.margin, 1.0 - x)
            seen.add(ch.verdict)
    assert seen == {KEEPABLE, NOT_KEEPABLE} or seen == {KEEPABLE, MARGINAL, NOT_KEEPABLE}


def test_the_barrier_settles_between_the_nominal_and_the_ceiling_gains() -> None:
    """(F7): with the barrier the position error lies between the loop's alone and at the ceiling."""
    v = _verdict(1.0)
    px = v.channels[0]
    assert px.error_ceiling < px.error_barrier < px.error_nominal


def test_wind_beyond_the_tilt_limit_is_not_keepable() -> None:
    v = _verdict(0.0, wind=25.0)
    assert v.verdict == NOT_KEEPABLE
    assert all("tilt limit" in c.cause for c in v.channels if c.channel in ("px", "vx", "py", "vy"))
    rep = check_plan(load_plan(FLIGHTS / "figure8.toml"), disturbance="wind=25")
    assert any("the tilt limit allows" in w for w in rep.warnings)


def test_the_fixed_point_is_one() -> None:
    """(F7) where the barrier's gain is steep (x near 1): the errors at the gains of the returned point
    are the point itself (an oscillating iteration returned a margin 0.17 off here)."""
    from offboard.control.feasibility import AxisGains, axis_errors, barrier_errors, barrier_gain
    from offboard.flight.check import axis_ceiling, axis_loop_of

    plan = load_plan(FLIGHTS / "figure8.toml")
    cfg = controller_config(plan)
    veh = vehicle_model(plan)
    c = axis_ceiling(cfg, 0)
    g = AxisGains(axis_loop_of(cfg, 0), cfg.k_p[0], cfg.k_v[0], c.gmax_a, c.gmax_b, 0.25, 0.25)
    hw = (0.25, 0.5)
    prev = 0.0
    for scale in (0.7, 1.0, 1.2):
        d = FlownDisturbance(scale, (3.0, 1.0, 0.0), 0.5)
        e = barrier_errors(g, 0, d, veh, 800, hw)
        x = (e[0] / hw[0], e[1] / hw[1])
        g_p, g_v = (
            barrier_gain(k, 0.25, xi, gm) for k, xi, gm in ((g.k_p, x[0], g.gmax_p), (g.k_v, x[1], g.gmax_v))
        )
        again = axis_errors(g.loop, g_p, g_v, 0, d, veh, 800)
        assert again[0] / hw[0] == pytest.approx(x[0], abs=0.01) and again[1] / hw[1] == pytest.approx(
            x[1], abs=0.01
        )
        assert x[1] >= prev  # more disturbance, nearer the bound
        prev = x[1]
