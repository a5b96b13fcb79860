"""The director's touchdown test (abort step b, docs/operations.md). Pure Python, no rclpy.

The platform has touched down when, for `hold_s` of simulated time, its estimated position has
stayed within `speed_max_m_s * hold_s` of where it came to rest (its mean speed over the hold
below `speed_max_m_s`) while it was no higher than `z_max_m` (the platform's height at the
bring-up plus a margin): a robot at rest at the apex of a climb is not on the ground (seen once:
the drones were disarmed 3.4 m up). The position, not the estimated velocity: on the ground, with
no drone force known, the estimator predicts at constant velocity and its velocity estimate
wanders by +-0.06 m/s in the paper profile's MOCAP noise, so a 0.05 m/s speed test never held
(every paper flight waited out landing_timeout_s after landing); its position moves by
millimetres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass
class TouchdownDetector:
    """Feed it states with `update`; it answers True once the touchdown holds."""

    speed_max_m_s: float
    hold_s: float
    z_max_m: float
    rest_since_s: float | None = None  # simulated time the platform came to rest [s]
    rest_at_m: tuple[float, float, float] | None = None  # where it came to rest (world) [m]

    @property
    def radius_m(self) -> float:
        """How far from its rest position the platform may move during the hold [m]."""
        return self.speed_max_m_s * self.hold_s

    def update(self, t_s: float, position_m: Sequence[float] | None) -> bool:
        """One state at simulated time t_s: the platform's position [m], world frame (None: no
        fresh state, which ends any rest). True when at rest low enough for hold_s."""
        if (
            position_m is None
            or not all(math.isfinite(c) for c in position_m)  # NaN is not at rest
            or not position_m[2] <= self.z_max_m
        ):
            self.rest_since_s = self.rest_at_m = None
            return False
        p = (float(position_m[0]), float(position_m[1]), float(position_m[2]))
        if self.rest_at_m is None or math.dist(p, self.rest_at_m) > self.radius_m:
            self.rest_since_s, self.rest_at_m = t_s, p  # moved: the hold starts again here
            return False
        return t_s - self.rest_since_s >= self.hold_s
