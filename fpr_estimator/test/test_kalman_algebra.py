"""kalman_algebra's compiled covariance prediction and correction against the numpy formulas
they replace (kalman.py's, which test_kalman_fast.py compares with filterpy)."""

import numpy as np
import pytest
from scipy.linalg.lapack import dposv

from fpr_estimator import kalman_algebra as ka
from fpr_estimator.process_model import kinematic_transition, white_acceleration_noise

N, DIM = 9, 27


def _spd(rng, d):
    A = rng.normal(size=(d, d))
    return A @ A.T + d * np.eye(d)


def _kinematic_f(rng):
    F = kinematic_transition(DIM, N, 0.005, True)
    w = rng.normal(size=3)
    F[3, 4], F[3, 5], F[4, 5] = -0.005 * w[2], 0.005 * w[1], -0.005 * w[0]
    F[4, 3], F[5, 3], F[5, 4] = 0.005 * w[2], -0.005 * w[1], 0.005 * w[0]
    return F


@pytest.mark.parametrize("dense", [False, True])
def test_predict_covariance_is_f_p_ft_plus_q(dense):
    rng = np.random.default_rng(1)
    P = _spd(rng, DIM)
    F = rng.normal(size=(DIM, DIM)) if dense else _kinematic_f(rng)
    Q = white_acceleration_noise(DIM, N, 0.005, np.full(N, 0.01), 0.5)
    got = ka.predict_covariance(P, F, Q)
    np.testing.assert_allclose(got, F.dot(P).dot(F.T) + Q, rtol=1e-12, atol=1e-12)
    assert got is not P and got.flags.c_contiguous


def _numpy_correction(P, R, y):
    """kalman.py's correction before kalman_algebra (dposv, Joseph form, symmetrised)."""
    rhs = np.asfortranarray(np.column_stack([y, P[:N, :]]))
    _, X, info = dposv(P[:N, :N] + R, rhs)
    assert info == 0
    d2 = float(y.dot(X[:, 0]))
    K = X[:, 1:].T
    AP = P - K.dot(P[:N, :])
    Pn = AP - (AP[:, :N] - K.dot(R)).dot(K.T)
    return d2, K.dot(y), 0.5 * (Pn + Pn.T)


def test_correct_covariance_is_the_joseph_update():
    rng = np.random.default_rng(2)
    for _ in range(5):
        P, R = _spd(rng, DIM) * 1e-4, _spd(rng, N) * 1e-6
        y = rng.normal(size=N) * 1e-3
        status, d2, dx, Pn = ka.correct_covariance(P, R, y, np.inf)
        assert status == ka.ACCEPTED
        d2_ref, dx_ref, P_ref = _numpy_correction(P, R, y)
        assert d2 == pytest.approx(d2_ref, rel=1e-10)
        np.testing.assert_allclose(dx, dx_ref, rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(Pn, P_ref, rtol=1e-9, atol=1e-18)
        assert np.array_equal(Pn, Pn.T)


def test_correct_covariance_refuses_what_it_cannot_fuse():
    rng = np.random.default_rng(3)
    P, R = _spd(rng, DIM), _spd(rng, N)
    y = rng.normal(size=N)
    d2 = ka.correct_covariance(P, R, y, np.inf)[1]
    status, d2_gated, dx, Pn = ka.correct_covariance(P, R, y, 0.5 * d2)
    assert status == ka.OUTSIDE_GATE and d2_gated == d2 and dx.size == 0 and Pn.size == 0
    bad = P.copy()
    bad[:N, :N] = -np.eye(N) - R  # S = P[:n, :n] + R not positive definite
    status, d2_bad = ka.correct_covariance(bad, R, y, np.inf)[:2]
    assert status == ka.NOT_POSITIVE_DEFINITE and np.isnan(d2_bad)
    nan_p = P.copy()
    nan_p[DIM - 1, DIM - 1] = np.nan  # outside the measured block: only the result shows it
    assert ka.correct_covariance(nan_p, R, y, np.inf)[0] == ka.NOT_FINITE
    y_nan = y.copy()
    y_nan[0] = np.nan
    assert ka.correct_covariance(P, R, y_nan, np.inf)[0] == ka.OUTSIDE_GATE  # NaN fails the gate


def test_wrong_array_types_are_refused():
    rng = np.random.default_rng(4)
    P, F = _spd(rng, DIM), np.eye(DIM)
    with pytest.raises(TypeError):
        ka.predict_covariance(np.asfortranarray(P + np.triu(P, 1)), F, P)  # not C-contiguous
    with pytest.raises(TypeError):
        ka.predict_covariance(P.astype(np.float32), F, P)
