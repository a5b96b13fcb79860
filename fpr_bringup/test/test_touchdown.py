"""The director's touchdown test: at rest, long enough, and near the ground."""

from __future__ import annotations

import math
import random

import pytest

from fpr_bringup.touchdown import TouchdownDetector, mean_offset_m


def _det() -> TouchdownDetector:
    # the director's defaults: 0.05 m/s over 0.5 s (2.5 cm), bring-up height 0.1 m + 0.2
    return TouchdownDetector(speed_max_m_s=0.05, hold_s=0.5, z_max_m=0.3)


def _fly(det: TouchdownDetector, samples):
    """samples: (t, z) or (t, (x, y, z)); the first time the detector said touchdown, or None."""
    for t, p in samples:
        if det.update(t, p if isinstance(p, tuple) else (0.0, 0.0, p)):
            return t
    return None


def test_at_rest_on_the_ground_for_the_hold_time_is_a_touchdown():
    # descending at 0.3 m/s, then at rest at 0.12 m from t = 2.0
    samples = [(0.1 * k, 0.8 - 0.03 * k) for k in range(20)]
    samples += [(2.0 + 0.1 * k, 0.12) for k in range(10)]
    assert math.isclose(_fly(_det(), samples), 2.5)


def test_measurement_noise_at_rest_is_rest_but_a_slow_descent_is_not():
    rng = random.Random(3)
    # 200 Hz estimates on the ground with 1 mm noise (the paper profile's MOCAP): at rest
    noisy = [
        (k * 0.005, (rng.gauss(0, 1e-3), rng.gauss(0, 1e-3), 0.12 + rng.gauss(0, 1e-3)))
        for k in range(200)
    ]
    t = _fly(_det(), noisy)
    assert t is not None and 0.5 <= t < 0.52
    # descending at 0.1 m/s (twice the limit) below z_max: never at rest
    assert _fly(_det(), [(k * 0.005, 0.29 - 0.1 * k * 0.005) for k in range(200)]) is None
    # sliding sideways at 0.1 m/s on the ground: not at rest either
    slide = [(k * 0.005, (0.1 * k * 0.005, 0.0, 0.12)) for k in range(200)]
    assert _fly(_det(), slide) is None


def test_the_apex_of_a_climb_is_not_the_ground():
    det = _det()
    # at rest for 2 s, 3.4 m up (the case that once disarmed the drones in the air)
    assert _fly(det, [(0.1 * k, 3.4) for k in range(20)]) is None
    # then down: the hold counts from reaching the ground, not from the apex
    assert math.isclose(_fly(det, [(2.0 + 0.1 * k, 0.1) for k in range(10)]), 2.5)


def test_motion_a_missing_state_or_nan_restart_the_hold():
    det = _det()
    assert not det.update(0.0, (0.0, 0.0, 0.1))
    assert not det.update(0.4, (0.0, 0.0, 0.1))
    assert not det.update(0.45, (0.0, 0.0, 0.15))  # a bounce: 5 cm > 2.5 cm
    assert not det.update(0.5, (0.0, 0.0, 0.1))
    assert not det.update(0.9, None)  # no fresh state
    assert not det.update(1.0, (0.0, 0.0, 0.1))
    assert not det.update(1.2, (math.nan, 0.0, 0.1))  # NaN is not at rest
    assert not det.update(1.3, (0.0, 0.0, math.nan))
    assert not det.update(1.4, (0.0, 0.0, 0.1))
    assert not det.update(1.8, (0.0, 0.0, 0.11))  # within 2.5 cm: still the same rest
    assert det.update(1.9, (0.0, 0.0, 0.1))


def test_mean_offset_of_the_drones_from_their_bring_up_positions():
    ref = {0: (1.0, 0.0, 0.8), 1: (-0.5, 0.9, 0.8), 2: (-0.5, -0.9, 0.8)}
    now = {0: (1.1, 0.0, 0.2), 1: (-0.4, 0.9, 0.3), 2: (-0.5, -0.8, 0.1)}
    off = mean_offset_m(now, ref)
    assert off is not None
    assert off == pytest.approx((0.2 / 3, 0.1 / 3, -1.8 / 3))
    # a drone missing from either side, or with a NaN coordinate, is left out
    now_missing = {0: now[0], 1: (math.nan, 0.9, 0.3), 3: (0.0, 0.0, 0.0)}
    assert mean_offset_m(now_missing, ref) == pytest.approx((0.1, 0.0, -0.6))
    assert mean_offset_m({1: (math.nan, 0.0, 0.0)}, ref) is None
    assert mean_offset_m({}, ref) is None


def test_drones_coming_to_rest_below_their_bring_up_height_is_a_touchdown():
    # the detector on drone offsets, z_max the margin: descending at 0.7 m/s, then on the ground
    d = TouchdownDetector(speed_max_m_s=0.05, hold_s=0.5, z_max_m=0.2)
    ref = {0: (1.0, 0.0, 0.8), 1: (-0.5, 0.9, 0.8)}
    t, z, seen = 0.0, 1.5, None
    while t < 5.0 and seen is None:
        z = max(0.3, z - 0.7 * 0.02)
        off = mean_offset_m({i: (p[0], p[1], z) for i, p in ref.items()}, ref)
        if d.update(t, off):
            seen = t
        t += 0.02
    # down at 0.3 m (offset -0.5) after (1.5 - 0.3) / 0.7 = 1.71 s, then the 0.5 s hold
    assert seen == pytest.approx(1.71 + 0.5, abs=0.05)
