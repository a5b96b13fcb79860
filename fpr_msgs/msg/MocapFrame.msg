# One motion-capture frame: the pose of every rigid body exposed at one instant, in one message
# (as Qualisys QTM and Vicon deliver a frame; crazyswarm2's motion_capture_tracking publishes
# the same as NamedPoseArray). One message instead of one PoseStamped per body saves a publish,
# a delivery and a callback per body in every node on the path (docs/interfaces.md).
#
# header.stamp:    exposure time of the frame (not its arrival)
# header.frame_id: world frame, ENU (x east/forward, y north/left, z up), REP 103

std_msgs/Header header

# Rigid-body names, e.g. "platform", "leg1_link", "drone1" (same names as /mocap/<body>/pose).
string[] body_names

# poses[k] is body_names[k]'s body-frame origin [m] and orientation (unit quaternion x y z w)
# in the world frame. A body that was not tracked in this frame is left out, or has every field
# NaN (QTM's convention for untracked bodies).
geometry_msgs/Pose[] poses
