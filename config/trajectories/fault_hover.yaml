# A 10 s flight for the fault tests (tests/test_faults.py): take-off 0.8 -> 1.3 m, a 15 cm
# sideways move and back, hover at 1.3 m, so that each fault hits a robot in the air.
# Same conventions as table2.yaml.
name: fault_hover
polynomial_degree: 9
joint_names: [leg1_rev, leg2_rev, leg3_rev]
waypoints:
  - {t_s: 0.0, platform_position_m: [0.0, 0.0, 0.8], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 3.0, platform_position_m: [0.0, 0.0, 1.3], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 6.0, platform_position_m: [0.15, 0.0, 1.3], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
  - {t_s: 10.0, platform_position_m: [0.0, 0.0, 1.3], platform_rpy_deg: [0.0, 0.0, 0.0],
     joint_positions_deg: [-54.4, -54.4, -54.4]}
