"""The director's touchdown test (abort step b, docs/operations.md). Pure Python, no rclpy.

The platform has touched down when its estimated speed has stayed below `speed_max_m_s` for
`hold_s` of simulated time while it was no higher than `z_max_m` (the platform's height at the
bring-up plus a margin): a robot at rest at the apex of a climb is not on the ground (seen once:
the drones were disarmed 3.4 m up).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class TouchdownDetector:
    """Feed it states with `update`; it answers True once the touchdown holds."""

    speed_max_m_s: float
    hold_s: float
    z_max_m: float
    rest_since_s: float | None = None  # simulated time the platform came to rest [s]

    def update(self, t_s: float, z_m: float | None, speed_m_s: float | None) -> bool:
        """One state at simulated time t_s: platform height [m] and speed [m/s], world frame
        (None: no fresh state, which ends any rest). True when at rest low enough for hold_s."""
        if (
            z_m is None
            or speed_m_s is None
            or not speed_m_s < self.speed_max_m_s  # NaN is not at rest
            or not z_m <= self.z_max_m
        ):
            self.rest_since_s = None
            return False
        if self.rest_since_s is None:
            self.rest_since_s = t_s
        return t_s - self.rest_since_s >= self.hold_s
