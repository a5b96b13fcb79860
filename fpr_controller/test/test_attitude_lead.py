"""Block 3 lead on the force direction (`attitude_lead_s`, supervisor's _lead_forces): the commanded
z_i runs T_l ahead of alpha_f's direction, |alpha_f,i| is kept, 0 leaves the law unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpr_controller.config import ConfigurationError, default_config
from fpr_controller.laws.cascade import CascadeController
from fpr_model.trajectory import load_trajectory


@pytest.fixture(scope="module")
def traj(model):
    return load_trajectory("ci_segment", joint_names=model.joint_names)


def _rotating_forces(t: float, w: float, mag: float) -> list[list[float]]:
    """Each drone's force tilting about world x at w [rad/s] (angle w t from vertical)."""
    a = w * t
    return [[0.0, -mag * math.sin(a), mag * math.cos(a)] for _ in range(3)]


def test_lead_runs_ahead_of_a_rotating_force_by_atan_tl_w(model, traj):
    tl, w, dt, mag = 0.15, 0.5, 0.005, 12.0
    ctrl = CascadeController(
        model, traj, default_config(model.n_q, attitude_lead_s=tl, attitude_lead_filter_s=0.02)
    )
    for k in range(200):  # 1 s: the 20 ms rate filter has settled
        out = ctrl._lead_forces(_rotating_forces(k * dt, w, mag), dt)
    t = 199 * dt
    for f in out:
        assert np.linalg.norm(f) == pytest.approx(mag, rel=1e-12)  # thrust unchanged
        angle = math.atan2(-f[1], f[2])
        # z + T_l dz/dt is atan(T_l w) ahead; the filtered difference lags by ~(filter + dt/2)
        # of rate, a constant here: only the rate's magnitude matters
        assert angle - w * t == pytest.approx(math.atan(tl * w), abs=2e-3)


def test_lead_starts_at_zero_and_resets_on_hold(model, traj):
    ctrl = CascadeController(model, traj, default_config(model.n_q, attitude_lead_s=0.15))
    f0 = _rotating_forces(0.0, 1.0, 10.0)
    np.testing.assert_allclose(ctrl._lead_forces(f0, 0.005), f0)  # no rate known yet
    ctrl._lead_forces(_rotating_forces(0.005, 1.0, 10.0), 0.005)
    assert ctrl._lead_dz is not None and max(map(abs, ctrl._lead_dz[0])) > 0.0
    ctrl._hold(1.0, 0.0, traj.sample(traj.start_s), [], math.nan)
    assert ctrl._lead_z is None and ctrl._lead_dz is None


def test_zero_lead_leaves_the_commands_unchanged(model, traj):
    q0 = traj.sample(traj.start_s).q
    outs = []
    for lead in (0.0, 0.15):
        ctrl = CascadeController(model, traj, default_config(model.n_q, attitude_lead_s=lead))
        ctrl.set_state(0.0, q0, np.zeros(model.n_q))
        ctrl.start(0.0)
        o = [ctrl.step(0.0)]
        ctrl.set_state(0.005, q0, np.zeros(model.n_q))
        o.append(ctrl.step(0.005))
        outs.append(o)
    # the first step has no rate: both agree; at rest on the first sample the force hardly moves
    np.testing.assert_allclose(outs[0][0].attitude_xyzw, outs[1][0].attitude_xyzw, atol=1e-12)
    np.testing.assert_allclose(outs[0][1].thrust_n, outs[1][1].thrust_n, rtol=1e-12)


@pytest.mark.parametrize("name", ["attitude_lead_s", "attitude_lead_filter_s"])
@pytest.mark.parametrize("bad", [-0.1, math.nan, 2.0])
def test_lead_settings_are_validated(model, name, bad):
    with pytest.raises(ConfigurationError, match=name):
        default_config(model.n_q, **{name: bad})
