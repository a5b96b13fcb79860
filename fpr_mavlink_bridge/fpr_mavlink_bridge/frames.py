"""Attitude conversions between ROS (world ENU, body FLU) and PX4 (world NED, body FRD).

Pure Python (numpy, and fpr_common's quaternion product): the relay and fpr_sim's emulated
autopilot import this one module so they cannot disagree about frames.

Conventions:
- Inside fpr, quaternions are (x, y, z, w), the order of ROS messages and Pinocchio.
- MAVLink (SET_ATTITUDE_TARGET.q, ATTITUDE_QUATERNION.q1..q4) is (w, x, y, z).
- An attitude quaternion q_world_body rotates body-frame vectors into the world frame.

The change of frames is a fixed rotation on each side:
  R_ned_frd = R_NED_ENU @ R_enu_flu @ R_FLU_FRD
with R_NED_ENU swapping x/y and flipping z (a half turn about (1, 1, 0)/sqrt 2) and R_FLU_FRD
flipping y and z (a half turn about x). Both are their own inverse.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from fpr_common.quat import hamilton_xyzw

_S = math.sqrt(0.5)
# Half turn about (1, 1, 0)/sqrt(2): maps ENU vectors to NED and back, (x, y, z, w).
Q_NED_ENU_XYZW: tuple[float, float, float, float] = (_S, _S, 0.0, 0.0)
# Half turn about x: maps FRD vectors to FLU and back, (x, y, z, w).
Q_FLU_FRD_XYZW: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


def quat_canonical_xyzw(q: Sequence[float]) -> tuple[float, float, float, float]:
    """The same rotation with w >= 0, so that equal attitudes give equal numbers on the wire."""
    x, y, z, w = (float(v) for v in q)
    if w < 0.0:
        return (-x, -y, -z, -w)
    return (x, y, z, w)


def xyzw_to_wxyz(q_xyzw: Sequence[float]) -> tuple[float, float, float, float]:
    """Reorder (x, y, z, w) -> (w, x, y, z); the MAVLink boundary only."""
    x, y, z, w = q_xyzw
    return (float(w), float(x), float(y), float(z))


def wxyz_to_xyzw(q_wxyz: Sequence[float]) -> tuple[float, float, float, float]:
    """Reorder (w, x, y, z) -> (x, y, z, w); the MAVLink boundary only."""
    w, x, y, z = q_wxyz
    return (float(x), float(y), float(z), float(w))


def q_enu_flu_to_ned_frd_xyzw(
    q_enu_flu_xyzw: Sequence[float],
) -> tuple[float, float, float, float]:
    """Attitude of body FLU in world ENU -> attitude of body FRD in world NED, both (x, y, z, w)."""
    q = hamilton_xyzw(Q_NED_ENU_XYZW, hamilton_xyzw(q_enu_flu_xyzw, Q_FLU_FRD_XYZW))
    return quat_canonical_xyzw(q)


def q_ned_frd_to_enu_flu_xyzw(
    q_ned_frd_xyzw: Sequence[float],
) -> tuple[float, float, float, float]:
    """Attitude of body FRD in world NED -> attitude of body FLU in world ENU, both (x, y, z, w)."""
    # Both fixed rotations are half turns, hence their own inverses.
    q = hamilton_xyzw(Q_NED_ENU_XYZW, hamilton_xyzw(q_ned_frd_xyzw, Q_FLU_FRD_XYZW))
    return quat_canonical_xyzw(q)


def q_enu_flu_xyzw_to_ned_frd_wxyz(
    q_enu_flu_xyzw: Sequence[float],
) -> tuple[float, float, float, float]:
    """ROS attitude (ENU/FLU, x y z w) -> MAVLink attitude (NED/FRD, w x y z), w >= 0."""
    return xyzw_to_wxyz(q_enu_flu_to_ned_frd_xyzw(q_enu_flu_xyzw))


def q_ned_frd_wxyz_to_enu_flu_xyzw(
    q_ned_frd_wxyz: Sequence[float],
) -> tuple[float, float, float, float]:
    """MAVLink attitude (NED/FRD, w x y z) -> ROS attitude (ENU/FLU, x y z w), w >= 0."""
    return q_ned_frd_to_enu_flu_xyzw(wxyz_to_xyzw(q_ned_frd_wxyz))


def rotation_matrix_xyzw(q_xyzw: Sequence[float]) -> np.ndarray:
    """3x3 rotation matrix of a unit (x, y, z, w) quaternion (body vectors -> world)."""
    x, y, z, w = (float(v) for v in q_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def yaw_ned_frd_rad(q_ned_frd_wxyz: Sequence[float]) -> float:
    """Heading [rad] about NED +z (down) of a NED/FRD attitude (w, x, y, z): PX4's yaw."""
    w, x, y, z = q_ned_frd_wxyz
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def yaw_enu_to_ned_rad(yaw_enu_rad: float) -> float:
    """Heading about ENU +z (from east, anticlockwise) -> about NED +z (from north, clockwise)."""
    return math.remainder(math.pi / 2.0 - yaw_enu_rad, 2.0 * math.pi)


def vector_ned_to_enu(v_ned: Sequence[float]) -> tuple[float, float, float]:
    """A world-frame vector (position [m], velocity [m/s]) from NED (north, east, down) to ENU
    (east, north, up): x and y swap, z flips. Its own inverse."""
    return (float(v_ned[1]), float(v_ned[0]), -float(v_ned[2]))


def vector_enu_to_ned(v_enu: Sequence[float]) -> tuple[float, float, float]:
    """A world-frame vector from ENU to NED (the swap and flip of :func:`vector_ned_to_enu`)."""
    return vector_ned_to_enu(v_enu)
