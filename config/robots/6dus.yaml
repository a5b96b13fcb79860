# 6 drones, each leg a universal joint at the platform, one link, a spherical joint at the drone
# (n_q = 18); mounts in three pairs, legs of a pair 40 deg apart, Gough-Stewart-like: yaw is
# controllable, drones 0.83 m apart (docs/robot_description.md, "The shipped robots").
name: 6dus
gravity_m_s2: 9.81

platform:
  mass_kg: 0.3
  inertia_kg_m2: {ixx: 1.20025e-2, iyy: 1.20025e-2, izz: 2.4e-2}

defaults:
  leg:
    mount: {radius_m: 0.4}
    chain:
      - joint: {name: "{leg}_u", type: universal, axes: [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]}
        body:
          name: "{leg}_link"
          mass_kg: 0.11
          length_m: 0.8
          inertia_kg_m2: {ixx: 5.5e-6, iyy: 5.8667e-3, izz: 5.8667e-3}
    drone:
      name: "drone_{leg}"
      mass_kg: 1.05
      inertia_kg_m2: {ixx: 1.0e-2, iyy: 1.0e-2, izz: 1.8e-2}
      max_thrust_n: 18.0
      min_thrust_n: 0.5
      arm_length_m: 0.17
      rotor_diameter_m: 0.2032

legs:
  - {name: leg1, mount: {azimuth_deg: -20.0}, drone: {name: drone1}}
  - {name: leg2, mount: {azimuth_deg: 80.0}, drone: {name: drone2}}
  - {name: leg3, mount: {azimuth_deg: 100.0}, drone: {name: drone3}}
  - {name: leg4, mount: {azimuth_deg: 200.0}, drone: {name: drone4}}
  - {name: leg5, mount: {azimuth_deg: 220.0}, drone: {name: drone5}}
  - {name: leg6, mount: {azimuth_deg: 320.0}, drone: {name: drone6}}

# per leg: swing (about z), elevation (about the swung tangent; negative = drone above)
nominal:
  platform_position_m: [0.0, 0.0, 1.0]
  platform_rpy_deg: [0.0, 0.0, 0.0]
  joint_positions_deg: [40, -40, -40, -40, 40, -40, -40, -40, 40, -40, -40, -40]

# The 6dus's own joint gains (docs/robot_description.md, "The robot's own gains and noise"):
# a force on one drone moves its two-joint leg 2.4x as much as on the 3-DSR (M^-1 J^T, 0.5 N
# per drone: 1.69 against 0.71 rad/s^2 rms), so the same unmodelled forces (gusts, mass
# errors) need a stiffer joint loop; K_p 35 instead of controller.yaml's 23 on every joint
# coordinate (benchmarks/results/bench_robots_6dus_joint_kp35.md). The gain proposal's thrust
# margin allows it (a = 3.65 rad/s on the joints: K_p 40).
controller:
  joint_overrides:
    leg1_u_a: &stiff {kp: 35.0}
    leg1_u_b: *stiff
    leg2_u_a: *stiff
    leg2_u_b: *stiff
    leg3_u_a: *stiff
    leg3_u_b: *stiff
    leg4_u_a: *stiff
    leg4_u_b: *stiff
    leg5_u_a: *stiff
    leg5_u_b: *stiff
    leg6_u_a: *stiff
    leg6_u_b: *stiff
