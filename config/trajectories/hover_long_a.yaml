# Flight a of tests/test_distributed.py's two flights at once (22 s): take-off 0.8 -> 1.6 m, a
# 60 deg yaw and back, 10 cm along +x and back (docs/controller.md, "The shipped trajectories").
# Same conventions as table2.yaml.
name: hover_long_a
polynomial_degree: 9
joint_names: [leg1_rev, leg2_rev, leg3_rev]
waypoints:
  - {t_s: 0.0, platform_position_m: [0.0, 0.0, 0.8], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 5.0, platform_position_m: [0.0, 0.0, 1.6], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 10.0, platform_position_m: [0.0, 0.0, 1.6], platform_rpy_deg: [0.0, 0.0, 60.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 14.0, platform_position_m: [0.0, 0.0, 1.6], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 16.5, platform_position_m: [0.1, 0.0, 1.6], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 19.0, platform_position_m: [0.0, 0.0, 1.6], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 22.0, platform_position_m: [0.0, 0.0, 1.0], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
