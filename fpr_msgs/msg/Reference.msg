# Desired trajectory sample (dq, dv_q, d(dv_q)/dt) of the passive architecture (paper eq. 27-28).
#
# header.stamp:    time the sample is for
# header.frame_id: world frame, ENU (REP 103)

std_msgs/Header header

# Time along the trajectory [s] (0 at its start).
float64 trajectory_time_s

# Desired platform pose: position [m] and unit quaternion (x, y, z, w) in the world frame.
geometry_msgs/Pose platform

# Desired joint coordinates, order of the robot description: [rad] or [m].
float64[] joint_positions

# Desired platform velocity: linear [m/s] and angular [rad/s], both in the world frame (eq. A.6).
geometry_msgs/Twist platform_velocity

# Desired joint velocities [rad/s] or [m/s].
float64[] joint_velocities

# Desired platform acceleration: linear [m/s^2] and angular [rad/s^2], both in the world frame.
geometry_msgs/Accel platform_acceleration

# Desired joint accelerations [rad/s^2] or [m/s^2].
float64[] joint_accelerations
