# The paper's 3-DSR prototype (Six et al. 2021, section 5.1): 3 drones, each leg a revolute joint
# at the platform, one link, a spherical joint at the drone. Masses and lengths from section 5.1;
# inertias ASSUMED from the geometry (docs/robot_description.md, "The shipped robots").
name: 3dsr
gravity_m_s2: 9.81

platform:
  mass_kg: 0.185
  com_m: [0.0, 0.0, 0.0]
  inertia_kg_m2: {ixx: 1.0422e-3, iyy: 1.0422e-3, izz: 2.0813e-3}

defaults:
  leg:
    mount: {radius_m: 0.127, height_m: 0.0}   # azimuth_deg per leg below
    chain:
      - joint: {name: "{leg}_rev", type: revolute, axis: [0.0, 1.0, 0.0]}   # tangent t_i
        body:
          name: "{leg}_link"
          mass_kg: 0.139
          length_m: 0.99
          com_m: [0.495, 0.0, 0.0]
          inertia_kg_m2: {ixx: 6.95e-6, iyy: 1.13530e-2, izz: 1.13530e-2}
    drone:
      name: "drone_{leg}"
      mass_kg: 1.05
      inertia_kg_m2: {ixx: 1.0e-2, iyy: 1.0e-2, izz: 1.8e-2}
      max_thrust_n: 18.0        # section 5.5, full battery
      min_thrust_n: 0.5         # keeps the motors spinning (PX4 idle); our choice
      com_offset_m: [0.0, 0.0, 0.0]   # the model's assumption; the sim's `paper` profile moves it
      arm_length_m: 0.17
      rotor_diameter_m: 0.2032  # 8045 propellers
      yaw_moment_coefficient_m: 0.016

legs:
  - {name: leg1, mount: {azimuth_deg: 0.0}, drone: {name: drone1}}
  - {name: leg2, mount: {azimuth_deg: 120.0}, drone: {name: drone2}}
  - {name: leg3, mount: {azimuth_deg: 240.0}, drone: {name: drone3}}

# Table 2's first waypoint
nominal:
  platform_position_m: [0.0, 0.0, 0.8]
  platform_rpy_deg: [0.0, 0.0, 0.0]
  joint_positions_deg: [-54.4, -54.4, -54.4]
