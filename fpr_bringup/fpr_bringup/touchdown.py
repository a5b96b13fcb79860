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

Without a state estimate (estimator or MOCAP gone) the director feeds the same detector the
drones' own position estimates (their autopilots' LOCAL_POSITION_NED, through the relays): the
mean of each drone's offset from where it was at the bring-up (:func:`mean_offset_m`), with
`z_max_m` the height margin itself. Offsets, because an autopilot's local origin is its own.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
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


def mean_offset_m(
    positions_m: Mapping[int, Sequence[float]], reference_m: Mapping[int, Sequence[float]]
) -> tuple[float, float, float] | None:
    """Mean over the drones in both mappings (drone index -> position [m]) of position minus
    reference; drones with a non-finite coordinate in either are left out. None when none is
    left (the touchdown cannot be seen from the drones)."""
    offsets = [
        [float(p) - float(r) for p, r in zip(positions_m[i], reference_m[i], strict=True)]
        for i in sorted(positions_m.keys() & reference_m.keys())
        if all(math.isfinite(c) for c in (*positions_m[i], *reference_m[i]))
    ]
    if not offsets:
        return None
    x, y, z = (sum(c) / len(offsets) for c in zip(*offsets, strict=True))
    return (x, y, z)
