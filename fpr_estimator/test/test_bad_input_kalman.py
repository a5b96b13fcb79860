"""Bad input (issue 9): a stamp from the far past or future must not hang the filter. A node on
wall-clock time that receives simulation-time stamps (or the reverse) used to predict 1e9 s in
5 ms steps; the prediction is now cut at MAX_PREDICTION_S and the time jumps."""

from __future__ import annotations

import time

import numpy as np

from fpr_estimator.kalman import MAX_PREDICTION_S, FilterConfig, FprKalmanFilter
from fpr_model.description import load_description
from fpr_model.model import FprModel


def test_prediction_over_a_huge_time_jump_is_bounded_and_stays_finite():
    model = FprModel(load_description("3dsr"))
    kf = FprKalmanFilter(model, FilterConfig())
    q0 = model.nominal_configuration()
    assert kf.update(0.5, q0).accepted
    t0 = time.perf_counter()
    assert kf.predict_to(1.8e9)  # a wall-clock "now" after a simulation-time stamp
    e = kf.estimate()
    assert time.perf_counter() - t0 < 10.0
    assert e.t_s == 1.8e9 and e.stale
    assert np.all(np.isfinite(e.q)) and np.all(np.isfinite(e.v))
    assert kf.stats.counts["prediction_capped"] == 1
    # a normal step afterwards is integrated as usual
    assert kf.predict_to(1.8e9 + 0.01)
    assert np.all(np.isfinite(kf.estimate().q))


def test_prediction_below_the_cap_is_unchanged():
    model = FprModel(load_description("3dsr"))
    kf = FprKalmanFilter(model, FilterConfig())
    kf.update(0.0, model.nominal_configuration())
    kf.predict_to(MAX_PREDICTION_S * 0.5)
    kf.estimate()
    assert kf.stats.counts["prediction_capped"] == 0


def test_capped_prediction_at_huge_times_does_not_recurse():
    """Where the float spacing exceeds MAX_PREDICTION_S (a garbage stamp ~1.8e16 s), t + cap rounds
    to more than the cap past t: the capped branch once recursed on that until RecursionError
    (seen killing fpr_estimator in the bad-input graph test)."""
    model = FprModel(load_description("3dsr"))
    kf = FprKalmanFilter(model, FilterConfig())
    t0 = 2.0**54 + 4.0  # float spacing 4 s: t0 + 2 rounds (to even) to t0 + 4
    assert ((t0 + MAX_PREDICTION_S) - t0) > MAX_PREDICTION_S  # the rounding this is about
    assert kf.update(t0, model.nominal_configuration()).accepted
    for jump in (100.0, 1e6, 1e9):
        t = kf.t + jump
        assert kf.predict_to(t)
        e = kf.estimate()
        assert e.t_s == t and np.all(np.isfinite(e.q)) and np.all(np.isfinite(e.covariance))
    assert kf.stats.counts["prediction_capped"] == 3
