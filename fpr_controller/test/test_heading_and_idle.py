"""Default drone heading from the leg mounts (continuous when a leg swings past the vertical) and
the closed-loop IDLE output (`idle_output: hold`)."""

from __future__ import annotations

import math

import numpy as np

from fpr_controller.blocks import heading_vectors, mount_heading_vectors
from fpr_controller.config import default_config
from fpr_controller.laws.cascade import CascadeController
from fpr_controller.supervisor import STATE_IDLE
from fpr_model import quaternion as quat
from fpr_model.trajectory import load_trajectory


def _pitched(model, leg1_deg: float) -> np.ndarray:
    """Table 2 near 65-70 s: platform pitched -30 deg, leg 1 raised to leg1_deg."""
    return model.make_configuration(
        [0.0, 0.0, 2.5],
        quat.rpy_to_quat(0.0, math.radians(-30.0), 0.0),
        np.radians([leg1_deg, -54.4, -54.4]),
    )


def test_mount_heading_does_not_flip_when_a_leg_passes_the_vertical(model):
    before, after = _pitched(model, -54.4), _pitched(model, -71.6)
    xi_b, xi_a = model.tip_positions(before), model.tip_positions(after)
    # on the way to Table 2's 65-70 s pose, drone 1 crosses above the platform centre
    assert (xi_b[0, 0] - before[0]) * (xi_a[0, 0] - after[0]) < 0.0
    old_b, old_a = heading_vectors(xi_b, before[0:3], 0.0), heading_vectors(xi_a, after[0:3], 0.0)
    assert old_b[0] @ old_a[0] < -0.99  # the drone-direction heading turns 180 deg
    new_b = mount_heading_vectors(model, before, xi_b, 0.0)
    new_a = mount_heading_vectors(model, after, xi_a, 0.0)
    np.testing.assert_allclose(new_b, new_a, atol=1e-12)  # leg mounts did not move
    np.testing.assert_allclose(new_b[0], [1.0, 0.0, 0.0], atol=1e-12)  # leg 1's radial, +x
    # level platform: the same as the drone direction (radial legs), rotated by the offset
    q0 = model.nominal_configuration()
    xi0 = model.tip_positions(q0)
    np.testing.assert_allclose(
        mount_heading_vectors(model, q0, xi0, 0.4), heading_vectors(xi0, q0[0:3], 0.4), atol=1e-9
    )


def test_idle_hold_is_closed_loop_on_the_first_sample(model):
    traj = load_trajectory("ci_segment", joint_names=model.joint_names)
    q0 = traj.sample(traj.start_s).q
    low = q0.copy()
    low[2] -= 0.05  # 5 cm below the first sample
    outs = {}
    for mode in ("hover", "hold"):
        c = CascadeController(model, traj, default_config(model.n_q, idle_output=mode))
        c.set_state(0.0, low, np.zeros(model.n_q))
        outs[mode] = c.step(0.0)
        assert outs[mode].state == STATE_IDLE
    # open loop: the hover thrusts of q0 whatever the state; closed loop: pushes back up
    hover = np.linalg.norm(model.hover_forces(q0).reshape(3, 3), axis=1)
    np.testing.assert_allclose(outs["hover"].thrust_n, hover, rtol=1e-9)
    assert np.all(outs["hold"].thrust_n > hover + 0.1)
