# Thrust and attitude set-point for one drone (paper eq. 33-34), controller -> relay.
# Frames: world ENU (REP 103), drone body FLU with thrust along +z_body. The relay converts to
# PX4's NED/FRD; nothing else does.
#
# header.stamp: time the command was computed for (the state it was computed from)

std_msgs/Header header

# 0-based drone index in the robot description, and the drone's name there (e.g. "drone1").
uint8 drone_index
string drone_name

# Collective thrust along the drone's body +z axis [N], >= 0.
float64 thrust_n

# Desired attitude: unit quaternion (x, y, z, w) of the drone body frame (FLU) in the world
# frame (ENU), alpha_h_i of eq. 33.
geometry_msgs/Quaternion attitude

# What the controller is doing (see constants). A relay flies every mode the same way; the mode
# is for logs and for the operator.
uint8 mode
uint8 MODE_TRACKING = 0   # following the reference trajectory
uint8 MODE_HOLD = 1       # safe behaviour: holding attitude at hover thrust (stale state)
uint8 MODE_DESCEND = 2    # safe behaviour: controlled descent
uint8 MODE_IDLE = 3       # armed on the ground, minimum thrust
