"""The controller's fast path equals the plain formulations: float eq. 33, the singular-J guard
by the Frobenius bound (triggers exactly where the SVD check does, no SVD on most steps)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpr_controller.blocks import drone_setpoints, error_vector, heading_vectors, quat_from_axes
from fpr_controller.config import default_config
from fpr_controller.laws.cascade import CascadeController
from fpr_controller.supervisor import STATE_HOLD, STATE_TRACKING
from fpr_model import quaternion as quat


def test_quat_from_axes_equals_from_matrix_on_every_branch():
    rng = np.random.default_rng(5)
    rots = [quat.to_matrix(quat.exp_map(rng.normal(0.0, 1.5, 3))) for _ in range(200)]
    for axis in np.eye(3):  # 180 deg about each axis: the three non-trace branches
        rots.append(quat.to_matrix(quat.exp_map(math.pi * axis)))
        rots.append(quat.to_matrix(quat.exp_map((math.pi - 1e-7) * axis)))
    for R in rots:
        got = quat_from_axes(*R[:, 0], *R[:, 1], *R[:, 2])
        np.testing.assert_allclose(got, quat.from_matrix(R), atol=2e-15)


def test_error_vector_and_headings_match_array_formulas(model, table2):
    rng = np.random.default_rng(8)
    for t in (3.0, 20.0, 47.0, 66.0):
        qd = table2.sample(t).q
        q = model.integrate(qd, rng.normal(0.0, 0.1, model.n_q), 1.0)
        e = error_vector(qd, q)
        np.testing.assert_allclose(e[0:3], qd[0:3] - q[0:3], atol=1e-15)
        np.testing.assert_allclose(e[6:], qd[7:] - q[7:], atol=1e-15)
        xi = model.tip_positions(q)
        x = heading_vectors(xi, q[0:3], 0.3)
        d = xi - q[0:3]
        d[:, 2] = 0.0
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        c, s = math.cos(0.3), math.sin(0.3)
        want = np.column_stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1], 0 * d[:, 0]])
        np.testing.assert_allclose(x, want, atol=1e-15)
        f = model.hover_forces(q) + rng.normal(0.0, 2.0, 9)
        sp = drone_setpoints(f, x, model.min_thrust_n, model.max_thrust_n)
        np.testing.assert_allclose(sp.thrust_n, np.linalg.norm(f.reshape(3, 3), axis=1))
        for i in range(3):  # eq. 31-33 written with arrays and quaternion.from_matrix
            z = f[3 * i : 3 * i + 3] / np.linalg.norm(f[3 * i : 3 * i + 3])
            xi_ = x[i] - (x[i] @ z) * z
            xi_ /= np.linalg.norm(xi_)
            R = np.column_stack([xi_, np.cross(z, xi_), z])
            np.testing.assert_allclose(sp.attitude_xyzw[i], quat.from_matrix(R), atol=1e-15)


def _controller_at(model, table2, t, **over):
    c = CascadeController(model, table2, default_config(model.n_q, **over))
    q = table2.sample(t).q
    c.start(-t)
    assert c.set_state(0.0, q, np.zeros(model.n_q)) is None
    return c, q


def test_guard_triggers_exactly_at_the_svd_condition_number(model, table2):
    q = table2.sample(20.0).q
    J = model.evaluate(q, np.zeros(model.n_q)).J
    cond2 = model.conditioning(q).cond
    cond_f = np.linalg.norm(J) * np.linalg.norm(np.linalg.inv(J))
    assert cond2 < cond_f <= model.n_q * cond2
    # between the exact value and the bound: the bound fails, the SVD accepts -> tracking
    c, _ = _controller_at(model, table2, 20.0, max_cond=0.5 * (cond2 + cond_f))
    for k in range(3):
        c.set_state(0.01 * k, q, np.zeros(model.n_q))
        out = c.step(0.01 * k)
        assert out.state == STATE_TRACKING, out.message
        assert out.cond_j == pytest.approx(cond2, rel=1e-12)
    # just below the exact value: singular -> HOLD, as the SVD check says
    c, _ = _controller_at(model, table2, 20.0, max_cond=cond2 * (1 - 1e-9))
    out = c.step(0.0)
    assert out.state == STATE_HOLD and "singular J" in out.message
    assert out.cond_j == pytest.approx(cond2, rel=1e-12)


def test_svd_only_every_cond_refresh_steps(model, table2, monkeypatch):
    calls = []
    real = model.check_jacobian

    def counting(J, max_cond=None):
        calls.append(1)
        return real(J, max_cond)

    monkeypatch.setattr(model, "check_jacobian", counting)
    c, q = _controller_at(model, table2, 20.0, cond_refresh_steps=25)
    calls.clear()  # construction checks J too (hover forces of the IDLE output)
    conds = []
    for k in range(60):
        c.set_state(0.005 * k, q, np.zeros(model.n_q))
        out = c.step(0.005 * k)
        assert out.state == STATE_TRACKING
        conds.append(out.cond_j)
    assert len(calls) == 3  # steps 0, 25, 50
    # the reported value is the last exact one, never NaN while tracking
    np.testing.assert_allclose(conds, model.conditioning(q).cond, rtol=1e-12)


def test_bad_cond_refresh_steps_is_named(model):
    with pytest.raises(ValueError, match="cond_refresh_steps"):
        default_config(model.n_q, cond_refresh_steps=0)
