"""The filter's optional force effectiveness kappa (force_scale_density > 0): the drones apply
kappa times the commanded forces, dv_q = M^-1 (kappa J^T f - c) + b. With fpr_model's forward
dynamics as the plant (model_plant.py) and the plant's forces a known fraction of the commanded
ones, kappa converges to that fraction; off by default (the state keeps its size)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fpr_estimator import model_plant as mp
from fpr_estimator.kalman import FilterConfig, FprKalmanFilter
from fpr_model.description import load_description
from fpr_model.model import FprModel

DESC = load_description("3dsr")
MODEL = FprModel(DESC)


def cfg(**kw) -> FilterConfig:
    """The model plant's filter: forces applied at once (no lag); b, where a test sets it, the
    isotropic random walk only (a force-shaped b follows a thrust fraction too, and kappa, which
    these tests are about, is then less observable)."""
    return FilterConfig(input_lag_s=0.0, **{"disturbance_force_density": 0.0, **kw})


class WeakDrones(mp.ModelPlant):
    """The plant applies `effectiveness` times the forces it is commanded (model_plant hands the
    same commanded forces to the filters through set_input)."""

    effectiveness = 0.9

    def advance(self, dt: float) -> None:
        f = self.f
        self.f = self.effectiveness * f
        try:
            super().advance(dt)
        finally:
            self.f = f


def _fly(plant_cls, duration: float, filters: dict, seed: int = 4) -> dict:
    plant = plant_cls(MODEL, MODEL, mp.sinusoid_reference(MODEL), seed=seed)
    return mp.fly(plant, filters, dataclasses.replace(mp.PAPER_LIKE, rate_hz=200.0), duration)


def test_off_by_default_keeps_the_state_size():
    kf = FprKalmanFilter(MODEL, FilterConfig())  # the defaults: b, no kappa
    n = MODEL.n_q
    assert not kf.with_k and kf.dim == 3 * n
    e = kf.estimate()
    assert e.force_scale == 1.0 and e.force_scale_sigma == 0.0
    assert FprKalmanFilter(MODEL, FilterConfig(force_scale_density=0.01)).dim == 3 * n + 1
    assert FprKalmanFilter(
        MODEL, cfg(force_scale_density=0.01, disturbance_density=0.0, disturbance_force_density=0.0)
    ).dim == (2 * n + 1)
    # the constant-velocity filter has no force model, so no kappa either
    assert not FprKalmanFilter(MODEL, cfg(model_based=False, force_scale_density=0.01)).with_k


def test_config_names_bad_force_scale_values():
    with pytest.raises(ValueError, match="force_scale_density"):
        cfg(force_scale_density=-1.0).validate()
    with pytest.raises(ValueError, match="sigma_force_scale0"):
        cfg(sigma_force_scale0=0.0).validate()
    with pytest.raises(ValueError, match="force_scale_min/max"):
        cfg(force_scale_min=1.2).validate()


def test_kappa_converges_to_the_applied_fraction_and_helps_the_velocity():
    with_k = FprKalmanFilter(MODEL, cfg(force_scale_density=0.02, disturbance_density=0.01))
    without = FprKalmanFilter(MODEL, cfg(disturbance_density=0.01))
    tr = _fly(WeakDrones, 8.0, {"k": with_k, "b": without})
    e = with_k.estimate()
    assert e.force_scale == pytest.approx(WeakDrones.effectiveness, abs=0.02)
    assert 0.0 < e.force_scale_sigma < 0.02
    rk, rb = tr["k"].rms(t0=2.0), tr["b"].rms(t0=2.0)
    # b follows the missing 10 % too, but slowly where the commanded forces change
    assert rk["joint_velocity_rad_s"] < rb["joint_velocity_rad_s"]
    assert rk["linear_velocity_m_s"] < rb["linear_velocity_m_s"]
    assert math.isfinite(rk["position_m"]) and rk["position_m"] < math.sqrt(3.0) * 1e-3


def test_exact_plant_keeps_kappa_at_one():
    kf = FprKalmanFilter(MODEL, cfg(force_scale_density=0.02))
    _fly(mp.ModelPlant, 5.0, {"k": kf})
    assert kf.force_scale == pytest.approx(1.0, abs=0.02)


def test_late_measurement_rewinds_kappa_with_the_state():
    """A measurement arriving 20 ms late gives the same kappa (and state) as on time."""
    q0 = MODEL.nominal_configuration()
    f = MODEL.hover_forces(q0)
    c = cfg(force_scale_density=0.05)
    a, b = FprKalmanFilter(MODEL, c), FprKalmanFilter(MODEL, c)
    for kf in (a, b):
        kf.set_input(0.0, f)
        kf.update(0.0, q0)
    # the robot sinks a little: less force than commanded
    q1 = MODEL.integrate(q0, np.r_[0, 0, -0.002, np.zeros(6)], 1.0)
    a.predict_to(0.01)
    a.update(0.01, q1)
    a.predict_to(0.03)
    b.predict_to(0.03)
    b.update(0.01, q1)
    assert a.force_scale < 1.0
    assert b.force_scale == pytest.approx(a.force_scale, abs=1e-12)
    np.testing.assert_allclose(a.P, b.P, atol=1e-12)
    np.testing.assert_allclose(a.v, b.v, atol=1e-10)


def test_kappa_is_kept_in_its_interval():
    kf = FprKalmanFilter(
        MODEL, cfg(force_scale_density=1.0, sigma_force_scale0=5.0, force_scale_max=1.2)
    )
    q0 = MODEL.nominal_configuration()
    kf.set_input(0.0, MODEL.hover_forces(q0))
    kf.update(0.0, q0)
    # a measurement far above the prediction: the update wants a much larger kappa
    q1 = MODEL.integrate(q0, np.r_[0, 0, 0.05, np.zeros(6)], 1.0)
    kf.predict_to(0.05)
    kf.update(0.05, q1)
    assert kf.force_scale == pytest.approx(1.2)
    assert np.all(np.isfinite(kf.q)) and np.all(np.isfinite(kf.P))
