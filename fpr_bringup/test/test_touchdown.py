"""The director's touchdown test: at rest, long enough, and near the ground."""

from __future__ import annotations

import math

from fpr_bringup.touchdown import TouchdownDetector


def _fly(det: TouchdownDetector, samples):
    """samples: (t, z, speed); returns the first time the detector said touchdown, or None."""
    for t, z, v in samples:
        if det.update(t, z, v):
            return t
    return None


def test_at_rest_on_the_ground_for_the_hold_time_is_a_touchdown():
    det = TouchdownDetector(speed_max_m_s=0.05, hold_s=0.5, z_max_m=0.3)
    # descending at 0.3 m/s, then at rest at 0.12 m from t = 2.0
    samples = [(0.1 * k, 0.8 - 0.03 * k, 0.3) for k in range(20)]
    samples += [(2.0 + 0.1 * k, 0.12, 0.01) for k in range(10)]
    assert math.isclose(_fly(det, samples), 2.5)


def test_the_apex_of_a_climb_is_not_the_ground():
    det = TouchdownDetector(speed_max_m_s=0.05, hold_s=0.5, z_max_m=0.3)
    # at rest for 2 s, 3.4 m up (the case that once disarmed the drones in the air)
    assert _fly(det, [(0.1 * k, 3.4, 0.0) for k in range(20)]) is None
    # then down: the hold counts from reaching the ground, not from the apex
    assert math.isclose(_fly(det, [(2.0 + 0.1 * k, 0.1, 0.0) for k in range(10)]), 2.5)


def test_motion_a_missing_state_or_nan_restart_the_hold():
    det = TouchdownDetector(speed_max_m_s=0.05, hold_s=0.5, z_max_m=0.3)
    assert not det.update(0.0, 0.1, 0.0)
    assert not det.update(0.4, 0.1, 0.0)
    assert not det.update(0.45, 0.1, 0.2)  # a bounce
    assert not det.update(0.5, 0.1, 0.0)
    assert not det.update(0.9, None, None)  # no fresh state
    assert not det.update(1.0, 0.1, 0.0)
    assert not det.update(1.2, 0.1, math.nan)  # NaN speed is not at rest
    assert not det.update(1.3, math.nan, 0.0)  # nor a NaN height
    assert not det.update(1.4, 0.1, 0.0)
    assert det.update(1.9, 0.1, 0.0)
