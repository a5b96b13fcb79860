"""The error state's transition and process noise (process_model.py) are the closed forms of the
kinematic model and of white acceleration integrated over dt; the cache stays bounded."""

from __future__ import annotations

import numpy as np

from fpr_estimator.process_model import (
    BoundedCache,
    kinematic_transition,
    white_acceleration_noise,
)


def test_transition_integrates_velocity_and_disturbance_over_dt():
    n, dt = 2, 0.01
    F = kinematic_transition(3 * n + 1, n, dt, b_drives_v=True)
    x = np.array([1.0, 2.0, 0.5, -0.5, 3.0, 4.0, 7.0])  # dq, dv, db, dkappa
    y = F.dot(x)
    np.testing.assert_allclose(y[:n], x[:n] + dt * x[n : 2 * n] + 0.5 * dt**2 * x[2 * n : 3 * n])
    np.testing.assert_allclose(y[n : 2 * n], x[n : 2 * n] + dt * x[2 * n : 3 * n])
    np.testing.assert_array_equal(y[2 * n :], x[2 * n :])
    # without a force input b does not drive v: the disturbance columns stay zero
    F0 = kinematic_transition(3 * n, n, dt, b_drives_v=False)
    assert not F0[: 2 * n, 2 * n :].any()
    np.testing.assert_array_equal(F0[2 * n :, 2 * n :], np.eye(n))


def test_noise_is_integrated_white_acceleration_and_random_walks():
    n, dt = 2, 0.02
    qa = np.array([0.5, 2.0])
    Q = white_acceleration_noise(
        3 * n + 1, n, dt, qa, disturbance_density=0.3, force_scale_density=0.1
    )
    for i in range(n):
        block = Q[np.ix_([i, n + i], [i, n + i])]
        np.testing.assert_allclose(
            block, qa[i] * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        )
        assert Q[2 * n + i, 2 * n + i] == 0.3**2 * dt
    assert Q[-1, -1] == 0.1**2 * dt
    np.testing.assert_array_equal(Q, Q.T)
    assert np.all(np.linalg.eigvalsh(Q) >= -1e-18)
    # no b nor kappa state: only the acceleration blocks
    Q2 = white_acceleration_noise(2 * n, n, dt, qa)
    np.testing.assert_array_equal(Q2, Q[: 2 * n, : 2 * n])


def test_cache_empties_itself_when_full():
    c = BoundedCache(limit=3)
    for k in range(4):
        assert c.put(k, k * 10) == k * 10
    assert len(c) == 4
    c.put(99, 1)
    assert dict(c) == {99: 1}
