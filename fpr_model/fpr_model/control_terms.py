"""What the computed-torque law needs, in one pass: the drone positions xi (eq. 2-3), J (eq. 9) and
the generalized force M(q) dv_q + c(q, v_q) for a given acceleration dv_q (the right-hand side of
eq. 29/30), in the paper's coordinates.

:meth:`FprModel.evaluate` builds M (crba), c, Jdot v_q and xi_dot, and the law then forms
M dv + c with two more products. The controller knows dv (= alpha_dv, eq. 28) before it needs the
model, so one recursive Newton-Euler pass with that acceleration gives M dv + c directly: with
v_pin = T v_q and a_pin = T dv_q + b (b = -omega_b x v_b, see fpr_model.model),
    rnea(q, v_pin, a_pin) = M_pin (T dv + b) + nle_pin,   T^T rnea(...) = M dv + c.
About half the cost of evaluate() on the 3-DSR; equality with evaluate() is tested.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from fpr_model.model import LWA, FprModel


@dataclass
class ControlTerms:
    """xi: (n, 3) drone CoM positions, world [m]; J: (3n, n_q); tau: (n_q,) M dv + c."""

    xi: np.ndarray
    J: np.ndarray
    tau: np.ndarray


def control_terms(model: FprModel, q: np.ndarray, v: np.ndarray, dv: np.ndarray) -> ControlTerms:
    """xi, J and M(q) dv + c(q, v) (eq. 2, 9, 23) at (q, v_q) for the acceleration dv_q. Uses the
    model's Pinocchio data and buffers like evaluate() (not thread-safe). q must be valid
    (validate_state)."""
    buf = model._buf
    m, d, T, JM, n = buf.model, buf.data, buf.T, buf.JM, buf.n
    buf.set_rotation(q[3:7])  # T: v_pin = T v_q
    v_pin = T.dot(v)  # ndarray.dot: less call overhead than @ at this size
    u0, u1, u2, w0, w1, w2 = v_pin[0:6].tolist()
    a_pin = T.dot(dv)
    a_pin[0] -= w1 * u2 - w2 * u1  # + b = -omega_b x v_b
    a_pin[1] -= w2 * u0 - w0 * u2
    a_pin[2] -= w0 * u1 - w1 * u0
    tau = pin.rnea(m, d, q, v_pin, a_pin).dot(T)  # T^T rnea
    pin.computeJointJacobians(m, d, q)  # placements and joint Jacobians (rnea skips data.oMi)
    for f, rows in buf.tip_rows:
        JM[rows] = pin.getFrameJacobian(m, d, f, LWA)[:3]
    J = JM[: buf.n3].dot(T)
    # eq. 9: J's platform-rotation columns are -[xi_i - xi_p]x (as in evaluate())
    xi = J.take(buf.r_index).reshape(n, 3)
    xi += q[0:3]
    return ControlTerms(xi=xi, J=J, tau=tau)
