"""The faster disturbance code (issue 13) gives the very same numbers as the straightforward code it
replaced: the sums of every part in order, the paper's d_v with each cosine computed once, the gusts'
held value. Equality is exact (==), not approximate."""

from __future__ import annotations

import math

from sim_bridge.wind import Combined, ConstantWind, Disturbance, Gusts, PaperDisturbance, make_disturbance


def _paper_reference(scale: float, t: float) -> tuple[float, float, float]:
    s, c = math.sin, math.cos
    return (
        scale * (s(4 * t) + c(2 * t) - s(t)),
        scale * (c(4 * t) + s(2 * t) - c(t)),
        scale * (s(3 * t) * c(2 * t) - c(t)),
    )


def _sum_reference(parts: list[Disturbance], t: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    w = [0.0, 0.0, 0.0]
    a = [0.0, 0.0, 0.0]
    for p in parts:
        pw, pa = p.sample(t)
        for i in range(3):
            w[i] += pw[i]
            a[i] += pa[i]
    return tuple(w), tuple(a)


class _Both(Disturbance):
    """A model that gives a wind and an acceleration (Combined must add both halves of it)."""

    def sample(self, t_s: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        return (math.sin(t_s), -0.5, 0.25 * t_s), (0.1 * t_s, math.cos(t_s), -1e-3)


def test_paper_disturbance_is_the_formula() -> None:
    d = PaperDisturbance(scale=0.73, t0_s=0.4)
    for k in range(20000):
        t = k * 0.00137
        wind, acc = d.sample(t)
        assert wind == (0.0, 0.0, 0.0)
        assert acc == ((0.0, 0.0, 0.0) if t < 0.4 else _paper_reference(0.73, t - 0.4))


def test_combined_is_the_sum_of_its_parts_in_order() -> None:
    def parts() -> list[Disturbance]:
        return [
            PaperDisturbance(scale=0.6),
            ConstantWind((1.5, -0.7, 0.1)),
            Gusts(seed=3, sigma_horizontal_mps=0.8, sigma_vertical_mps=0.4),
            _Both(),
        ]

    combined, reference = Combined(parts()), parts()
    for k in range(20000):
        t = (k + 0.5) * 0.002
        assert combined.sample(t) == _sum_reference(reference, t), t
    made = make_disturbance(("paper", "wind", "gusts"), wind_ned_mps=(2.0, 1.0, 0.0), seed=7, paper_scale=0.9)
    again = make_disturbance(
        ("paper", "wind", "gusts"), wind_ned_mps=(2.0, 1.0, 0.0), seed=7, paper_scale=0.9
    )
    assert isinstance(again, Combined)
    for k in range(5000):
        t = (k + 0.5) * 0.002
        assert made.sample(t) == _sum_reference(again.parts, t)


def _gusts_reference(g: Gusts, t_s: float) -> tuple[float, float, float]:
    """Gusts.sample as it was before its held-value shortcut (on the model's own state)."""
    if t_s >= g._t_next:
        n = 0
        while t_s >= g._t_next and n < 1000:
            for i in range(3):
                g._x[i] = g._a[i] * g._x[i] + g._b[i] * g._rng.gauss(0.0, 1.0)
            g._t_next += g._dt
            n += 1
        if t_s >= g._t_next:
            g._t_next = t_s + g._dt
        g._value = (g._x[0], g._x[1], g._x[2])
    return g._value


def test_gusts_are_the_seeded_process_they_were() -> None:
    g = Gusts(seed=11, sigma_horizontal_mps=1.0, sigma_vertical_mps=0.5, update_hz=100.0)
    ref = Gusts(seed=11, sigma_horizontal_mps=1.0, sigma_vertical_mps=0.5, update_hz=100.0)
    times = [k * 0.002 for k in range(5000)] + [10.0 + k * 0.0371 for k in range(500)] + [200.0, 200.001]
    values = [g.sample(t)[0] for t in times]
    assert values == [_gusts_reference(ref, t) for t in times]
    assert len(set(values)) > 1000  # it moves (updated at 100 Hz, held in between)
