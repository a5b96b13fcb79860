"""Disturbance compensation: the estimator's disturbance acceleration b (dv_q = M^-1 (J^T f - c)
+ b) cancelled in block 2 as alpha_dv - W b, each W b component clamped; bad b never used."""

from __future__ import annotations

import numpy as np
import pytest

from fpr_controller.config import ConfigurationError, default_config, make_gains
from fpr_controller.laws.cascade import CascadeController
from fpr_controller.supervisor import MODE_TRACKING
from fpr_controller.test.test_cascade import _forces, _hover_trajectory

W = np.array([1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 0.0, 0.25, 1.0])


def _first_step(model, table2, w, disturbance, limit=5.0):
    """One step at t_traj = 20 s from a perturbed state; returns (output, the law's alpha_dv
    without compensation, the model evaluation)."""
    rng = np.random.default_rng(3)
    c = CascadeController(
        model,
        table2,
        default_config(model.n_q, disturbance_compensation=w, disturbance_limit=limit),
    )
    q = model.integrate(table2.sample(20.0).q, rng.normal(0, 0.05, model.n_q), 1.0)
    v = rng.normal(0, 0.1, model.n_q)
    c.start(-20.0)
    assert c.set_state(0.0, q, v, disturbance=disturbance) is None  # b never rejects a state
    out = c.step(0.0)
    g, ref = c.config.gains, table2.sample(20.0)
    a = ref.dv + g.kd * (ref.v - v) + g.kp * out.error  # integral is 0 on the first step
    return out, a, model.evaluate(q, v)


def test_compensation_is_alpha_dv_minus_w_b(model, table2):
    b = np.array([0.4, -0.3, 0.9, 0.2, -0.5, 0.1, 1.5, -0.7, 0.3])
    out, a, ev = _first_step(model, table2, W, b)
    np.testing.assert_allclose(out.alpha_f, model.inverse_dynamics(ev, a - W * b), rtol=1e-10)
    # and it changes the command: not a no-op
    assert np.abs(out.alpha_f - model.inverse_dynamics(ev, a)).max() > 0.1


def test_each_component_is_clamped_to_the_limit(model, table2):
    b = np.array([100.0, -100.0, 3.0, 50.0, 0.0, -8.0, 9.0, 9.0, -9.0])
    out, a, ev = _first_step(model, table2, W, b, limit=2.0)
    wb = np.clip(W * b, -2.0, 2.0)
    assert wb[0] == 2.0 and wb[1] == -2.0 and wb[8] == -2.0 and wb[2] == 2.0
    np.testing.assert_allclose(out.alpha_f, model.inverse_dynamics(ev, a - wb), rtol=1e-10)


def test_off_by_default_and_empty_b_is_the_papers_law(model, table2):
    b = np.full(model.n_q, 0.8)
    out, a, ev = _first_step(model, table2, None, b)  # default W = 0
    np.testing.assert_allclose(out.alpha_f, model.inverse_dynamics(ev, a), rtol=1e-10)
    out, a, ev = _first_step(model, table2, W, np.zeros(0))  # estimator without b
    np.testing.assert_allclose(out.alpha_f, model.inverse_dynamics(ev, a), rtol=1e-10)
    assert "disturbance" not in out.message


@pytest.mark.parametrize(
    ("b", "match"),
    [
        (np.array([0.1, np.nan, 0, 0, 0, 0, 0, 0, 0]), "not finite"),
        (np.array([0.1, 0, 0, 0, 0, 0, np.inf, 0, 0]), "not finite"),
        (np.zeros(6), "6 values"),
    ],
)
def test_bad_disturbance_is_not_used_and_said(model, table2, b, match):
    out, a, ev = _first_step(model, table2, W, b)
    assert out.mode == MODE_TRACKING  # the state itself is flown
    np.testing.assert_allclose(out.alpha_f, model.inverse_dynamics(ev, a), rtol=1e-10)
    assert "disturbance not used" in out.message and match in out.message
    assert np.all(np.isfinite(out.thrust_n)) and np.all(np.isfinite(out.attitude_xyzw))


@pytest.mark.parametrize("w", [[-0.1], [1.5], [np.nan], [1.0, 0.0]])
def test_bad_weights_are_refused_by_name(model, w):
    with pytest.raises(ConfigurationError, match="disturbance_compensation"):
        default_config(model.n_q, disturbance_compensation=np.array(w))


def test_bad_limit_is_refused_by_name(model):
    with pytest.raises(ConfigurationError, match="disturbance_limit"):
        default_config(model.n_q, disturbance_limit=-1.0)


def _hover_with_disturbance(model, w, b_known, t_end=12.0, dt=0.005):
    """PD (no integral) hover; the plant is eq. 23 plus a constant acceleration d on x and on
    leg 2's joint; the controller is told b_known. Returns the final error e_q."""
    tr = _hover_trajectory()
    c = CascadeController(
        model,
        tr,
        default_config(
            model.n_q,
            gains=make_gains(model.n_q, ki=0.0),
            disturbance_compensation=w,
        ),
    )
    d = np.zeros(model.n_q)
    d[0], d[7] = 0.7, -0.5
    q, v = tr.sample(0.0).q.copy(), np.zeros(model.n_q)
    c.set_state(0.0, q, v)
    c.start(0.0)
    for k in range(int(round(t_end / dt))):
        t = k * dt
        c.set_state(t, q, v, disturbance=b_known)
        out = c.step(t)
        ev = model.evaluate(q, v)
        v = v + (model.forward_dynamics(ev, _forces(out)) + d) * dt
        q = model.integrate(q, v, dt)
    return out.error, d


def test_a_known_disturbance_is_cancelled_in_closed_loop(model):
    """Without compensation a PD loop settles at e = -d / K_p (7 1/s^2); with W = 1 and b = d
    the error vanishes: the sign convention of b is the estimator's."""
    e_off, d = _hover_with_disturbance(model, None, None)
    np.testing.assert_allclose(e_off[[0, 7]], -d[[0, 7]] / 7.0, rtol=0.02)
    e_on, d = _hover_with_disturbance(model, np.ones(model.n_q), d)
    assert np.abs(e_on).max() < 1e-4 * np.abs(e_off).max() + 1e-9
