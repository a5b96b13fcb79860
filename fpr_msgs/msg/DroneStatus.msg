# Status of one drone as reported by its relay (fpr_mavlink_bridge) at a fixed rate.
#
# header.stamp: time the status was assembled on the relay's computer

std_msgs/Header header

uint8 drone_index
string drone_name

# Autopilot state from its HEARTBEAT.
bool armed
string flight_mode            # human-readable PX4 mode, e.g. "OFFBOARD", "POSCTL", "LAND"
uint32 px4_custom_mode        # raw HEARTBEAT.custom_mode
bool offboard_active          # PX4 main mode 6 (OFFBOARD)
# PX4's pre-arm checks pass: it would arm in its current mode now (SYS_STATUS health bit
# MAV_SYS_STATUS_PREARM_CHECK); false before the first SYS_STATUS. The director arms no drone
# before every drone reports it (docs/operations.md).
bool ready_to_arm

# Measured attitude: unit quaternion (x, y, z, w) of the drone body (FLU) in the world (ENU).
geometry_msgs/Quaternion attitude

# The autopilot's own position and velocity estimate (LOCAL_POSITION_NED, about its EKF's local
# origin, not necessarily the world's), converted to ENU [m, m/s]; NaN before the first one.
# local_position_age_s: time since it came [s] (inf before). The director sees the touchdown from
# these when the central state estimate is gone (docs/operations.md).
geometry_msgs/Point local_position_enu_m
geometry_msgs/Vector3 local_velocity_enu_m_s
float64 local_position_age_s

# Battery from SYS_STATUS: voltage [V] (NaN when unknown), remaining fraction [0, 1] (-1 unknown).
float32 battery_voltage_v
float32 battery_remaining

# Link health (see constants), time since the last autopilot HEARTBEAT [s], MAVLink packet loss
# estimated from sequence numbers [%], and packets dropped for a bad signature.
uint8 link
uint8 LINK_OK = 0
uint8 LINK_DEGRADED = 1
uint8 LINK_LOST = 2
float64 heartbeat_age_s
float32 packet_loss_percent
uint32 signature_rejected_count

# Commands: age of the last accepted command [s] (inf when none), whether set-points are being
# streamed (false after the watchdog fired), last thrust sent as PX4 normalized thrust [0, 1].
float64 last_command_age_s
bool streaming
float32 last_thrust_normalized
uint32 rejected_command_count

# Clock: the relay's clock minus the clock that stamps the commands (the central computer's) [s],
# estimated as the smallest (receive time - header.stamp) of the commands of the last 5 s, so it
# includes the smallest transport delay; NaN without a recent command. The relay refuses to arm
# above its max_clock_offset_s (docs/deploy.md, clock sync).
float64 clock_offset_s
# PX4's last warning or error in its own words (its EVENTs decoded with PX4's event metadata,
# or STATUSTEXT), e.g. "Vehicle is in safety configuration"; "" before any.
string autopilot_message
# Publishers on this relay's command topic the graph knows (1: the controller alone; more: a
# stranger or a second graph, named in /diagnostics).
uint8 command_publisher_count
