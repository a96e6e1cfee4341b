"""Issue 12 defect 4: the vehicle's clock stepping back a little or the 32-bit time_boot_ms wrapping is not
a reboot; a real reboot (the clock starting again from 0) still is."""

from __future__ import annotations

import pytest

from offboard.clock import MS_WRAP, VehicleClock


def test_time_boot_ms_wrap_is_unwrapped_with_the_true_step() -> None:
    c = VehicleClock()
    t0 = c.update_ms(MS_WRAP - 40)
    assert t0 == 0.0
    assert c.update_ms(MS_WRAP - 20) == pytest.approx(0.02)
    assert c.update_ms(0) == pytest.approx(0.04)  # 4294967295 -> 0 is one millisecond on
    assert c.update_ms(20) == pytest.approx(0.06)
    assert not c.rebooted and c.wraps == 1 and c.jumps == 0
    assert c.update_ms(MS_WRAP - 1) == pytest.approx(0.06)  # a late stamp from before the wrap: held
    assert c.update_ms(60) == pytest.approx(0.1)
    assert not c.rebooted


def test_small_and_large_steps_back_at_a_high_uptime_are_not_a_reboot() -> None:
    c = VehicleClock()
    c.update_ms(3_600_000)
    assert c.update_ms(3_600_500) == pytest.approx(0.5)
    assert c.update_ms(3_599_900) == pytest.approx(0.5)  # 0.6 s back: jitter, held
    assert c.update_ms(3_590_000) == pytest.approx(0.5)  # 10 s back at 1 h of uptime: a jump
    assert c.update_ms(3_590_020) == pytest.approx(0.52)  # and time goes on from there
    assert not c.rebooted and c.jumps == 1


def test_a_clock_starting_again_from_zero_is_a_reboot() -> None:
    c = VehicleClock()
    c.update_ms(3_600_000)
    c.update_ms(3_600_020)
    assert c.update_ms(4_000) == pytest.approx(0.02)
    assert c.rebooted
