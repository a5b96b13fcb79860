# Parameters of the controller node (fpr_controller/controller_node.py; docs/controller.md).
# Per-coordinate parameters come per group (_position, _orientation, _joints; joint_overrides by
# joint name, fpr_controller/gains.py): one file for every robot. K_i < K_p K_d is checked.
fpr_controller:
  ros__parameters:
    law: cascade                # cascade (the paper's, eq. 27-34) | baseline (issue 8: per-drone
                                # position PID to f_i(q_d), no FPR model; docs/controller.md)
    robot: 3dsr                 # config/robots/<name>.yaml or a path
    trajectory: table2          # config/trajectories/<name>.yaml or a path
    rate_hz: 200.0              # with trigger: timer
    trigger: timer              # timer | state (one step per received state: lockstep sim)
    kp_position: [23.5]         # [1/s^2]
    kp_orientation: [45.0]
    kp_joints: [23.0]
    kd_position: [7.5]          # [1/s]
    kd_orientation: [7.5]
    kd_joints: [7.5]
    ki_position: [10.0]         # [1/s^3]
    ki_orientation: [40.0]
    ki_joints: [15.625]
    integral_limit_position: [0.3]     # anti-windup clamp of each integral state (e_q units x s)
    integral_limit_orientation: [0.3]
    integral_limit_joints: [0.3]
    joint_overrides: ""         # e.g. "leg2_rev: kp=20 kd=6; leg3_rev: ki=12" (coordinate names)
    # Cancel the estimator's disturbance acceleration b (State.disturbance_acceleration):
    # alpha_dv - W b, W per coordinate in [0, 1], each W b component clamped to
    # disturbance_limit [m/s^2 | rad/s^2]. With fpr_estimator's force-shaped b (estimator.yaml,
    # disturbance_force_density): 1 on x, y, 0.5 on z and the orientation (Table 2, paper,
    # headless), none on the joints (compensating them lifts the robot during a MOCAP-dropout
    # HOLD). 0 everywhere: the paper's law (docs/controller.md, "Disturbance compensation";
    # the trials: benchmarks/results/controller_tuning_history.md).
    disturbance_compensation_position: [1.0, 1.0, 0.5]
    disturbance_compensation_orientation: [0.5]
    disturbance_compensation_joints: [0.0]
    disturbance_limit: 5.0
    # Block 3 lead on the force direction (supervisor.Controller._lead_forces): the emulated
    # PX4's attitude loop follows its set-point like a first-order lag of 1 / MC_ROLL_P =
    # 0.15 s; commanding z_i + 0.15 s dz_i/dt undoes most of it. The rate is low-passed at 20 ms
    # against the estimate's noise.
    attitude_lead_s: 0.15       # [s], 0: off; set to 1 / MC_ROLL_P of the real drones
    attitude_lead_filter_s: 0.02  # [s]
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
    idle_output: min_thrust     # before start: min_thrust | hover (open loop) | hold (closed loop)
    feasibility_margin_n: 0.0   # refuse to start when any drone needs more than max - margin
    frame_id: world
    autostart: true
