"""fpr_model numerics against independent references (issue 3): MuJoCo, finite differences,
energy conservation, hand-derived statics."""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
import pytest

from fpr_model import quaternion as quat
from fpr_model.description import load_description, parse_description
from fpr_model.model import FprModel, SingularConfigurationError, load_model

from .mujoco_reference import build_mjcf

ROBOTS = ["3dsr", "4dsr", "6dus"]


@pytest.fixture(scope="module", params=ROBOTS)
def model(request) -> FprModel:
    return load_model(request.param)


def _mujoco_state(fm: FprModel, q: np.ndarray, v: np.ndarray):
    m = mujoco.MjModel.from_xml_string(build_mjcf(fm.description))
    d = mujoco.MjData(m)
    R = quat.to_matrix(q[3:7])
    d.qpos[:3] = q[:3]
    d.qpos[3:7] = quat.xyzw_to_wxyz(q[3:7])
    d.qpos[7:] = q[7:]
    # MuJoCo's free joint: world-frame linear, body-frame angular velocity
    d.qvel[:3] = v[:3]
    d.qvel[3:6] = R.T @ v[3:6]
    d.qvel[6:] = v[6:]
    mujoco.mj_forward(m, d)
    T = np.eye(fm.n_q)
    T[3:6, 3:6] = R.T  # qvel_mj = T v_q
    return m, d, T


def test_matches_mujoco_mass_bias_and_tips(model):
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = model.random_configuration(rng)
        v = rng.normal(size=model.n_q)
        m, d, T = _mujoco_state(model, q, v)
        M_mj = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M_mj)
        ev = model.evaluate(q, v)
        # power equivalence: tau_paper = T^T tau_mj; the free joint's world-frame linear velocity
        # makes MuJoCo's bias already the paper's (no extra term from T's derivative)
        M_ref = T.T @ M_mj @ T
        c_ref = T.T @ d.qfrc_bias
        assert np.abs(ev.M - M_ref).max() <= 1e-9 * np.abs(M_ref).max()
        assert np.abs(ev.c - c_ref).max() <= 1e-9 * np.abs(c_ref).max()
        for i, drone in enumerate(model.description.drones):
            site = d.site(f"{drone.name}_tip")
            np.testing.assert_allclose(ev.xi[i], site.xpos, rtol=0, atol=1e-9)
            jac = np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jac, None, site.id)
            np.testing.assert_allclose(ev.xi_dot[3 * i : 3 * i + 3], jac @ d.qvel, atol=1e-9)


def test_jacobian_against_finite_differences(model):
    rng = np.random.default_rng(1)
    q = model.random_configuration(rng)
    J = model.jacobian(q)
    eps = 1e-6
    J_fd = np.zeros_like(J)
    for k in range(model.n_q):
        dv = np.zeros(model.n_q)
        dv[k] = eps
        plus = model.tip_positions(model.integrate(q, dv, 1.0)).ravel()
        minus = model.tip_positions(model.integrate(q, -dv, 1.0)).ravel()
        J_fd[:, k] = (plus - minus) / (2 * eps)
    np.testing.assert_allclose(J, J_fd, atol=1e-8)
    # eq. 9's structure: identity blocks for the platform translation
    for i in range(model.n):
        np.testing.assert_allclose(J[3 * i : 3 * i + 3, 0:3], np.eye(3), atol=1e-12)


def test_jdot_v_against_finite_differences(model):
    rng = np.random.default_rng(2)
    q = model.random_configuration(rng)
    v = rng.normal(size=model.n_q)
    h = 1e-6
    plus = model.evaluate(model.integrate(q, v, h), v).xi_dot
    minus = model.evaluate(model.integrate(q, v, -h), v).xi_dot
    np.testing.assert_allclose(model.evaluate(q, v).jdot_v, (plus - minus) / (2 * h), atol=1e-7)


def test_mass_matrix_symmetric_positive_definite_and_eq22_parts(model):
    rng = np.random.default_rng(3)
    q = model.random_configuration(rng)
    v = rng.normal(size=model.n_q)
    ev = model.evaluate(q, v)
    np.testing.assert_allclose(ev.M, ev.M.T, atol=1e-14)
    assert np.linalg.eigvalsh(ev.M).min() > 0
    M_parts, c_parts = model.dynamics_from_parts(q, v)
    np.testing.assert_allclose(ev.M, M_parts, atol=1e-12)
    np.testing.assert_allclose(ev.c, c_parts, atol=1e-10)


def _zero_gravity(name: str) -> FprModel:
    raw = copy.deepcopy(load_description(name).raw)
    raw["gravity_m_s2"] = 0.0
    return FprModel(parse_description(raw))


@pytest.mark.parametrize("name", ["3dsr", "6dus"])
def test_kinetic_energy_conserved_in_free_motion(name):
    fm = _zero_gravity(name)
    rng = np.random.default_rng(4)
    q = fm.nominal_configuration()
    v = 0.5 * rng.normal(size=fm.n_q)
    f0 = np.zeros(3 * fm.n)

    def acc(q_, v_):
        return fm.forward_dynamics(fm.evaluate(q_, v_), f0)

    def energy(q_, v_):
        return 0.5 * v_ @ fm.evaluate(q_, v_).M @ v_

    e0 = energy(q, v)
    dt = 1e-3
    for _ in range(500):  # RK4 on the manifold
        k1v, k1a = v, acc(q, v)
        q2, v2 = fm.integrate(q, k1v, dt / 2), v + dt / 2 * k1a
        k2v, k2a = v2, acc(q2, v2)
        q3, v3 = fm.integrate(q, k2v, dt / 2), v + dt / 2 * k2a
        k3v, k3a = v3, acc(q3, v3)
        q4, v4 = fm.integrate(q, k3v, dt), v + dt * k3a
        k4v, k4a = v4, acc(q4, v4)
        q = fm.integrate(q, (k1v + 2 * k2v + 2 * k3v + k4v) / 6, dt)
        v = v + dt * (k1a + 2 * k2a + 2 * k3a + k4a) / 6
    assert abs(energy(q, v) - e0) <= 1e-6 * e0
    assert np.linalg.norm(v) > 0.1  # it really moved


def test_static_hover_of_the_prototype_matches_hand_statics():
    """3-DSR at Table 2's start pose (platform level, every q_i = -54.4 deg), at rest.

    Whole robot, vertical: the three thrusts carry everything, f_z = (m_p + 3 m_l + 3 m_d) g / 3.
    Symmetry (legs 120 deg apart, same angle) cancels the horizontal resultants on the platform,
    and its yaw balance gives a zero tangential component. Leg i, moments about its revolute
    axis t_i at A_i, with c = cos 54.4 deg, s = sin 54.4 deg, L the leg length, the tip at
    L (c r_i + s z) and the leg's weight at half of it; the drone pushes on the tip with
    f_i + m_d g (eq. 20 at rest), f_i = f_r r_i + f_z z:
        L s f_r - L c (f_z - m_d g) + (L / 2) c m_l g = 0
    so f_r = (c / s) (f_z - m_d g - m_l g / 2) = cot(54.4 deg) (m_p / 3 + m_l / 2) g,
    pointing radially outwards.
    """
    fm = load_model("3dsr")
    g, mp, ml, md = 9.81, 0.185, 0.139, 1.05
    a = math.radians(54.4)
    f_z = (mp + 3 * ml + 3 * md) * g / 3
    f_r = (math.cos(a) / math.sin(a)) * (mp / 3 + ml / 2) * g
    f = fm.hover_forces(fm.nominal_configuration()).reshape(3, 3)
    for i in range(3):
        az = 2 * math.pi * i / 3
        r_hat = np.array([math.cos(az), math.sin(az), 0.0])
        np.testing.assert_allclose(f[i], f_r * r_hat + np.array([0, 0, f_z]), atol=1e-9)
    assert np.linalg.norm(f[0]) == pytest.approx(12.3036, abs=1e-3)


def test_inverse_then_forward_dynamics(model):
    rng = np.random.default_rng(5)
    q = model.random_configuration(rng)
    v = rng.normal(size=model.n_q)
    dv = rng.normal(size=model.n_q)
    ev = model.evaluate(q, v)
    f = model.inverse_dynamics(ev, dv)
    np.testing.assert_allclose(model.forward_dynamics(ev, f), dv, atol=1e-8)
    # eq. 23 holds whether J is square (eq. 29) or tall (eq. 30)
    np.testing.assert_allclose(ev.J.T @ f, ev.M @ dv + ev.c, atol=1e-8)


def test_over_actuated_uses_minimum_norm_forces():
    fm = load_model("4dsr")
    assert 3 * fm.n > fm.n_q
    rng = np.random.default_rng(6)
    q = fm.random_configuration(rng, spread_rad=0.1, spread_m=0.1)
    ev = fm.evaluate(q, np.zeros(fm.n_q))
    f = fm.inverse_dynamics(ev, np.zeros(fm.n_q))
    # any other solution differs by a null-space vector of J^T and is longer
    _, _, vt = np.linalg.svd(ev.J.T)
    null = vt[fm.n_q :]
    assert null.shape[0] == 3 * fm.n - fm.n_q
    np.testing.assert_allclose(null @ f, 0.0, atol=1e-9)
    other = f + null[0] * 0.5
    np.testing.assert_allclose(ev.J.T @ other, ev.J.T @ f, atol=1e-9)
    assert np.linalg.norm(other) > np.linalg.norm(f)


def test_singular_jacobian_raises_typed_error():
    fm = load_model("3dsr")
    q = fm.nominal_configuration()
    # all legs horizontal and pointing radially: the tips can't move vertically together with
    # the platform rotation... the platform-vertical/leg-rotation columns become dependent
    q[7:] = 0.0
    ev = fm.evaluate(q, np.zeros(fm.n_q))
    cnd = fm.conditioning(q)
    assert cnd.rank < fm.n_q or cnd.cond > 1e8
    with pytest.raises(SingularConfigurationError) as err:
        fm.inverse_dynamics(ev, np.zeros(fm.n_q))
    assert "cond(J)" in str(err.value)
    assert not math.isnan(err.value.cond)


def test_direct_geometric_model_recovers_configuration(model):
    rng = np.random.default_rng(8)
    for _ in range(3):
        q_true = model.random_configuration(rng, spread_rad=0.3, spread_m=0.3)
        xi = model.tip_positions(q_true)
        # platform unknown: start from a nearby configuration
        start = model.integrate(q_true, 0.05 * rng.normal(size=model.n_q), 1.0)
        res = model.direct_geometric_model(xi, start)
        assert res.converged, res.message
        # the drone positions pin every coordinate when rank(J) = n_q (locally)
        np.testing.assert_allclose(model.tip_positions(res.q), xi, atol=1e-8)
        np.testing.assert_allclose(model.difference(q_true, res.q), 0.0, atol=1e-6)
        # platform known (the paper's setup): only the joints are solved
        start2 = q_true.copy()
        start2[7:] += 0.1 * rng.normal(size=model.n_q - 6)
        res2 = model.direct_geometric_model(xi, start2, platform_known=True)
        assert res2.converged, res2.message
        np.testing.assert_allclose(res2.q[7:], q_true[7:], atol=1e-6)


def test_direct_geometric_model_reports_failure_on_absurd_input():
    fm = load_model("3dsr")
    q0 = fm.nominal_configuration()
    xi = fm.tip_positions(q0)
    xi[0] += np.array([5.0, 0.0, 0.0])  # a drone 5 m away from where any leg can reach
    res = fm.direct_geometric_model(xi, q0)
    assert not res.converged
    assert res.q is None
    assert res.residual_m > 0.1
    assert "did not converge" in res.message
    bad = fm.direct_geometric_model(np.full((3, 3), np.nan), q0)
    assert not bad.converged and bad.q is None


def test_integrate_and_difference_are_inverse_on_the_manifold(model):
    rng = np.random.default_rng(9)
    q0 = model.random_configuration(rng)
    q1 = model.random_configuration(rng)
    d = model.difference(q0, q1)
    q1b = model.integrate(q0, d, 1.0)
    np.testing.assert_allclose(q1b[:3], q1[:3], atol=1e-12)
    assert abs(abs(q1b[3:7] @ q1[3:7]) - 1.0) < 1e-12
    np.testing.assert_allclose(q1b[7:], q1[7:], atol=1e-12)


def test_configuration_integrate_and_difference_against_quaternion_primitives():
    """integrate / difference (on floats, the estimator's hot path) against the same operation
    composed from the quaternion module (exp_map, Hamilton product, log_map on numpy arrays) on
    random states: tiny and large rotations, h and -h (difference must take the short way)."""
    from fpr_model.model import difference_configuration, integrate_configuration

    model = load_model("3dsr")

    def integrate_ref(q, v, dt):
        out = np.array(q, dtype=float)
        out[0:3] += v[0:3] * dt
        out[3:7] = quat.normalized(quat.hamilton(quat.exp_map(v[3:6] * dt), q[3:7]))
        out[7:] += v[6:] * dt
        return out

    def difference_ref(q0, q1):
        d = np.empty(model.n_q)
        d[0:3] = q1[0:3] - q0[0:3]
        d[3:6] = quat.log_map(quat.hamilton(q1[3:7], quat.conjugate(q0[3:7])))
        d[6:] = q1[7:] - q0[7:]
        return d

    rng = np.random.default_rng(5)
    for k in range(300):
        q = model.random_configuration(rng, 1.0, 0.5)
        if k % 2:
            q[3:7] = -q[3:7]
        scale = [1e-9, 1e-5, 1e-2, 1.0, 2.5][k % 5]
        v = rng.normal(0.0, scale, model.n_q)
        dt = [0.005, 1.0][k % 2]
        q1 = integrate_configuration(q, v, dt)
        np.testing.assert_allclose(q1, integrate_ref(q, v, dt), atol=1e-15)
        np.testing.assert_allclose(model.integrate(q, v, dt), q1, rtol=0, atol=0)
        d = difference_configuration(q, q1)
        np.testing.assert_allclose(d, difference_ref(q, q1), atol=1e-12)
        np.testing.assert_allclose(model.difference(q, q1), d, rtol=0, atol=0)
        if scale * dt < 1.0:  # inside the injectivity radius: difference inverts integrate
            np.testing.assert_allclose(d, v * dt, atol=1e-12)
    bad = model.nominal_configuration()
    bad[3:7] = 0.0
    with pytest.raises(ValueError, match="normalise"):
        integrate_configuration(bad, np.zeros(model.n_q), 0.005)
