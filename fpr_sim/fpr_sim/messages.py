"""The simulator's outputs as ROS messages (no rclpy): stamps, poses, the ground-truth state,
the drones' poses and wrenches, MOCAP frames."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseStamped, WrenchStamped

from fpr_common.stamp_window import time_msg
from fpr_msgs.msg import MocapFrame, State
from fpr_sim.core import DroneTruth
from fpr_sim.realism import MocapSample


def pose_msg(position_m, quat_xyzw) -> Pose:
    """geometry_msgs/Pose from a position [m] and a quaternion (x, y, z, w)."""
    m = Pose()
    m.position.x, m.position.y, m.position.z = (float(x) for x in position_m)
    o = m.orientation
    o.x, o.y, o.z, o.w = (float(x) for x in quat_xyzw)
    return m


def mocap_pose_msg(stamp_s: float, position_m, quat_xyzw) -> PoseStamped:
    """One MOCAP body's pose in the world frame, stamped with its exposure time [s]."""
    m = PoseStamped()
    m.header.stamp = time_msg(stamp_s)
    m.header.frame_id = "world"
    m.pose = pose_msg(position_m, quat_xyzw)
    return m


def mocap_frames(samples: list[MocapSample]) -> list[tuple[float, MocapFrame]]:
    """(exposure time [s], MocapFrame) per exposure time among `samples`, oldest first."""
    frames: dict[float, MocapFrame] = {}
    for s in samples:
        m = frames.get(s.stamp_s)
        if m is None:
            m = frames[s.stamp_s] = MocapFrame()
            m.header.stamp = time_msg(s.stamp_s)
            m.header.frame_id = "world"
        m.body_names.append(s.body)
        m.poses.append(pose_msg(s.position_m, s.quat_xyzw))
    return [(stamp_s, frames[stamp_s]) for stamp_s in sorted(frames)]


def state_msg(q, v, stamp: Time) -> State:
    """fpr_msgs/State of the true q = [xi_p, h_p xyzw, joints] and v_q (world-frame angular
    velocity), never stale."""
    s = State()
    s.header.stamp = stamp
    s.header.frame_id = "world"
    s.platform.position.x, s.platform.position.y, s.platform.position.z = map(float, q[0:3])
    o = s.platform.orientation
    o.x, o.y, o.z, o.w = map(float, q[3:7])
    s.joint_positions = [float(x) for x in q[7:]]
    tw = s.platform_velocity
    tw.linear.x, tw.linear.y, tw.linear.z = map(float, v[0:3])
    tw.angular.x, tw.angular.y, tw.angular.z = map(float, v[3:6])
    s.joint_velocities = [float(x) for x in v[6:]]
    s.measurement_age_s = 0.0
    s.stale = False
    return s


def drone_pose_msg(d: DroneTruth, stamp: Time) -> PoseStamped:
    """A drone's true CoM pose in the world frame."""
    p = PoseStamped()
    p.header.stamp = stamp
    p.header.frame_id = "world"
    p.pose.position.x, p.pose.position.y, p.pose.position.z = map(float, d.position_m)
    po = p.pose.orientation
    po.x, po.y, po.z, po.w = map(float, d.quat_xyzw)
    return p


def drone_wrench_msg(d: DroneTruth, frame_id: str, stamp: Time) -> WrenchStamped:
    """A drone's actual thrust [N] (along body z) and body moments [N m], drone FLU frame."""
    w = WrenchStamped()
    w.header.stamp = stamp
    w.header.frame_id = frame_id
    w.wrench.force.z = float(d.thrust_n)
    w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z = map(float, d.moment_body_n_m)
    return w
