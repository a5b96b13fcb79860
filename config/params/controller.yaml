# Parameters of the controller node (fpr_controller/controller_node.py; docs/controller.md).
# Gains are the paper's (section 5.3): P 7.0, D 5.0, I 1.75 on every coordinate; give 1 value
# (broadcast) or n_q values ([x, y, z, rot x, rot y, rot z, q1, q2, q3] for the 3-DSR).
# K_i < K_p K_d is checked elementwise at configure time.
fpr_controller:
  ros__parameters:
    robot: 3dsr                 # config/robots/<name>.yaml or a path
    trajectory: table2          # config/trajectories/<name>.yaml or a path
    rate_hz: 200.0              # with trigger: timer
    trigger: timer              # timer | state (one step per received state: lockstep sim)
    kp: [7.0]
    kd: [5.0]
    ki: [1.75]
    integral_limit: [0.3]       # anti-windup clamp of each integral state (e_q units x s)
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
