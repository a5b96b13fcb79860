# fpr_sim node parameters (ROS 2 parameter file) and the emulated PX4 inner loops.
# fpr_sim.core.load_sim_config() reads the same file for headless runs, so there is one source.
# Units SI; angles in degrees only in fields named _deg / _deg_s.
fpr_sim:
  ros__parameters:
    robot: 3dsr                      # robot description: a name under config/robots or a path
    realism_file: realism.yaml       # profiles file (config/params name or path)
    realism_profile: ideal           # ideal | paper (see realism.yaml)
    seed: 0                          # seeds every random effect of the profile (reproducible runs)
    thrust_curve_file: thrust_curve.yaml   # shared with fpr_mavlink_bridge (normalized <-> N)
    # Physics step 1 ms (1 kHz); MuJoCo's semi-implicit Euler is stable here.
    physics_rate_hz: 1000.0
    # Control period: commands are taken (and, in lockstep, awaited) once per period. 5 ms =
    # the paper's 200 Hz MOCAP/controller rate (section 5.2).
    control_period_s: 0.005
    # Inner-loop rate: PX4 v1.7.3 on a Pixhawk 2.4 (the paper's autopilot, section 5.2) ran the
    # attitude and rate controllers on each 250 Hz attitude estimate.
    inner_loop_rate_hz: 250.0
    mocap_rate_hz: 200.0             # Qualisys at 200 Hz in the paper (section 5.2); 100-200 Hz
    clock_mode: lockstep             # lockstep | realtime (docs/sim.md)
    command_source: direct           # direct (fpr_msgs/DroneCommand topics) | mavlink
    mavlink_base_port: 14600         # drone k (0-based) listens on UDP base_port + k
    mavlink_bind_address: 127.0.0.1
    mavlink_signing_key_file: ""     # 32 raw bytes or 64 hex digits; empty = signing off
    telemetry_rate_hz: 50.0          # ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED
    heartbeat_rate_hz: 1.0           # emulated PX4 HEARTBEAT (simulated time, and at least in wall time)
    lockstep_wait_warn_s: 2.0        # wall time without all commands before a warning is logged
    initial_drone_yaw: zero          # zero | along_leg (drones face their leg's mount direction, the controller's heading)
    before_first_commands: hold      # hold t = 0 | realtime (on the stand) until the first commands
    lockstep_gate: clock             # clock: commands stamped >= t_k | mocap: the same, when a MOCAP frame was delivered at t_k (else no wait)
    mocap_output: pose_topics        # pose_topics: /mocap/<body>/pose | frame: /mocap/frame (MocapFrame)
    mocap_dropped_as_nan: false      # true: a dropped body comes as a NaN pose (QTM-like)
    lockstep_max_wait_s: 0.0         # > 0: give up waiting after this wall time (tests only)
    # 1: set-points take effect one control period after the frame they answer (MAVLink only):
    # the sim steps while the graph computes (docs/sim.md, "Pipelined lockstep")
    lockstep_command_delay_periods: 0
    ground_truth_rate_hz: 100.0      # /fpr/ground_truth/* publication rate (sim time)
    # initial_configuration: [...]   # q (n_q + 1); unset = the description's nominal
    battery_voltage_v: 12.6          # reported in SYS_STATUS (3S full); sag is not modelled
    autopilot:
      # Attitude P on the quaternion error, PX4 MC_*_P defaults [1/s]. The attitude response is
      # close to first order with time constant 1 / roll_p (0.15 s) when the rate loop is fast.
      roll_p: 6.5
      pitch_p: 6.5
      yaw_p: 2.8
      # Body-rate PID, normalized torque per rad/s (PX4 MC_*RATE_{P,I,D}). The mixer allocates
      # as PX4 does (a unit roll/pitch torque moves each motor of this quad X by 1/sqrt(2) of
      # its range), so roll and pitch are this airframe's tuning: sqrt(2) x PX4's defaults
      # (0.15, 0.2, 0.003; integrator limit 0.3), the torque per rate error PX4's defaults give
      # a mixer with the full range. With the defaults the cascade controller loses the paper
      # profile's Table 2 flight (benchmarks/results/px4_inner_loop.md). PX4 SITL flies
      # the same values (config/params/px4_sitl.yaml; a test checks they agree). Yaw: defaults.
      rollrate_p: 0.212132
      rollrate_i: 0.282843
      rollrate_d: 0.004243
      pitchrate_p: 0.212132
      pitchrate_i: 0.282843
      pitchrate_d: 0.004243
      yawrate_p: 0.2
      yawrate_i: 0.1
      yawrate_d: 0.0
      rate_integrator_limit: 0.424264  # MC_RR_INT_LIM, MC_PR_INT_LIM
      yaw_rate_integrator_limit: 0.3   # MC_YR_INT_LIM
      max_roll_rate_deg_s: 220.0     # MC_ROLLRATE_MAX
      max_pitch_rate_deg_s: 220.0    # MC_PITCHRATE_MAX
      max_yaw_rate_deg_s: 200.0      # MC_YAWRATE_MAX
      idle_thrust_normalized: 0.05   # armed motors spin at idle (PX4 PWM_MIN / MPC_THR_MIN-ish)
      # Offboard behaviour (PX4 commander)
      com_of_loss_t_s: 1.0           # COM_OF_LOSS_T, PX4 default 1 s
      failsafe_action: land          # COM_OBL_RC_ACT: position (0, PX4's default) | land (4) | hold (5)
      offboard_min_stream_s: 0.5     # set-points must stream this long before OFFBOARD is accepted
      land_thrust_fraction: 0.9      # land failsafe: level, 90 % of the last thrust, corrected by
      land_speed_m_s: 0.7            # the drone's vertical speed towards MPC_LAND_SPEED (0.7 m/s)
      land_speed_gain_s_m: 1.0       # relative thrust change per m/s of speed error
      initial_heading_error_deg: 0.0 # its estimate's heading minus the true one; fed vision removes it
    # Fault injection (tests, docs/operations.md): unset here = no fault. Times are flight time,
    # simulated seconds since the stand let go (the director starts the trajectory ~2 s later).
    # mocap_dropout_windows: [4.0, 0.3]       # [start_s, duration_s, ...]: every body missing
    # mavlink_blackout: [2.0, 12.0, 0.5]      # [drone_index, start_s, duration_s, ...]: link lost
    # thrust_limit_n: [12.0, 0.0, 0.0]        # per drone: what its motors really give [N], 0 = off
