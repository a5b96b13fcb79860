# fpr_mocap (fpr_estimator/mocap_node.py): MOCAP rigid bodies -> /fpr/mocap/configuration.
fpr_mocap:
  ros__parameters:
    robot: 3dsr
    # pose_topics (/mocap/<body>/pose PoseStamped) | frame_topic (fpr_msgs/MocapFrame) | qtm (Qualisys RT)
    source: pose_topics
    topic_format: /mocap/{body}/pose
    frame_topic: /mocap/frame
    # robot part -> MOCAP body name overrides ("part=body"; "part=" = not tracked). Defaults are
    # the description's names: platform, leg1_link.., drone1..
    body_names: [""]
    # true: a frame that gives no configuration is answered by one with all of q NaN and
    # FLAG_UNSOLVED (the flight graph's lockstep waits for an answer to every frame)
    publish_unsolved: false
    frame_timeout_s: 0.003       # wait this long for a frame's late bodies [s]
    sigma_position_m: 0.001      # per body, 1 sigma (Qualisys, 8 cameras)
    sigma_rotation_deg: 0.5
    # Fit q to the platform's pose and every drone's position at once (weighted least squares,
    # fpr_estimator/bodies.py). The drones sit ~1 m out on the legs: on the 3-DSR with the sigmas
    # above, the platform orientation's and the legs' noise drop several times
    # (benchmarks/bench_mocap_solver.py, benchmarks/results/bench_mocap_solver.md). Needs the
    # drone bodies' origins at the spherical joints, as the description's leg lengths put them
    # (docs/estimator.md, "The MOCAP fit"). false: the platform from its own body, each leg from
    # its leg bodies (or its drone when they are not tracked).
    fit_platform_and_drones: true
    fit_max_rms_sigma: 2.5       # refuse the fit above this residual rms per redundant degree,
                                 # sqrt(chi^2 / (m - n_q)) [sigma] (honest noise ~1, the largest
                                 # of 2000 frames 1.94): a body that disagrees with the others (5 cm
                                 # off: 4.5) leaves the frame to the direct solution
    quat_norm_tol: 0.01
    jump_m: 0.05                 # flag FLAG_JUMP above jump_m + max_speed_m_s * dt
    max_speed_m_s: 10.0
    jump_deg: 10.0
    max_rate_deg_s: 1150.0
    diagnostics_period_s: 1.0
    qtm_host: 127.0.0.1
    qtm_port: 22223              # QTM RT little-endian port
    qtm_version: "1.25"
