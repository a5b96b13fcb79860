# Estimated state (q, v_q) of the passive architecture, paper eq. 1, published by the estimator.
#
# header.stamp:    time the estimate is valid for (predicted to this time)
# header.frame_id: world frame, ENU (REP 103)

std_msgs/Header header

# Platform pose in the world frame: position [m], orientation unit quaternion (x, y, z, w).
geometry_msgs/Pose platform

# Passive joint coordinates, order of the robot description: [rad] (revolute), [m] (prismatic).
float64[] joint_positions

# Platform velocity as in the paper's v_q (eq. 1):
# linear  = d(xi_p)/dt, velocity of the platform origin in the world frame [m/s];
# angular = omega_p, platform angular velocity expressed in the world frame [rad/s] (eq. A.6).
geometry_msgs/Twist platform_velocity

# Joint velocities d(q_i)/dt, same order as joint_positions: [rad/s] or [m/s].
float64[] joint_velocities

# Covariance of (configuration error, v_q error), row-major, (2 n_q x 2 n_q), tangent space as in
# Configuration.covariance followed by the n_q velocity components. Empty when unknown.
float64[] covariance

# Estimated unmodelled generalized acceleration b (the model-based filter's disturbance state):
# the robot moves as dv_q = M^-1 (J^T f - c) + b (eq. 23 plus b), f the drones' forces the filter
# knows. Same order and units as v_q: [m/s^2] platform linear, [rad/s^2] platform angular (world
# frame) and revolute joints. Empty when the estimator has no disturbance state.
float64[] disturbance_acceleration

# Seconds since the last accepted measurement [s]. The estimate is predicted over this span.
float64 measurement_age_s

# True when no measurement was accepted for longer than the estimator's stale_after_s:
# consumers must not fly on it (the controller enters its safe behaviour).
bool stale
