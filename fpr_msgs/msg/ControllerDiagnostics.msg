# Controller internals for each step (paper eq. 27-34), for logs, reports and the operator.
#
# header.stamp: time of the state the step used

std_msgs/Header header

# Controller state (see constants).
uint8 state
uint8 STATE_IDLE = 0          # no trajectory running
uint8 STATE_TRACKING = 1
uint8 STATE_HOLD = 2          # stale state: hold last attitude at hover thrust
uint8 STATE_DESCEND = 3       # stale state for longer: controlled descent
uint8 STATE_FINISHED = 4      # trajectory finished, holding its last sample

float64 trajectory_time_s     # [s] along the reference

# Error vector e_q of eq. 27 (n_q): [position (world) [m], delta-epsilon of eq. 25 [-], joints].
float64[] error
# Velocity error dv_q - v_q (n_q): [m/s], [rad/s] (world), joints [rad/s].
float64[] velocity_error
# Integral of e_q with anti-windup (n_q), units of e_q times [s].
float64[] integral

# Force auxiliary input alpha_f of eq. 29/30 (3n), world frame [N], drone 1 first.
float64[] alpha_f
# Commanded thrust per drone after limits [N] (n), and whether each was clamped.
float64[] thrust_n
bool[] thrust_saturated

# Condition number of J (eq. 9) at the current state [-].
float64 cond_j

# Wall time of the step [us].
float64 compute_time_us

# Why the controller is not tracking, or what it rejected (empty when all is well).
string message
