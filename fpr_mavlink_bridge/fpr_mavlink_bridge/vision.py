"""External vision for PX4: the drone's MOCAP pose as MAVLink ODOMETRY, stamped in PX4's time.

PX4's own EKF heading drifts from the world frame (measured on PX4 SITL: up to 14 deg in the
first 30 s); every attitude set-point is then turned by that error. Feeding the MOCAP pose to
EKF2 (external vision: EKF2_EV_CTRL, EKF2_HGT_REF) ties PX4's frame to the world's.

- Frames: the MOCAP pose is world ENU / body FLU; ODOMETRY carries NED / FRD
  (frame_id MAV_FRAME_LOCAL_NED, child_frame_id MAV_FRAME_BODY_FRD), through frames.py.
- Time: ODOMETRY.time_usec is the exposure time on the relay's clock [us]; PX4 maps it into its
  boot clock (mavlink_receiver: timestamp_sample = sync_stamp(time_usec)) with the offset it
  learns from TIMESYNC, whose requests (tc1 = 0) the relay answers with its clock. The relay's
  own TimeSync runs the exchange the other way (PX4 answers tc1 = its time [ns], ts1 = ours
  echoed): the offset and round trip it reports, and no vision is sent before PX4 answered.
- estimator_type VISION: PX4 publishes ODOMETRY typed MOCAP to vehicle_mocap_odometry, which
  EKF2 does not read; VISION goes to vehicle_visual_odometry, EKF2's external vision.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

from fpr_mavlink_bridge import frames

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
MAV_ESTIMATOR_TYPE_VISION = 2


class TimeSync:
    """Offset between our clock and PX4's boot clock [ns] from TIMESYNC round trips."""

    def __init__(self, keep: int = 8, max_rtt_ns: int = 20_000_000) -> None:
        self._samples: deque[tuple[int, int]] = deque(maxlen=keep)  # (rtt, offset) [ns]
        self.max_rtt_ns = max_rtt_ns
        self.rejected = 0

    def on_reply(self, tc1_ns: int, ts1_ns: int, now_ns: int) -> bool:
        """PX4's answer to our request sent at ts1_ns (our clock) received at now_ns."""
        rtt = now_ns - ts1_ns
        if tc1_ns <= 0 or rtt < 0 or rtt > self.max_rtt_ns:
            self.rejected += 1
            return False
        # PX4 stamped tc1 half a round trip after we sent
        self._samples.append((rtt, tc1_ns - (ts1_ns + rtt // 2)))
        return True

    @property
    def synced(self) -> bool:
        return bool(self._samples)

    @property
    def offset_ns(self) -> int:
        """PX4 time = our time + offset_ns (the sample with the smallest round trip)."""
        if not self._samples:
            raise ValueError("no TIMESYNC answer from PX4 yet")
        return min(self._samples)[1]

    @property
    def rtt_ns(self) -> int:
        return min(self._samples)[0] if self._samples else -1

    def to_px4_us(self, t_ns: int) -> int:
        """Our time [ns] -> PX4 boot time [us]."""
        return (t_ns + self.offset_ns) // 1000


@dataclass(frozen=True)
class VisionOdometry:
    """ODOMETRY fields: exposure [us, relay clock], position NED [m], attitude NED/FRD (w, x,
    y, z), pose covariance (upper triangle)."""

    time_usec: int
    p_ned_m: tuple[float, float, float]
    q_ned_frd_wxyz: tuple[float, float, float, float]
    pose_covariance: tuple[float, ...]


def pose_covariance(position_std_m: float, attitude_std_rad: float) -> tuple[float, ...]:
    """ODOMETRY.pose_covariance: upper triangle of the 6x6 (x y z roll pitch yaw), row-major."""
    diag = [position_std_m**2] * 3 + [attitude_std_rad**2] * 3
    out = []
    for i in range(6):
        for j in range(i, 6):
            out.append(diag[i] if i == j else 0.0)
    return tuple(out)


def odometry_from_pose(
    p_enu_m: Sequence[float],
    q_enu_flu_xyzw: Sequence[float],
    time_usec: int,
    position_std_m: float,
    attitude_std_rad: float,
) -> VisionOdometry:
    """A MOCAP pose (world ENU, body FLU) as ODOMETRY content; ValueError on a bad pose."""
    if len(p_enu_m) != 3 or not all(math.isfinite(v) for v in p_enu_m):
        raise ValueError(f"position {tuple(p_enu_m)} is not 3 finite numbers")
    if len(q_enu_flu_xyzw) != 4 or not all(math.isfinite(v) for v in q_enu_flu_xyzw):
        raise ValueError(f"attitude {tuple(q_enu_flu_xyzw)} is not 4 finite numbers")
    norm = math.sqrt(sum(v * v for v in q_enu_flu_xyzw))
    if abs(norm - 1.0) > 0.01:
        raise ValueError(f"attitude is not a unit quaternion (|q| = {norm:.4f})")
    q = tuple(v / norm for v in q_enu_flu_xyzw)
    return VisionOdometry(
        int(time_usec),
        frames.vector_enu_to_ned(p_enu_m),
        frames.q_enu_flu_xyzw_to_ned_frd_wxyz(q),
        pose_covariance(position_std_m, attitude_std_rad),
    )
