"""The quaternion product, once for every package: fpr_model.quaternion, the relay's frame
conversions and fpr_sim's emulated autopilot use it. Plain floats (no numpy, no rclpy): here in
fpr_common because the relay's onboard install has fpr_common but not fpr_model (Pinocchio).
"""

from __future__ import annotations

from collections.abc import Sequence


def hamilton_xyzw(
    a_xyzw: Sequence[float], b_xyzw: Sequence[float]
) -> tuple[float, float, float, float]:
    """Hamilton product a o b of two (x, y, z, w) quaternions (paper eq. A.3):
    [eta_a eta_b - eps_a.eps_b, eta_a eps_b + eta_b eps_a + eps_a x eps_b]. As rotations: b
    first, then a (a followed, in a's frame, by b)."""
    x1, y1, z1, w1 = a_xyzw
    x2, y2, z2, w2 = b_xyzw
    return (
        w1 * x2 + w2 * x1 + y1 * z2 - z1 * y2,
        w1 * y2 + w2 * y1 + z1 * x2 - x1 * z2,
        w1 * z2 + w2 * z1 + x1 * y2 - y1 * x2,
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
    )
