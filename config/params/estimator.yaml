# fpr_estimator (fpr_estimator/estimator_node.py): dynamic-model Kalman filter -> /fpr/state.
# Noise defaults (= FilterConfig's) chosen in the closed loop on fpr_sim's paper profile (gusts,
# +-10 % masses, drone CoM offsets; benchmarks/bench_tracking.py, docs/estimator.md), for Table 3.
fpr_estimator:
  ros__parameters:
    robot: 3dsr
    rate_hz: 200.0
    publish_on_measurement: true
    model_based: true
    accel_density_linear: 0.02     # unmodelled acceleration, [m/s^2/sqrt(Hz)]
    accel_density_angular: 0.05    # [rad/s^2/sqrt(Hz)] (0.15 with the isotropic b)
    accel_density_joint: 0.05      # [rad/s^2/sqrt(Hz)] (0.15 with the isotropic b)
    disturbance_density: 0.0       # random walk of the disturbance acceleration b, the same on
                                   # every coordinate [(m|rad)/s^3/sqrt(Hz)] (0: off)
    disturbance_force_density: 0.5 # random walk of forces on the drones, into b by M^-1 J^T
                                   # [N/s/sqrt(Hz)] (0: off; docs/estimator.md). b exists when
                                   # either density is > 0; the controller cancels it
    force_scale_density: 0.0       # random walk of the force effectiveness kappa [1/s/sqrt(Hz)]
                                   # (0: off, kappa = 1; docs/estimator.md)
    cv_accel_density_linear: 0.5   # used while no drone command is known
    cv_accel_density_angular: 1.5
    cv_accel_density_joint: 1.5
    sigma_position_m: 0.001        # used when a configuration carries no covariance
    sigma_rotation_deg: 0.5
    sigma_joint_deg: 0.7
    joint_overrides: ""            # per joint coordinate: the joint group's accel_density,
                                   # cv_accel_density, sigma_deg by name, e.g.
                                   # "leg1_u_a: accel_density=0.1 sigma_deg=0.5" (docs/estimator.md)
    max_dt_s: 0.005
    history_s: 0.25                # measurements up to this late are fused at their stamp
    input_timeout_s: 0.1
    input_lag_s: 0.12              # drones' thrust-direction lag behind the command [s]: ~1 / MC_ROLL_P
                                   # = 0.15; 0.12 tracks better on the paper profile (docs/estimator.md)
    input_lag_mode: vector         # vector | direction: what input_lag_s lags (docs/estimator.md)
    thrust_lag_s: 0.0              # direction only: the thrust magnitude's lag (motors) [s]
    gate_probability: 0.9999       # Mahalanobis gate, chi-square(n_q)
    gate_max_consecutive: 40
    stale_after_s: 0.1
    transition: kinematic          # kinematic | numerical (see docs/estimator.md)
    diagnostics_period_s: 1.0
