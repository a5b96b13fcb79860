# An 8 s flight that differs from fault_hover in every reference value (issue 9,
# tests/test_distributed.py: two flights at once on one machine, each bag must hold only its
# own): take-off 0.8 -> 1.1 m and a 10 cm move along -y and back. Same conventions as table2.yaml.
name: hover_short_b
polynomial_degree: 9
joint_names: [leg1_rev, leg2_rev, leg3_rev]
waypoints:
  - {t_s: 0.0, platform_position_m: [0.0, 0.0, 0.8], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 3.0, platform_position_m: [0.0, 0.0, 1.1], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 5.5, platform_position_m: [0.0, -0.1, 1.1], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 8.0, platform_position_m: [0.0, 0.0, 1.1], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
