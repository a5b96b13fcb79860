"""control_terms (one RNEA with the commanded acceleration) equals evaluate(): xi, J and
M dv + c, at random configurations, velocities and accelerations (any platform attitude)."""

from __future__ import annotations

import numpy as np

from fpr_model.control_terms import control_terms
from fpr_model.description import load_description
from fpr_model.model import FprModel


def test_control_terms_equal_evaluate():
    model = FprModel(load_description("3dsr"))
    rng = np.random.default_rng(21)
    for _ in range(50):
        q = model.random_configuration(rng, spread_rad=1.0, spread_m=1.0)
        v = rng.normal(0.0, 1.0, model.n_q)
        dv = rng.normal(0.0, 3.0, model.n_q)
        ct = control_terms(model, q, v, dv)
        ev = model.evaluate(q, v)
        np.testing.assert_allclose(ct.xi, ev.xi, rtol=0, atol=1e-14)
        np.testing.assert_allclose(ct.J, ev.J, rtol=0, atol=1e-14)
        want = ev.M @ dv + ev.c
        np.testing.assert_allclose(ct.tau, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    # dv = 0, v = 0: the static generalized force (gravity) as evaluate's c
    q = model.nominal_configuration()
    z = np.zeros(model.n_q)
    np.testing.assert_allclose(
        control_terms(model, q, z, z).tau, model.evaluate(q, z).c, rtol=1e-13, atol=1e-12
    )
