"""The relay's clock offset estimate from command stamps (fpr_mavlink_bridge.clock_offset)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpr_mavlink_bridge.clock_offset import ClockOffsetEstimator, arm_refusal


def test_the_smallest_delay_gives_the_offset_within_it():
    rng = np.random.default_rng(3)
    est = ClockOffsetEstimator(window_s=5.0)
    offset_s = -0.0375  # the relay's clock behind the central computer's
    for i in range(1000):  # 200 Hz for 5 s, delays 1-20 ms (Wi-Fi)
        stamp = 1000.0 + i * 0.005
        est.add(stamp, stamp + offset_s + rng.uniform(0.001, 0.020))
    assert est.offset_s(1005.0) == pytest.approx(offset_s + 0.001, abs=2e-4)


def test_old_samples_leave_the_window_and_unstamped_commands_are_no_samples():
    est = ClockOffsetEstimator(window_s=1.0)
    assert math.isnan(est.offset_s(10.0))
    est.add(9.0, 10.0)  # offset 1 s
    est.add(0.0, 10.1)  # unstamped
    est.add(math.nan, 10.1)
    assert est.offset_s(10.5) == pytest.approx(1.0)
    assert math.isnan(est.offset_s(11.5))
    with pytest.raises(ValueError, match="window_s"):
        ClockOffsetEstimator(window_s=0.0)


def test_arm_refusal_names_the_offset_and_the_limit():
    assert arm_refusal(0.003, 0.05) is None
    assert arm_refusal(math.nan, 0.0) is None  # check off (simulated-time stamps)
    assert "unknown" in arm_refusal(math.nan, 0.05)
    why = arm_refusal(-0.2, 0.05)
    assert "-200.0 ms" in why and "max_clock_offset_s = 50.0 ms" in why
