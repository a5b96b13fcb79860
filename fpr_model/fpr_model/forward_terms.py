"""The forward dynamics dv_q = M^-1 (J^T f - c) (eq. 23) in one articulated-body pass, for the
estimator's prediction (it runs every 5 ms step).

:meth:`FprModel.forward_dynamics` needs :meth:`FprModel.evaluate` (crba for M, rnea for c, Jdot v
and xi_dot it does not use) and a dense solve. In Pinocchio's coordinates (v_pin = T v_q,
a_pin = T dv_q + b with b = -omega_b x v_b, see fpr_model.model), eq. 23 reads
M_pin a_pin + nle_pin = J_pin^T f, so
    dv_q = T^T (aba(q, v_pin, J_pin^T f) - b)        (T orthogonal: T^-1 = T^T).
About a third of evaluate() + forward_dynamics() on the 3-DSR; equality is tested.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pinocchio as pin

from fpr_model.model import LWA, FprModel


def _prepare(
    model: FprModel, q: np.ndarray, v: np.ndarray
) -> tuple[np.ndarray, tuple[float, float, float]]:
    """Fill the model's T (paper -> Pinocchio velocity coordinates) and tip Jacobians JM at q;
    return v_pin = T v_q and omega_b x v_b, to add to a_pin's linear part (a_pin - b with
    b = -omega_b x v_b)."""
    buf = model._buf
    m, d, T, JM = buf.model, buf.data, buf.T, buf.JM
    buf.set_rotation(q[3:7])
    v_pin = T.dot(v)  # ndarray.dot: less call overhead than @ at this size
    u0, u1, u2, w0, w1, w2 = v_pin[0:6].tolist()
    # each tip's Jacobian from its support's kinematics, one call a tip: one Pinocchio binding
    # fewer than computeJointJacobians + getFrameJacobian (each binding's first call in a step
    # refills its caches), the same to rounding
    for fr, rows in buf.tip_rows:
        JM[rows] = pin.computeFrameJacobian(m, d, q, fr, LWA)[:3]
    return v_pin, (w1 * u2 - w2 * u1, w2 * u0 - w0 * u2, w0 * u1 - w1 * u0)


def forward_acceleration(
    model: FprModel, q: np.ndarray, v: np.ndarray, f: np.ndarray
) -> np.ndarray:
    """dv_q (n_q) of eq. 23 at (q, v_q) for the drone forces f (3n, world, N), paper
    coordinates (world-frame linear and angular platform acceleration, joint accelerations).
    Uses the model's Pinocchio data and buffers like evaluate() (not thread-safe). q must be
    valid (validate_state); raises ValueError when the result is not finite."""
    buf = model._buf
    v_pin, bias = _prepare(model, q, v)
    a = pin.aba(buf.model, buf.data, q, v_pin, f.dot(buf.JM[: f.shape[0]]))  # tau = J_pin^T f
    a[0:3] += bias
    a = a.dot(buf.T)  # T^T (a_pin - b)
    if not math.isfinite(float(a.sum())):  # one reduction: NaN or Inf anywhere
        raise ValueError("forward dynamics produced a non-finite acceleration")
    return a


def forward_acceleration_force_gain(
    model: FprModel, q: np.ndarray, v: np.ndarray, f: np.ndarray, scale: float
) -> tuple[np.ndarray, np.ndarray]:
    """dv_q of eq. 23 for the forces scale * f, and its derivative with respect to the scale,
    g = M^-1 J^T f (n_q each, paper coordinates): the estimator's force-effectiveness state
    (a thrust that is a fraction of the commanded one: battery sag, thrust curve, payload).
    ABA is affine in the joint torque, so g is the difference of a second pass at zero torque.
    Same buffers and conditions as forward_acceleration."""
    buf = model._buf
    m, d, T = buf.model, buf.data, buf.T
    v_pin, bias = _prepare(model, q, v)
    tau = f.dot(buf.JM[: f.shape[0]])
    a_free = pin.aba(m, d, q, v_pin, np.zeros_like(tau))
    g = (pin.aba(m, d, q, v_pin, tau) - a_free).dot(T)
    a_free[0:3] += bias
    a = a_free.dot(T) + scale * g
    if not math.isfinite(float(a.sum() + g.sum())):
        raise ValueError("forward dynamics produced a non-finite acceleration")
    return a, g


def force_acceleration_map(
    model: FprModel, q: np.ndarray, v: np.ndarray, prepared: bool = False
) -> np.ndarray:
    """G = M^-1 J^T (n_q x 3n, eq. 23) at q, paper coordinates: the derivative of dv_q with
    respect to the drone forces f (world, N); the estimator's force-shaped disturbance noise.
    From Pinocchio's ABA-based M_pin^-1 (computeMinverse): G = T^T M_pin^-1 J_pin^T, about half
    of evaluate() plus a dense solve. `prepared`: forward_acceleration(_force_gain) has just
    run at this (q, v), so T and the tip Jacobians are current. Same buffers and conditions as
    forward_acceleration."""
    buf = model._buf
    if not prepared:
        _prepare(model, q, v)
    m_inv = pin.computeMinverse(buf.model, buf.data, q)  # only its upper triangle is filled
    lower = _lower_indices(m_inv.shape[0])
    # mirrored in place (np.triu twice cost ~10 us of Python a call, a third of the rest)
    m_inv[lower] = m_inv.T[lower]
    return buf.T.T.dot(m_inv).dot(buf.JM[: 3 * model.n].T)


@functools.cache
def _lower_indices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of an n x n matrix's strict lower triangle."""
    return np.tril_indices(n, -1)
