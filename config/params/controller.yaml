# Parameters of the controller node (fpr_controller/controller_node.py; docs/controller.md).
# Gains are the paper's (section 5.3): P 7.0, D 5.0, I 1.75 on every coordinate; give 1 value
# (broadcast) or n_q values ([x, y, z, rot x, rot y, rot z, q1, q2, q3] for the 3-DSR).
# K_i < K_p K_d is checked elementwise at configure time.
fpr_controller:
  ros__parameters:
    law: cascade                # cascade (the paper's, eq. 27-34) | baseline (issue 8: per-drone
                                # position PID to f_i(q_d), no FPR model; docs/controller.md)
    robot: 3dsr                 # config/robots/<name>.yaml or a path
    trajectory: table2          # config/trajectories/<name>.yaml or a path
    rate_hz: 200.0              # with trigger: timer
    trigger: timer              # timer | state (one step per received state: lockstep sim)
    kp: [7.0]
    kd: [5.0]
    ki: [1.75]
    integral_limit: [0.3]       # anti-windup clamp of each integral state (e_q units x s)
    # baseline law only: per world axis (1 or 3 values [x, y, z]), a standard position controller
    # for a ~1 kg quadrotor; the integral clamp lets K_i * int reach 2 m/s^2 (the legs' share)
    baseline_kp: [6.0]          # [1/s^2]
    baseline_kd: [4.5]          # [1/s]
    baseline_ki: [0.5]          # [1/s^3], K_i < K_p K_d
    baseline_integral_limit: [4.0]  # [m s]
    hold_after_s: 0.1           # no fresh valid state for 0.1 s (20 MOCAP samples) -> HOLD
    descend_after_s: 1.0        # HOLD for 1 s -> open-loop controlled descent
    descent_speed_m_s: 0.3
    descent_accel_m_s2: 0.5
    ground_z_m: .nan            # platform z on the ground; NaN: the trajectory's start (0.8 m)
    max_cond: 10000.0           # cond(J) above this counts as singular (Table 2: 5.7 - 7.0)
    cond_refresh_steps: 200     # exact cond(J) (SVD) in diagnostics every 200 steps (guard: every step)
    heading_offset_deg: 0.0     # drone x along the leg: X-quad arms 45 deg clear of it (+ frame: 45)
    idle_output: min_thrust     # before start: min_thrust | hover (attitude = hover direction)
    feasibility_margin_n: 0.0   # refuse to start when any drone needs more than max - margin
    frame_id: world
    autostart: true
