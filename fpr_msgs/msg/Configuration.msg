# Configuration q of the passive architecture (paper eq. 1 and Table 1):
# q = [xi_p, h_p, q_1 ... q_n], as measured (MOCAP) or estimated.
#
# header.stamp:    time the configuration was valid (MOCAP exposure time, not arrival)
# header.frame_id: world frame, ENU (x east/forward, y north/left, z up), REP 103

std_msgs/Header header

# Platform pose in the world frame: position [m] of the platform frame origin P,
# orientation as the unit quaternion (x, y, z, w) of the platform frame F_p in the world frame.
geometry_msgs/Pose platform

# Passive joint coordinates of all legs, leg 1 first, each leg's joints from the platform
# outwards (the order of the robot description). Revolute/universal/spherical: [rad];
# prismatic: [m]. Length n_q - 6.
float64[] joint_positions

# Names of the joints in joint_positions (same order), e.g. "leg1_rev". May be empty when the
# receiver already knows the robot description.
string[] joint_names

# Covariance of the configuration error in the tangent space, row-major, (n_q x n_q):
# [delta position (world) [m], delta rotation (world, small angle) [rad], delta joints].
# Empty when unknown.
float64[] covariance

# Bit flags on the quality of this sample (see constants). 0 = all bodies measured.
uint32 flags
uint32 FLAG_LEGS_FROM_DIRECT_GEOMETRIC_MODEL = 1   # joints solved from drone positions (eq. 4)
uint32 FLAG_BODY_MISSING = 2                       # at least one configured body was not tracked
uint32 FLAG_JUMP = 4                               # far from the previous sample (kept but flagged)
# A MOCAP frame arrived but gave no configuration (bodies missing, or rejected as a jump):
# platform, joint_positions all NaN, covariance empty. Sent only by request (fpr_mocap's
# publish_unsolved), so that a receiver knows the frame was missed (the lockstep simulation waits
# for an answer to every frame it delivers); a receiver must treat it as "no measurement".
uint32 FLAG_UNSOLVED = 8
