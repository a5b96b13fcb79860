"""Unit-quaternion tools of the paper (Appendix A.1, eq. 25, eq. 33).

Storage order everywhere in fpr: (x, y, z, w), as Pinocchio and ROS messages. The paper writes
h = [eta, epsilon]: eta is the scalar part (w), epsilon the vector part (x, y, z); the functions
below name those parts. Angular velocities are expressed in the world frame (the paper's
omega in eq. A.6 and in v_q, eq. 1). Conversions to MuJoCo's or MAVLink's (w, x, y, z) order live
at those boundaries only (:func:`xyzw_to_wxyz`, :func:`wxyz_to_xyzw`).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from fpr_common.quat import hamilton_xyzw

IDENTITY_XYZW = np.array([0.0, 0.0, 0.0, 1.0])


def _floats(v) -> list[float]:
    return v.tolist() if isinstance(v, np.ndarray) else [float(c) for c in v]


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors; np.cross costs ~10x more on such small arrays (hot control loop)."""
    a0, a1, a2 = _floats(a)
    b0, b1, b2 = _floats(b)
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def eta(h_xyzw: np.ndarray) -> float:
    """Scalar part eta (w)."""
    return float(h_xyzw[3])


def epsilon(h_xyzw: np.ndarray) -> np.ndarray:
    """Vector part epsilon (x, y, z)."""
    return np.asarray(h_xyzw[:3])


def from_parts(eta_: float, eps: np.ndarray) -> np.ndarray:
    """[eta, epsilon] -> (x, y, z, w)."""
    return np.array([eps[0], eps[1], eps[2], eta_])


def xyzw_to_wxyz(h_xyzw: np.ndarray) -> np.ndarray:
    """(x, y, z, w) -> (w, x, y, z), for MuJoCo and MAVLink."""
    return np.array([h_xyzw[3], h_xyzw[0], h_xyzw[1], h_xyzw[2]])


def wxyz_to_xyzw(h_wxyz: np.ndarray) -> np.ndarray:
    """(w, x, y, z) -> (x, y, z, w)."""
    return np.array([h_wxyz[1], h_wxyz[2], h_wxyz[3], h_wxyz[0]])


def normalized(h_xyzw: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(h_xyzw))
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError(f"cannot normalise quaternion {h_xyzw!r}")
    return np.asarray(h_xyzw, dtype=float) / n


def is_unit(h_xyzw: np.ndarray, tol: float = 1e-6) -> bool:
    """True for a finite quaternion of norm 1 within `tol` (eq. A.1)."""
    h = np.asarray(h_xyzw, dtype=float)
    return h.shape == (4,) and bool(np.all(np.isfinite(h))) and abs(h @ h - 1.0) <= 2 * tol


def conjugate(h_xyzw: np.ndarray) -> np.ndarray:
    """h_bar = [eta, -epsilon]: the inverse rotation of a unit quaternion."""
    return np.array([-h_xyzw[0], -h_xyzw[1], -h_xyzw[2], h_xyzw[3]])


def hamilton(h1_xyzw: np.ndarray, h2_xyzw: np.ndarray) -> np.ndarray:
    """Hamilton product h1 o h2 (eq. A.3): [eta1 eta2 - eps1.eps2, eta1 eps2 + eta2 eps1 +
    eps1 x eps2]; rotation h1 followed, in h1's frame, by h2 (fpr_common.quat.hamilton_xyzw,
    the one product, as an array)."""
    return np.array(hamilton_xyzw(_floats(h1_xyzw), _floats(h2_xyzw)))


def delta_epsilon(h1_xyzw: np.ndarray, h2_xyzw: np.ndarray) -> np.ndarray:
    """Vector part of h1 o h2_bar (eq. 25): -eta1 eps2 + eta2 eps1 - eps1 x eps2.

    Zero iff h1 and h2 are the same rotation (up to sign). For the error of eq. 27 call it as
    delta_epsilon(h_desired, h): it is then about half the world-frame rotation vector from h to
    h_desired, for small errors.
    """
    x1, y1, z1, w1 = _floats(h1_xyzw)
    x2, y2, z2, w2 = _floats(h2_xyzw)
    return np.array(
        [
            -w1 * x2 + w2 * x1 - (y1 * z2 - z1 * y2),
            -w1 * y2 + w2 * y1 - (z1 * x2 - x1 * z2),
            -w1 * z2 + w2 * z1 - (x1 * y2 - y1 * x2),
        ]
    )


def rotate(h_xyzw: np.ndarray, p: np.ndarray) -> np.ndarray:
    """h o [0, p] o h_bar (eq. A.4), computed without building quaternions."""
    e, w = h_xyzw[:3], h_xyzw[3]
    t = 2.0 * cross3(e, p)
    return p + w * t + cross3(e, t)


def z_axis(h_xyzw) -> tuple[float, float, float]:
    """The frame's z axis in the world: the third column of to_matrix(h / |h|), from h itself
    (every entry is quadratic in h), in plain floats for per-message use. Raises ValueError for
    a zero or non-finite quaternion, like normalized()."""
    x, y, z, w = (float(c) for c in h_xyzw)
    n2 = x * x + y * y + z * z + w * w
    if not (math.isfinite(n2) and n2 > 1e-24):
        raise ValueError(f"cannot normalise quaternion {tuple(h_xyzw)!r}")
    s = 2.0 / n2
    return (s * (x * z + y * w), s * (y * z - x * w), 1.0 - s * (x * x + y * y))


def to_matrix(h_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (frame -> world)."""
    x, y, z, w = h_xyzw
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def from_matrix(r: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) of a rotation matrix, with eta >= 0.

    Eq. 33 divides by sqrt(trace + 1), which loses accuracy as the rotation approaches 180 deg
    (trace -> -1); the other three branches (largest diagonal element) keep it exact there.
    """
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)  # eq. 33
        w = 0.25 * s
        x = (r[2, 1] - r[1, 2]) / s
        y = (r[0, 2] - r[2, 0]) / s
        z = (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] >= r[1, 1] and r[0, 0] >= r[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + r[0, 0] - r[1, 1] - r[2, 2], 0.0))
        x = 0.25 * s
        w = (r[2, 1] - r[1, 2]) / s
        y = (r[0, 1] + r[1, 0]) / s
        z = (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] >= r[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + r[1, 1] - r[0, 0] - r[2, 2], 0.0))
        y = 0.25 * s
        w = (r[0, 2] - r[2, 0]) / s
        x = (r[0, 1] + r[1, 0]) / s
        z = (r[1, 2] + r[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 + r[2, 2] - r[0, 0] - r[1, 1], 0.0))
        z = 0.25 * s
        w = (r[1, 0] - r[0, 1]) / s
        x = (r[0, 2] + r[2, 0]) / s
        y = (r[1, 2] + r[2, 1]) / s
    h = np.array([x, y, z, w])
    if w < 0.0:
        h = -h
    return h / np.linalg.norm(h)


def hdot_from_omega(h_xyzw: np.ndarray, omega_world: np.ndarray) -> np.ndarray:
    """dh/dt from the world-frame angular velocity (eq. A.6, first line): 1/2 [0, omega] o h."""
    e, n = h_xyzw[:3], h_xyzw[3]
    w_dot = -0.5 * (e @ omega_world)
    v_dot = 0.5 * (n * omega_world - cross3(e, omega_world))
    return np.array([v_dot[0], v_dot[1], v_dot[2], w_dot])


def omega_from_hdot(h_xyzw: np.ndarray, hdot_xyzw: np.ndarray) -> np.ndarray:
    """World-frame angular velocity from dh/dt (eq. A.6, second line):
    omega = 2 [-eps, eta 1 + eps^x] hdot."""
    e, n = h_xyzw[:3], h_xyzw[3]
    return 2.0 * (-e * hdot_xyzw[3] + n * hdot_xyzw[:3] + cross3(e, hdot_xyzw[:3]))


def exp_map(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of the rotation vector `rotvec` [rad] (axis * angle)."""
    return np.asarray(pin.exp3_quat(np.asarray(rotvec, dtype=float)))


def log_map(h_xyzw: np.ndarray) -> np.ndarray:
    """Rotation vector [rad] of a unit quaternion, on the short way (angle in [0, pi])."""
    h = h_xyzw if h_xyzw[3] >= 0.0 else -h_xyzw
    e = h[:3]
    s = float(np.linalg.norm(e))
    if s < 1e-12:
        return 2.0 * e
    return e * (2.0 * math.atan2(s, h[3]) / s)


def rpy_to_quat(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Roll/pitch/yaw, R = Rz(yaw) Ry(pitch) Rx(roll) (ROS, the paper's Fig. 8) -> (x, y, z, w)."""
    return from_matrix(pin.rpy.rpyToMatrix(roll_rad, pitch_rad, yaw_rad))


def quat_to_rpy(h_xyzw: np.ndarray) -> np.ndarray:
    """Unit quaternion -> (roll, pitch, yaw) [rad], pitch in [-pi/2, pi/2]."""
    return np.asarray(pin.rpy.matrixToRpy(to_matrix(h_xyzw)))
