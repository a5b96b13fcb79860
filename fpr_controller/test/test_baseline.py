"""Baseline law (issue 8): per-drone position PID to f_i(q_d), no FPR dynamic model. Its
references, its force law, its safety behaviour, and a closed-loop comparison with the cascade on
the model plant over the first 20 s of Table 2."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpr_controller.config import ConfigurationError, default_config
from fpr_controller.laws.baseline import BaselineController, make_baseline_config
from fpr_controller.laws.cascade import CascadeController
from fpr_controller.supervisor import STATE_HOLD, STATE_TRACKING
from fpr_model import quaternion as quat


def _forces(out) -> np.ndarray:
    z = np.array([quat.to_matrix(h)[:, 2] for h in out.attitude_xyzw])
    return (out.thrust_n[:, None] * z).reshape(-1)


def fly(model, ctrl, q0, t_end, *, dt=0.005, lag_s=0.02):
    """Model plant (eq. 23, as test_cascade.simulate), a first-order lag on each drone's force
    (the inner loop). Returns per-step e_q, drone position errors [m] and the outputs."""
    q, v = q0.copy(), np.zeros(model.n_q)
    f = None
    errs, drone_errs, outs = [], [], []
    ctrl.set_state(0.0, q, v)
    assert ctrl.start(0.0)[0]
    for k in range(int(round(t_end / dt))):
        t = k * dt
        assert ctrl.set_state(t, q, v) is None
        out = ctrl.step(t)
        fc = _forces(out)
        f = fc if f is None else f + (fc - f) * (dt / lag_s)
        ev = model.evaluate(q, v)
        xi_d = model.tip_positions(out.reference.q)
        drone_errs.append(np.linalg.norm(xi_d - ev.xi, axis=1))
        v = v + model.forward_dynamics(ev, f) * dt
        q = model.integrate(q, v, dt)
        errs.append(out.error.copy())
        outs.append(out)
    return np.array(errs), np.array(drone_errs), outs


def test_references_are_the_derivatives_of_f_of_q_d(model, table2):
    c = BaselineController(model, table2, default_config(model.n_q))
    h = 1e-4
    for t in (3.0, 17.5, 33.0, 47.0, 67.0):
        x, xd, xdd = c.drone_references(table2.sample(t))
        np.testing.assert_allclose(x, model.tip_positions(table2.sample(t).q).reshape(-1))
        xp = model.tip_positions(table2.sample(t + h).q).reshape(-1)
        xm = model.tip_positions(table2.sample(t - h).q).reshape(-1)
        np.testing.assert_allclose(xd, (xp - xm) / (2 * h), atol=1e-6)
        vp = c.drone_references(table2.sample(t + h))[1]
        vm = c.drone_references(table2.sample(t - h))[1]
        np.testing.assert_allclose(xdd, (vp - vm) / (2 * h), atol=1e-5)


def test_on_reference_each_drone_asks_only_for_its_own_weight(model, table2):
    c = BaselineController(model, table2, default_config(model.n_q))
    q = table2.sample(15.0).q  # hovering at rest at 2.5 m
    c.start(-15.0)
    c.set_state(0.0, q, np.zeros(model.n_q))
    out = c.step(0.0)
    assert out.state == STATE_TRACKING
    g = model.description.gravity_m_s2
    want = np.concatenate([[0.0, 0.0, m * g] for m in model.drone_masses_kg])
    np.testing.assert_allclose(out.alpha_f, want, atol=1e-9)
    np.testing.assert_allclose(out.thrust_n, model.drone_masses_kg * g)
    # the cascade knows the legs and platform: more thrust at the same configuration
    hover = np.linalg.norm(model.hover_forces(q).reshape(3, 3), axis=1)
    assert np.all(hover > out.thrust_n + 1.0)
    assert len(out.integral) == 9 and math.isnan(out.cond_j)


def test_position_pid_per_drone(model, table2):
    cfg = make_baseline_config(kp=[6.0, 5.0, 4.0], kd=4.5, ki=0.5)
    c = BaselineController(model, table2, default_config(model.n_q), cfg)
    qd = table2.sample(15.0).q
    q = qd.copy()
    q[2] -= 0.1  # platform 10 cm low, legs unchanged: every drone 10 cm low, at rest
    v = np.zeros(model.n_q)
    v[0] = 0.2  # moving +x at 0.2 m/s: every drone too (legs and platform translate)
    c.start(-15.0)
    c.set_state(0.0, q, v)
    out = c.step(0.0)
    g = model.description.gravity_m_s2
    for i, m in enumerate(model.drone_masses_kg):
        fi = out.alpha_f[3 * i : 3 * i + 3]
        np.testing.assert_allclose(fi, m * np.array([4.5 * -0.2, 0.0, g + 4.0 * 0.1]), atol=1e-9)


def test_bad_baseline_gains_are_named(model):
    with pytest.raises(ConfigurationError, match=r"baseline_ki\[2\]"):
        make_baseline_config(ki=[0.5, 0.5, 30.0])
    with pytest.raises(ConfigurationError, match="baseline_kp: expected 1 or 3"):
        make_baseline_config(kp=[1.0, 2.0])
    with pytest.raises(ConfigurationError, match="baseline_integral_limit"):
        make_baseline_config(integral_limit=-1.0)


def test_baseline_safety_is_the_cascades(model, table2):
    c = BaselineController(model, table2, default_config(model.n_q))
    q = table2.sample(15.0).q
    c.start(-15.0)
    c.set_state(0.0, q, np.zeros(model.n_q))
    good = c.step(0.0)
    bad = q.copy()
    bad[0] = math.nan
    assert "NaN" in c.set_state(0.01, bad, np.zeros(model.n_q))
    out = c.step(0.01)
    assert "rejected" in out.message and np.all(np.isfinite(out.thrust_n))
    np.testing.assert_allclose(out.thrust_n, good.thrust_n, rtol=1e-6)
    out = c.step(0.5)  # no fresh state
    assert out.state == STATE_HOLD and np.all(np.isfinite(out.attitude_xyzw))


def test_table2_first_20_s_baseline_bounded_and_worse_than_cascade(model, table2):
    q0 = table2.sample(0.0).q
    cfg = default_config(model.n_q)
    e_b, d_b, outs_b = fly(model, BaselineController(model, table2, cfg), q0, 20.0)
    e_c, d_c, _ = fly(model, CascadeController(model, table2, default_config(model.n_q)), q0, 20.0)
    assert np.all(np.isfinite(e_b)) and all(np.all(np.isfinite(o.thrust_n)) for o in outs_b)
    assert all(o.state == STATE_TRACKING for o in outs_b)
    pos_b = np.linalg.norm(e_b[:, 0:3], axis=1)
    pos_c = np.linalg.norm(e_c[:, 0:3], axis=1)
    # bounded: the baseline sags under the legs' and platform's weight it does not know about,
    # its integrator takes it back; it never strays far (platform position, legs, drones)
    assert pos_b.max() < 0.45, pos_b.max()
    assert np.degrees(np.abs(e_b[:, 6:]).max()) < 10.0
    assert d_b.max() < 0.4
    # and measurably worse than the cascade on the same run
    ratio_pos = pos_b.mean() / pos_c.mean()
    ratio_drones = d_b.mean() / d_c.mean()
    print(
        f"baseline/cascade mean error ratio: platform position {ratio_pos:.1f}, "
        f"drone positions {ratio_drones:.1f} (baseline {pos_b.mean() * 100:.1f} cm, "
        f"cascade {pos_c.mean() * 100:.2f} cm)"
    )
    assert ratio_pos > 1.0 and ratio_drones > 1.0


def test_the_attitude_lead_is_the_cascades_only(model, table2):
    """attitude_lead_s changes the cascade's set-points, never the baseline's (a standard
    position controller sends the force direction as it is)."""
    import dataclasses

    q0 = table2.sample(0.0).q.copy()
    q0[0] += 0.05  # 5 cm off in x: the drones tilt to come back, so the force directions move
    cfg = default_config(model.n_q)
    lead = dataclasses.replace(cfg, attitude_lead_s=0.15)
    runs = {}
    for name, law in (("baseline", BaselineController), ("cascade", CascadeController)):
        for c in (cfg, lead):
            _, _, outs = fly(model, law(model, table2, c), q0, 1.0)
            runs.setdefault(name, []).append(np.array([o.attitude_xyzw for o in outs]))
    np.testing.assert_array_equal(runs["baseline"][0], runs["baseline"][1])
    assert np.abs(runs["cascade"][0] - runs["cascade"][1]).max() > 1e-4
