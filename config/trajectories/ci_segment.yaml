# A 20 s segment of Table 2 for CI: take-off 0.8 -> 1.6 m, legs 1 and 2 moved, a yaw of 60 deg
# and back, a descent to the start height (docs/controller.md, "The shipped trajectories").
# Same conventions as table2.yaml.
name: ci_segment
polynomial_degree: 9
joint_names: [leg1_rev, leg2_rev, leg3_rev]
waypoints:
  - {t_s: 0.0, platform_position_m: [0.0, 0.0, 0.8], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 5.0, platform_position_m: [0.0, 0.0, 1.6], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 8.0, platform_position_m: [0.0, 0.0, 1.6], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-37.2, -71.6, -54.4]}
  - {t_s: 11.0, platform_position_m: [0.0, 0.0, 1.6], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 14.0, platform_position_m: [0.0, 0.0, 1.6], platform_rpy_deg: [0.0, 0.0, 60.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 17.0, platform_position_m: [0.0, 0.0, 1.6], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 20.0, platform_position_m: [0.0, 0.0, 0.8], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
