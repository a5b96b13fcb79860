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
    quat_norm_tol: 0.01
    jump_m: 0.05                 # flag FLAG_JUMP above jump_m + max_speed_m_s * dt
    max_speed_m_s: 10.0
    jump_deg: 10.0
    max_rate_deg_s: 1150.0
    diagnostics_period_s: 1.0
    qtm_host: 127.0.0.1
    qtm_port: 22223              # QTM RT little-endian port
    qtm_version: "1.25"
