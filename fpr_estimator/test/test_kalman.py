"""The dynamic-model Kalman filter on simulated noisy MOCAP, with fpr_model's forward dynamics as
the plant (model_plant.py): 1 mm / 0.5 deg noise at 100 and 200 Hz, ideal and paper-like
(5 ms latency, 1 % drops, plant masses 10 % above the filter's), dropout, outliers, bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fpr_estimator import model_plant as mp
from fpr_estimator.kalman import FilterConfig, FprKalmanFilter, drone_forces_from_commands
from fpr_model import quaternion as quat
from fpr_model.description import load_description
from fpr_model.model import FprModel

DESC = load_description("3dsr")
MODEL = FprModel(DESC)
HEAVY = FprModel(mp.perturbed_description(DESC, 1.1))

# RMS limits: below the measurement's own error for the configuration (position: the rms norm of
# 1 mm per axis is sqrt(3) mm; rotation and joints: stricter, 0.5 deg for the rotation's norm and
# per joint, whose measurement noise is 0.7 deg); for the velocity, small next to what the D term
# (K_d = 5) acts on: 2 cm/s gives 0.1 m/s^2 of acceleration command.
LIMITS = {
    "position_m": math.sqrt(3.0) * 1e-3,
    "rotation_rad": math.radians(0.5),
    "joint_rad": math.radians(0.5),
    "linear_velocity_m_s": 0.02,
    "angular_velocity_rad_s": 0.08,
    "joint_velocity_rad_s": 0.06,
}


def plant_config(**kw) -> FilterConfig:
    """The defaults for the model plant, which applies the commanded forces at once (no drone
    attitude loop behind them): input_lag_s 0."""
    return FilterConfig(input_lag_s=0.0, **kw)


def _flight(profile, rate_hz, *, heavy, duration=6.0, seed=1, cfg=None, **kw):
    plant = mp.ModelPlant(HEAVY if heavy else MODEL, MODEL, mp.sinusoid_reference(MODEL), seed=seed)
    kf = FprKalmanFilter(MODEL, cfg or plant_config())
    tr = mp.fly(plant, {"kf": kf}, dataclasses.replace(profile, rate_hz=rate_hz), duration, **kw)
    return kf, tr["kf"]


def test_perturbed_description_scales_masses():
    assert HEAVY.description.platform.mass_kg == pytest.approx(1.1 * DESC.platform.mass_kg)
    assert HEAVY.drone_masses_kg == pytest.approx(1.1 * MODEL.drone_masses_kg)
    # the hover forces differ: the filter's model is wrong for the plant by 10 %
    q = MODEL.nominal_configuration()
    assert np.linalg.norm(HEAVY.hover_forces(q)) == pytest.approx(
        1.1 * np.linalg.norm(MODEL.hover_forces(q)), rel=1e-6
    )


@pytest.mark.parametrize("rate_hz", [100.0, 200.0])
@pytest.mark.parametrize("profile", ["ideal", "paper"])
def test_tracking_accuracy(rate_hz, profile):
    prof = mp.IDEAL if profile == "ideal" else mp.PAPER_LIKE
    kf, tr = _flight(prof, rate_hz, heavy=profile == "paper")
    rms = tr.rms(t0=1.0)
    for k, lim in LIMITS.items():
        assert rms[k] < lim, (k, rms[k], lim)
    assert not tr.stale[tr.t > 0.5].any()
    assert kf.stats.counts["outlier"] <= 2
    # with the heavier plant, the disturbance state has taken up the missing weight (-z)
    if profile == "paper":
        assert kf.disturbance[2] < -0.5
    # the estimate carries b (the controller may cancel it), a copy
    e = kf.estimate()
    np.testing.assert_array_equal(e.disturbance, kf.disturbance)
    e.disturbance[:] = 99.0
    assert not np.any(kf.disturbance == 99.0)


def test_estimate_without_disturbance_state_has_empty_b():
    kf = FprKalmanFilter(MODEL, plant_config(model_based=False))
    assert kf.estimate().disturbance.shape == (0,)
    kf = FprKalmanFilter(
        MODEL, plant_config(disturbance_density=0.0, disturbance_force_density=0.0)
    )
    assert kf.estimate().disturbance.shape == (0,)


def test_model_beats_constant_velocity_on_velocity():
    """Same data, two filters: the model-based velocity error is well below the CV filter's."""
    plant = mp.ModelPlant(HEAVY, MODEL, mp.sinusoid_reference(MODEL), seed=2)
    filters = {
        "model": FprKalmanFilter(MODEL, plant_config()),
        "cv": FprKalmanFilter(MODEL, plant_config(model_based=False)),
    }
    tr = mp.fly(plant, filters, mp.PAPER_LIKE, 5.0)
    m, c = tr["model"].rms(), tr["cv"].rms()
    assert m["linear_velocity_m_s"] < 0.5 * c["linear_velocity_m_s"]
    assert m["angular_velocity_rad_s"] < 0.5 * c["angular_velocity_rad_s"]


def test_dropout_is_bridged_and_recovered():
    prof = dataclasses.replace(mp.PAPER_LIKE, dropout=(3.0, 3.5))
    kf, tr = _flight(prof, 200.0, heavy=True, duration=4.5)
    t = tr.t
    during = (t > 3.0 + 0.1 + 0.01) & (t < 3.5)
    assert tr.stale[during].all(), "stale flag after stale_after_s without measurements"
    assert not tr.stale[(t > 1.0) & (t < 3.0)].any()
    var = tr.pos_var[(t >= 3.0) & (t < 3.5)]
    assert np.all(np.diff(var) > 0), "covariance grows while predicting through the dropout"
    pos_err = np.linalg.norm(tr.q_err[:, 0:3], axis=1)
    # the model carries it over 0.5 s (the 10 % mass error not fully taken up by b: ~2 cm)
    assert pos_err[(t >= 3.0) & (t < 3.505)].max() < 0.04
    after = t > 3.7
    assert not tr.stale[after].any()
    assert pos_err[after].max() < 3e-3
    assert np.sqrt(np.mean(np.sum(tr.v_err[after, 0:3] ** 2, axis=1))) < 0.03


def test_outliers_are_rejected():
    prof = dataclasses.replace(mp.PAPER_LIKE, outlier_probability=0.03, outlier_m=0.05)
    verdicts = {"outlier_rejected": 0, "outlier_accepted": 0, "good_rejected": 0, "good": 0}

    def record(_name, m, res):
        if m.outlier:
            verdicts["outlier_accepted" if res.accepted else "outlier_rejected"] += 1
        else:
            verdicts["good"] += 1
            verdicts["good_rejected"] += 0 if res.accepted else 1

    kf, tr = _flight(prof, 200.0, heavy=True, on_measurement=record)
    assert verdicts["outlier_rejected"] >= 20
    assert verdicts["outlier_accepted"] == 0
    assert verdicts["good_rejected"] <= 0.01 * verdicts["good"]
    assert kf.stats.counts["outlier"] == verdicts["outlier_rejected"] + verdicts["good_rejected"]
    rms = tr.rms(t0=1.0)
    assert rms["position_m"] < LIMITS["position_m"]
    assert rms["linear_velocity_m_s"] < LIMITS["linear_velocity_m_s"]


def _running_filter() -> FprKalmanFilter:
    kf = FprKalmanFilter(MODEL)
    q = MODEL.nominal_configuration()
    f = MODEL.hover_forces(q)
    for k in range(50):
        t = 0.005 * k
        kf.set_input(t, f)
        kf.predict_to(t)
        assert kf.update(t, q).accepted
    return kf


def _finite(kf: FprKalmanFilter) -> bool:
    e = kf.estimate()
    return bool(
        np.all(np.isfinite(e.q)) and np.all(np.isfinite(e.v)) and np.all(np.isfinite(e.covariance))
    )


def test_a_repeated_covariance_is_checked_again_when_it_changes():
    """_checked reuses the last accepted R when the next one has the same bytes (fpr_mocap's R
    is the same until its fit re-linearises): the result equals a fresh filter's, and an R
    changed in place to an indefinite or a NaN one is checked again and refused."""
    q = MODEL.nominal_configuration()
    R = np.diag(np.full(9, 1e-6))
    R[0, 1] = R[1, 0] = 2e-7
    a, b = FprKalmanFilter(MODEL, FilterConfig()), FprKalmanFilter(MODEL, FilterConfig())
    for k in range(5):
        t = 0.005 * k
        for kf in (a, b):
            kf.predict_to(t)
        assert a.update(t, q, R).accepted  # the same array every time: reused from the 2nd
        b._covariance.forget()  # b checks every R afresh
        assert b.update(t, q, R.copy()).accepted
        assert a._covariance.key is not None
        assert np.array_equal(a.v, b.v) and np.array_equal(a.P, b.P)
    R[0, 0] = -1.0  # in place: the same object, other bytes
    assert a.update(0.025, q, R).reason == "bad_covariance"
    R[0, 0] = math.nan
    assert a.update(0.025, q, R).reason == "bad_covariance"
    assert a.stats.counts["bad_covariance"] == 2


def test_bad_input_leaves_state_finite_and_flags_it():
    kf = _running_filter()
    t = kf.t
    q = MODEL.nominal_configuration()
    bad = q.copy()
    bad[0] = math.nan
    assert kf.update(t + 0.005, bad).reason == "nan"
    bad = q.copy()
    bad[3:7] = [0.0, 0.0, 0.3, 0.5]
    assert kf.update(t + 0.005, bad).reason == "non_unit_quaternion"
    assert kf.update(t - 0.5, q).reason == "out_of_order"
    assert kf.update(t, q).reason == "duplicate"
    assert not kf.predict_to(t - 0.1)
    assert not kf.set_input(t, np.full(9, math.nan))
    assert kf.update(t + 0.005, q, R=np.full((9, 9), math.nan)).reason == "bad_covariance"
    assert _finite(kf)
    c = kf.stats.counts
    assert c["nan"] == 1 and c["non_unit_quaternion"] == 1 and c["out_of_order"] == 1
    assert c["duplicate"] == 1 and c["time_backwards"] == 1 and c["bad_input"] == 1
    # the filter carries on
    assert kf.predict_to(t + 0.01)
    assert kf.update(t + 0.01, q).accepted
    assert _finite(kf)
    # and goes stale when nothing good arrives
    kf.predict_to(t + 0.01 + kf.cfg.stale_after_s + 0.01)
    assert kf.estimate().stale and _finite(kf)


@pytest.mark.parametrize("force_n", [1.0e6, 1.0e300])
def test_a_runaway_prediction_is_counted_and_restarts_at_the_next_measurement(force_n):
    """Finite but absurd drone forces and no measurement to hold them: the prediction runs away
    (1e300 N overflowed the velocity to inf, and the node died of a math domain error in the
    exponential map). Now it is counted, the estimate stays finite and stale at the last finite
    configuration, at rest, and the next measurement starts the filter again."""
    kf = _running_filter()
    t = kf.t
    q = MODEL.nominal_configuration()
    assert kf.set_input(t, np.full(3 * MODEL.n, force_n))
    assert kf.predict_to(t + 1.0)
    e = kf.estimate()
    assert kf.stats.counts["diverged"] == 1
    assert not kf.initialized and e.stale
    assert np.all(np.isfinite(e.q)) and np.all(e.v == 0.0) and np.all(np.isfinite(e.covariance))
    assert not kf.predict_to(t + 2.0)  # nothing to predict until a measurement comes
    assert kf.update(t + 1.0, q).reason == "initialized"
    assert kf.set_input(t + 1.0, np.zeros(3 * MODEL.n))
    assert kf.predict_to(t + 1.01) and _finite(kf) and not kf.estimate().stale


def test_late_measurement_is_fused_at_its_stamp():
    """A measurement that arrives 20 ms late moves the estimate as if it had come on time."""
    q0 = MODEL.nominal_configuration()
    f = MODEL.hover_forces(q0)
    a, b = FprKalmanFilter(MODEL), FprKalmanFilter(MODEL)
    for kf in (a, b):
        kf.set_input(0.0, f)
        kf.update(0.0, q0)
    q1 = MODEL.integrate(q0, np.r_[0.002, 0, 0, np.zeros(6)], 1.0)
    a.predict_to(0.01)
    a.update(0.01, q1)
    a.predict_to(0.03)
    b.predict_to(0.03)
    b.update(0.01, q1)
    assert b.t == pytest.approx(0.03)
    np.testing.assert_allclose(a.q, b.q, atol=1e-12)
    np.testing.assert_allclose(a.v, b.v, atol=1e-10)
    assert b.update(0.01 - b.cfg.history_s - 0.5, q1).reason == "out_of_order"


def test_forces_from_commands():
    h = quat.rpy_to_quat(0.3, 0.0, 0.0)
    f = drone_forces_from_commands(np.array([10.0, 5.0]), np.array([quat.IDENTITY_XYZW, h]))
    np.testing.assert_allclose(f[0:3], [0, 0, 10.0])
    np.testing.assert_allclose(f[3:6], 5.0 * np.array([0.0, -math.sin(0.3), math.cos(0.3)]))


def test_force_from_one_command_matches_the_rotation_of_body_z():
    """The closed form (third column of R(q / |q|)) against quat.rotate on non-unit, non-identity
    quaternions; a zero or NaN quaternion is refused."""
    from fpr_estimator.kalman import drone_force_from_command

    rng = np.random.default_rng(4)
    for _ in range(200):
        h = rng.normal(size=4) * rng.uniform(0.2, 3.0)
        t = rng.uniform(0.0, 20.0)
        want = t * quat.rotate(quat.normalized(h), np.array([0.0, 0.0, 1.0]))
        np.testing.assert_allclose(drone_force_from_command(t, h), want, rtol=1e-12, atol=1e-12)
    for bad in ((0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0), (0.0, math.inf, 0.0, 1.0)):
        with pytest.raises(ValueError, match="quaternion"):
            drone_force_from_command(10.0, bad)


def test_config_validation_names_the_parameter():
    with pytest.raises(ValueError, match="stale_after_s"):
        FilterConfig(stale_after_s=0.0).validate()
    with pytest.raises(ValueError, match="accel_density_linear"):
        FilterConfig(accel_density_linear=math.nan).validate()


def test_config_validation_checks_every_density_and_sigma_field():
    """The checked names come from the dataclass: every *_density* field refuses a negative or
    NaN value, every sigma_* field zero (a new noise setting cannot be left unchecked)."""
    from fpr_estimator.filter_config import DENSITY_FIELDS, POSITIVE_FIELDS

    names = [f.name for f in dataclasses.fields(FilterConfig)]
    assert sorted(DENSITY_FIELDS) == sorted(n for n in names if "density" in n)
    assert len(DENSITY_FIELDS) == 9
    assert {n for n in names if n.startswith("sigma")} <= set(POSITIVE_FIELDS)
    FilterConfig(**{n: 0.0 for n in DENSITY_FIELDS}).validate()  # 0: that noise off
    for name in DENSITY_FIELDS:
        for bad in (-1e-6, math.nan, math.inf):
            with pytest.raises(ValueError, match=f"^{name}: must be finite and >= 0"):
                FilterConfig(**{name: bad}).validate()
    for name in POSITIVE_FIELDS:
        with pytest.raises(ValueError, match=f"^{name}: must be finite and > 0"):
            FilterConfig(**{name: 0.0}).validate()


def test_yaml_defaults_are_the_filter_defaults():
    """One source of defaults: config/params/estimator.yaml repeats FilterConfig()'s noise values
    (the node declares FilterConfig()'s and the yaml overrides them)."""
    import yaml

    from fpr_model.description import config_dir

    p = yaml.safe_load((config_dir() / "params" / "estimator.yaml").read_text())
    y = p["fpr_estimator"]["ros__parameters"]
    d = FilterConfig()
    # every FilterConfig field the yaml sets (derived, so a new field cannot be forgotten here)
    shared = [f.name for f in dataclasses.fields(FilterConfig) if f.name in y]
    assert {"accel_density_linear", "disturbance_density", "transition"} <= set(shared)
    for k in shared:
        assert y[k] == getattr(d, k), k
    assert math.radians(y["sigma_rotation_deg"]) == pytest.approx(d.sigma_rotation_rad)
    assert math.radians(y["sigma_joint_deg"]) == pytest.approx(d.sigma_joint_rad)


def test_input_lag_follows_a_first_order_response_to_a_force_step():
    """input_lag_s: after a step of the commanded forces at t = 0 (from hover forces f0 to f1),
    the force each prediction interval uses is the mean over it of f1 + (f0 - f1) e^(-t/tau),
    exactly, with 5 ms command spacing; an input inserted out of order re-lags the later ones."""
    tau, h = 0.15, 0.005
    vector = {"input_lag_mode": "vector", "thrust_lag_s": 0.0}
    kf = FprKalmanFilter(MODEL, FilterConfig(input_lag_s=tau, **vector))
    q = MODEL.nominal_configuration()
    f0 = MODEL.hover_forces(q)
    f1 = f0 + np.tile([0.3, -0.2, 1.0], MODEL.n)
    kf.set_input(-h, f0)
    n = 40
    for k in range(n):
        kf.set_input(k * h, f1)
    for k in range(1, n):
        t0 = k * h  # interval [t0, t0 + h]: f1 + (f0 - f1) tau/h (e^(-t0/tau) - e^(-(t0+h)/tau))
        mean = f1 + (f0 - f1) * tau / h * (math.exp(-t0 / tau) - math.exp(-(t0 + h) / tau))
        np.testing.assert_allclose(kf._inputs.at(t0 + 0.5 * h), mean, rtol=0, atol=1e-12)
    # the first interval after the step: the lag starts from f0 (mean of the response over it)
    m0 = f1 + (f0 - f1) * tau / h * (1.0 - math.exp(-h / tau))
    np.testing.assert_allclose(kf._inputs.at(0.001), m0, atol=1e-12)
    # a late command (at 0.0725 s, inserted between two others) changes every later interval
    before = kf._inputs.at(0.1)
    kf.set_input(0.0725, f0)
    assert not np.allclose(kf._inputs.at(0.1), before)
    # a second command at the same time supersedes the first (one input, the lag goes on)
    kf2 = FprKalmanFilter(MODEL, FilterConfig(input_lag_s=tau, **vector))
    kf2.set_input(-h, f0)
    kf2.set_input(0.0, f0 + 5.0)
    kf2.set_input(0.0, f1)
    assert len(kf2._inputs.t) == 2
    np.testing.assert_allclose(kf2._inputs.at(0.001), m0, atol=1e-12)
    # unequal spacing: an interval closed by the next command gets its exact mean
    kf2.set_input(0.002, f1)
    exact = f1 + (f0 - f1) * tau / 0.002 * (1.0 - math.exp(-0.002 / tau))
    np.testing.assert_allclose(kf2._inputs.at(0.001), exact, atol=1e-12)
    # no lag: the commanded force itself
    kf0 = FprKalmanFilter(MODEL, FilterConfig(input_lag_s=0.0))
    kf0.set_input(0.0, f0)
    kf0.set_input(h, f1)
    assert kf0._inputs.at(h) is not None and np.array_equal(kf0._inputs.at(h), f1)
    with pytest.raises(ValueError, match="input_lag_s"):
        FilterConfig(input_lag_s=-0.1).validate()


def _unit3(f: np.ndarray) -> np.ndarray:
    f3 = f.reshape(-1, 3)
    return (f3 / np.linalg.norm(f3, axis=1)[:, None]).reshape(-1)


def test_input_lag_direction_applies_the_magnitude_at_once_and_lags_the_direction():
    """input_lag_mode "direction": after a step of every drone's command from f0 (hover) to f1
    (30 % more thrust, tilted 20 deg), each interval's force has f1's magnitude exactly, from the
    first interval on, and the direction |f1_i| normalise(e1 + (e0 - e1) mean(e^(-t/tau))), e the
    unit commands; the tilt from the command decays as e^(-t/tau) to first order. "vector" lags
    the magnitude too. A drone commanded to zero thrust applies zero force (no NaN). With
    thrust_lag_s the magnitude follows its own exact lag and the direction is the same."""
    tau, h = 0.15, 0.005
    q = MODEL.nominal_configuration()
    f0 = MODEL.hover_forces(q)
    c, s = math.cos(math.radians(20.0)), math.sin(math.radians(20.0))
    rot = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])  # 20 deg about world x
    f1 = 1.3 * (f0.reshape(-1, 3) @ rot.T).reshape(-1)
    a1 = np.linalg.norm(f1.reshape(-1, 3), axis=1)
    e0, e1 = _unit3(f0), _unit3(f1)
    kf = FprKalmanFilter(
        MODEL, FilterConfig(input_lag_s=tau, input_lag_mode="direction", thrust_lag_s=0.0)
    )
    kfv = FprKalmanFilter(
        MODEL, FilterConfig(input_lag_s=tau, input_lag_mode="vector", thrust_lag_s=0.0)
    )
    for k in (kf, kfv):
        k.set_input(-h, f0)
        for i in range(40):  # 0.2 s: within the filter's input history
            k.set_input(i * h, f1)
    kf_dir_only = []
    for i in range(39):
        t0 = i * h
        f = kf._inputs.at(t0 + 0.5 * h)
        kf_dir_only.append(f)
        np.testing.assert_allclose(np.linalg.norm(f.reshape(-1, 3), axis=1), a1, rtol=1e-12)
        m = tau / h * (math.exp(-t0 / tau) - math.exp(-(t0 + h) / tau))
        d = (e1 + (e0 - e1) * m).reshape(-1, 3)
        want = (d / np.linalg.norm(d, axis=1)[:, None] * a1[:, None]).reshape(-1)
        np.testing.assert_allclose(f, want, rtol=0, atol=1e-12)
        tilt = np.arccos(np.clip(np.sum(_unit3(f).reshape(-1, 3) * e1.reshape(-1, 3), 1), -1, 1))
        assert tilt == pytest.approx(np.full(MODEL.n, math.radians(20.0) * m), rel=0.03)
    # the whole vector lagged: the first interval's magnitude is still near the hover's
    fv = kfv._inputs.at(0.5 * h).reshape(-1, 3)
    a0 = np.linalg.norm(f0.reshape(-1, 3), axis=1)
    assert np.all(np.linalg.norm(fv, axis=1) < a0 + 0.1 * (a1 - a0))
    # a drone commanded to zero thrust applies none; the others keep their lag
    f2 = f1.copy()
    f2[0:3] = 0.0
    kf.set_input(40 * h, f2)
    kf.set_input(41 * h, f2)
    f = kf._inputs.at(40.5 * h)
    assert np.all(np.isfinite(f)) and np.array_equal(f[0:3], np.zeros(3))
    np.testing.assert_allclose(np.linalg.norm(f[3:].reshape(-1, 3), axis=1), a1[1:], rtol=1e-12)
    with pytest.raises(ValueError, match="input_lag_mode"):
        FilterConfig(input_lag_mode="attitude").validate()
    # thrust_lag_s: the magnitude follows its own first-order lag, the direction is unchanged
    tm = 0.03
    kfm = FprKalmanFilter(
        MODEL, FilterConfig(input_lag_s=tau, input_lag_mode="direction", thrust_lag_s=tm)
    )
    kfm.set_input(-h, f0)
    for i in range(40):
        kfm.set_input(i * h, f1)
    for i in range(39):
        t0 = i * h
        f, fd = kfm._inputs.at(t0 + 0.5 * h), kf_dir_only[i]
        ma = tm / h * (math.exp(-t0 / tm) - math.exp(-(t0 + h) / tm))
        a = a1 + (a0 - a1) * ma
        np.testing.assert_allclose(np.linalg.norm(f.reshape(-1, 3), axis=1), a, rtol=1e-12)
        np.testing.assert_allclose(_unit3(f), _unit3(fd), atol=1e-12)
    with pytest.raises(ValueError, match="thrust_lag_s: only with input_lag_mode direction"):
        FilterConfig(input_lag_mode="vector", thrust_lag_s=0.03).validate()


def test_force_shaped_disturbance_noise_is_m_inv_jt_j_m_inv():
    """disturbance_force_density d_f alone: one prediction step of dt without a force input
    (P_bb only accumulates its process noise) grows P_bb by d_f^2 dt M^-1 J^T J M^-T, M assembled
    from the model's parts as eq. 22 writes it (not evaluate()), at a configuration with a tilted
    platform and bent legs. It couples the coordinates: not a multiple of the identity."""
    d_f, dt = 0.7, 0.005
    kf = FprKalmanFilter(
        MODEL,
        FilterConfig(disturbance_density=0.0, disturbance_force_density=d_f, max_dt_s=dt),
    )
    n = MODEL.n_q
    q = MODEL.nominal_configuration()
    q[3:7] = quat.exp_map(np.array([0.06, -0.1, 0.16]))
    q[7:] += np.array([0.15, -0.1, 0.05])
    kf.initialize(0.0, q)
    assert kf.with_b and kf.dim == 3 * n
    bb = slice(2 * n, 3 * n)
    p0 = kf.P[bb, bb].copy()
    assert kf.predict_to(dt)
    M, _ = MODEL.dynamics_from_parts(q, np.zeros(n))
    J = MODEL.evaluate(q, np.zeros(n)).J
    Minv = np.linalg.inv(M)
    expected = d_f**2 * dt * Minv @ J.T @ J @ Minv.T
    np.testing.assert_allclose(kf.P[bb, bb] - p0, expected, rtol=1e-8, atol=1e-14)
    off = expected - np.diag(np.diag(expected))
    assert np.max(np.abs(off)) > 0.1 * np.max(np.abs(np.diag(expected)))
    # without it (and without the isotropic walk) there is no b at all
    none = FilterConfig(disturbance_density=0.0, disturbance_force_density=0.0)
    assert FprKalmanFilter(MODEL, none).dim == 2 * n


def test_filter_config_from_parameters_converts_degrees_and_names_unknown_parameters():
    from fpr_estimator.kalman import FilterConfig, filter_config_from_parameters

    cfg = filter_config_from_parameters(
        {"sigma_rotation_deg": 2.0, "gate_max_consecutive": 7, "rate_hz": 0.0},
        ignore=("rate_hz",),
    )
    assert cfg.sigma_rotation_rad == pytest.approx(math.radians(2.0))
    assert cfg.gate_max_consecutive == 7
    assert cfg.sigma_joint_rad == FilterConfig().sigma_joint_rad  # not given: the default
    with pytest.raises(ValueError, match="'sigma_rotation_rads'"):
        filter_config_from_parameters({"sigma_rotation_rads": 1.0})
    with pytest.raises(ValueError, match="accel_density_linear"):
        filter_config_from_parameters({"accel_density_linear": -1.0})  # validated
