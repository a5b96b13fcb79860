"""The fast filter (lazy prediction, ABA acceleration, structured covariance algebra) equals the
filter as first written (kalman_reference.py: filterpy predict/update, evaluate() per step,
eager prediction) on the same flights: MOCAP on time, one step late, several steps late, with
outliers (rejections restore the state), drops and a dropout; model-based (kinematic and
numerical F) and constant-velocity. Tolerances are rounding-level, far below the noise."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from fpr_estimator import model_plant as mp
from fpr_estimator.kalman import FilterConfig, FprKalmanFilter
from fpr_model.description import load_description
from fpr_model.model import FprModel

_spec = importlib.util.spec_from_file_location(
    "fpr_estimator_kalman_reference", Path(__file__).with_name("kalman_reference.py")
)
ref = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = ref  # dataclasses look their module up
_spec.loader.exec_module(ref)

DESC = load_description("3dsr")
MODEL = FprModel(DESC)
HEAVY = FprModel(mp.perturbed_description(DESC, 1.1))


def _ref_config(cfg: FilterConfig):
    """The reference's config with every parameter of `cfg` (the defaults moved on since)."""
    names = {f.name for f in dataclasses.fields(ref.FilterConfig)}
    return ref.FilterConfig(**{k: v for k, v in dataclasses.asdict(cfg).items() if k in names})


def _compare(profile, duration, cfg_kw=None, *, rate_hz=200.0, force_map_tolerance=0.0):
    cfg_kw = cfg_kw or {}
    plant = mp.ModelPlant(HEAVY, MODEL, mp.sinusoid_reference(MODEL), seed=3)
    # the reference has no input lag: the forces are applied as commanded in both
    fast = FprKalmanFilter(MODEL, FilterConfig(**{"input_lag_s": 0.0, **cfg_kw}))
    # the reference evaluates the force-shaped noise's G every step
    fast.force_map_tolerance = force_map_tolerance
    slow = ref.FprKalmanFilter(MODEL, _ref_config(fast.cfg))
    verdicts = {"fast": [], "ref": []}

    def record(name, m, res):
        verdicts[name].append((m.stamp_s, res.accepted, res.reason))

    prof = dataclasses.replace(profile, rate_hz=rate_hz)
    tr = mp.fly(plant, {"fast": fast, "ref": slow}, prof, duration, on_measurement=record)
    a, b = tr["fast"], tr["ref"]
    assert verdicts["fast"] == verdicts["ref"]
    assert len(a.t) == len(b.t) > 0
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.stale, b.stale)
    np.testing.assert_allclose(a.q_err, b.q_err, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.v_err, b.v_err, rtol=0, atol=1e-8)
    np.testing.assert_allclose(a.pos_var, b.pos_var, rtol=1e-7, atol=0)
    np.testing.assert_allclose(fast.P, slow.P, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(fast.disturbance, slow.disturbance, rtol=0, atol=1e-7)
    assert fast.stats.counts == slow.stats.counts
    assert fast.stats.accepted == slow.stats.accepted
    return fast, verdicts["fast"]


def test_equal_to_reference_one_step_late():
    """The lockstep flight's case: 5 ms latency at 200 Hz, 1 % drops, 10 % mass error."""
    kf, v = _compare(mp.PAPER_LIKE, 3.0)
    assert sum(ok for _, ok, _ in v) > 500


def test_equal_to_reference_on_time_and_at_100_hz():
    _compare(mp.IDEAL, 2.0)
    _compare(mp.PAPER_LIKE, 2.0, rate_hz=100.0)


def test_equal_to_reference_several_steps_late_with_outliers_and_dropout():
    prof = dataclasses.replace(
        mp.PAPER_LIKE,
        latency_s=0.02,
        outlier_probability=0.05,
        outlier_m=0.05,
        dropout=(1.0, 1.3),
    )
    _, v = _compare(prof, 2.5)
    assert any(reason == "outlier" for _, _, reason in v)


def test_equal_to_reference_with_the_force_shaped_disturbance():
    """disturbance_force_density: the reference adds M^-1 J^T J M^-T (inverse, not a solve) to
    its dense Q every step; alone and beside the isotropic walk."""
    _compare(
        mp.PAPER_LIKE,
        2.0,
        {"disturbance_density": 0.0, "disturbance_force_density": 0.5, "accel_density_joint": 0.05},
    )
    _compare(mp.PAPER_LIKE, 1.0, {"disturbance_force_density": 0.3})


def test_force_map_reuse_stays_at_the_reference_within_a_fraction_of_the_noise():
    """The default reuse of G G^T (force_map_tolerance) against the reference's G every step:
    estimates within 2e-5 m / 1e-3 (m|rad)/s of it, against MOCAP noise of 1e-3 m and velocity
    errors of ~1e-2; the verdicts equal."""
    plant = mp.ModelPlant(HEAVY, MODEL, mp.sinusoid_reference(MODEL), seed=3)
    cfg = FilterConfig(input_lag_s=0.0, disturbance_density=0.0, disturbance_force_density=0.5)
    fast = FprKalmanFilter(MODEL, cfg)
    assert fast.force_map_tolerance > 0.0
    slow = ref.FprKalmanFilter(MODEL, _ref_config(cfg))
    tr = mp.fly(plant, {"fast": fast, "ref": slow}, mp.PAPER_LIKE, 2.0)
    a, b = tr["fast"], tr["ref"]
    np.testing.assert_allclose(a.q_err, b.q_err, rtol=0, atol=2e-5)
    np.testing.assert_allclose(a.v_err, b.v_err, rtol=0, atol=1e-3)
    assert np.abs(a.v_err - b.v_err).max() > 0.0  # it did reuse G somewhere
    assert fast.stats.counts == slow.stats.counts


def test_equal_to_reference_numerical_transition_and_constant_velocity():
    _compare(mp.PAPER_LIKE, 1.0, {"transition": "numerical"})
    _compare(mp.PAPER_LIKE, 1.5, {"model_based": False})


def test_prediction_is_lazy_but_reads_are_current():
    """predict_to records the target: t reports it, q/v/estimate() run the prediction, with the
    snapshots an eager prediction makes (a late measurement rewinds to them)."""
    q0 = MODEL.nominal_configuration()
    f = MODEL.hover_forces(q0) * 1.02  # climbs
    a = FprKalmanFilter(MODEL)
    b = ref.FprKalmanFilter(MODEL, _ref_config(a.cfg))
    for kf in (a, b):
        kf.set_input(0.0, f)
        kf.update(0.0, q0)
        kf.predict_to(0.005)
        kf.predict_to(0.012)
    assert a.t == pytest.approx(0.012) and a._pending == [0.005, 0.012]
    np.testing.assert_allclose(a.v, b.v, rtol=0, atol=1e-14)
    assert a.v[2] > 0.0 and not a._pending
    q1 = MODEL.integrate(q0, np.r_[0.0, 0.0, 0.001, np.zeros(6)], 1.0)
    for kf in (a, b):
        kf.predict_to(0.02)
        assert kf.update(0.008, q1).accepted  # between the snapshots at 0.005 and 0.012
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-13)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-9, atol=1e-15)
    assert [s.t for s in a._history] == pytest.approx([s.t for s in b._history])
    e = a.estimate()
    assert e.t_s == pytest.approx(0.02) and math.isfinite(e.covariance.sum())


def _lag_one_step(stamp_offset_s: float) -> tuple[FprKalmanFilter, int]:
    """50 ticks of the lockstep pattern: predict to the tick, fuse the previous tick's sample."""
    kf = FprKalmanFilter(MODEL)
    steps = 0
    step = kf._step

    def counting(dt):
        nonlocal steps
        steps += 1
        step(dt)

    kf._step = counting
    q0 = MODEL.nominal_configuration()
    f = MODEL.hover_forces(q0)
    kf.set_input(0.0, f)
    kf.update(0.0, q0)
    rng = np.random.default_rng(4)
    kf.predict_to(0.005)
    kf.estimate()
    steps = 0
    for k in range(2, 52):
        t = 0.005 * k
        kf.predict_to(t)
        dq = np.r_[rng.normal(0, 1e-3, 3), rng.normal(0, 0.005, 6)]
        assert kf.update(t - 0.005 + stamp_offset_s, MODEL.integrate(q0, dq, 1.0)).accepted
        kf.estimate()
        kf.set_input(t, f * (1.0 + 0.01 * math.sin(k)))
    return kf, steps


def test_one_step_late_costs_one_prediction_step_whatever_the_stamp_rounding():
    """A stamp that differs from the state's time by rounding (float seconds of nanosecond
    stamps) is fused at that time: no rewind to the step before, the same result."""
    exact, n_exact = _lag_one_step(0.0)
    early, n_early = _lag_one_step(-3e-15)
    late, n_late = _lag_one_step(+3e-15)
    assert n_exact == n_early == n_late == 50
    for kf in (early, late):
        np.testing.assert_allclose(kf.q, exact.q, rtol=0, atol=1e-13)
        np.testing.assert_allclose(kf.v, exact.v, rtol=0, atol=1e-12)
        np.testing.assert_allclose(kf.P, exact.P, rtol=1e-12, atol=0)


def test_innovation_mean_folded_when_read_equals_the_mean_at_each_update():
    """stats.innovation_ms, folded from the kept innovations when read (or when _FOLD_AT have
    gathered), is bit for bit the exponential mean updated at every accepted measurement."""
    rng = np.random.default_rng(5)
    kf = FprKalmanFilter(MODEL, FilterConfig())
    kf.stats._FOLD_AT = 7  # folds inside the run too, not only on the reads
    q0 = MODEL.nominal_configuration()
    a, want, reads = 0.01, None, 0
    for k in range(60):
        q = MODEL.integrate(q0, rng.normal(0.0, 1e-3, MODEL.n_q), 1.0)
        kf.predict_to(0.005 * k)
        res = kf.update(0.005 * k, q)
        assert res.accepted
        if res.reason != "initialized":
            y2 = res.innovation * res.innovation
            want = y2 if want is None else (1 - a) * want + a * y2
        if k % 11 == 10:
            np.testing.assert_array_equal(kf.stats.innovation_ms, want)
            reads += 1
    np.testing.assert_array_equal(kf.stats.innovation_ms, want)
    np.testing.assert_array_equal(kf.stats.innovation_rms, np.sqrt(want))
    assert reads == 5 and not kf.stats._innovations
