# Table 2 of Six et al. 2021: the 80 s trajectory of the 3-DSR. t [s], platform position [m],
# roll/pitch/yaw [deg] (R = Rz Ry Rx), leg angles [deg] (0 horizontal, positive down); rest-to-rest
# degree-9 polynomials between waypoints (docs/controller.md, "The shipped trajectories").
name: table2
polynomial_degree: 9
joint_names: [leg1_rev, leg2_rev, leg3_rev]
waypoints:
  # take-off (0-15 s: translation along z)
  - {t_s: 0.0, platform_position_m: [0.0, 0.0, 0.8], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 8.0, platform_position_m: [0.0, 0.0, 2.5], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  # 15-30 s: translation along y
  - {t_s: 15.0, platform_position_m: [0.0, 0.0, 2.5], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 20.0, platform_position_m: [0.0, 1.5, 2.5], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 25.0, platform_position_m: [0.0, -1.25, 2.5], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  # 30-45 s: legs 1 and 2 move, platform still
  - {t_s: 30.0, platform_position_m: [0.0, 0.0, 2.5], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 35.0, platform_position_m: [0.0, 0.0, 2.5], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-37.2, -71.6, -54.4]}
  - {t_s: 40.0, platform_position_m: [0.0, 0.0, 2.5], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-71.6, -37.2, -54.4]}
  # 45-60 s: rotation about z
  - {t_s: 45.0, platform_position_m: [0.0, 0.0, 2.5], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 53.0, platform_position_m: [0.0, 0.0, 2.5], platform_rpy_deg: [0.0, 0.0, 180.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  # 60-75 s: pitch and leg 1
  - {t_s: 60.0, platform_position_m: [0.0, 0.0, 2.5], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 65.0, platform_position_m: [0.0, 0.0, 2.5], platform_rpy_deg: [0.0, -30.0, 0.0],
     joint_positions_deg: [-71.6, -54.4, -54.4]}
  - {t_s: 70.0, platform_position_m: [0.0, 0.0, 2.5], platform_rpy_deg: [0.0, -30.0, 0.0],
     joint_positions_deg: [-71.6, -54.4, -54.4]}
  # 75-80 s: landing
  - {t_s: 75.0, platform_position_m: [0.0, 0.0, 2.5], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 80.0, platform_position_m: [0.0, 0.0, 0.8], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
