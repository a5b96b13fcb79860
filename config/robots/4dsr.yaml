# Over-actuated variant of the 3-DSR (3n = 12 > n_q = 10): four identical legs at 90 deg.
# The controller uses the pseudo-inverse form, eq. 30. Same parts as 3dsr.yaml (assumed inertias
# as documented there).
name: 4dsr
gravity_m_s2: 9.81

platform:
  mass_kg: 0.185
  inertia_kg_m2: {ixx: 1.0422e-3, iyy: 1.0422e-3, izz: 2.0813e-3}

defaults:
  leg:
    mount: {radius_m: 0.127}
    chain:
      - joint: {name: "{leg}_rev", type: revolute, axis: [0.0, 1.0, 0.0]}
        body:
          name: "{leg}_link"
          mass_kg: 0.139
          length_m: 0.99
          inertia_kg_m2: {ixx: 6.95e-6, iyy: 1.13530e-2, izz: 1.13530e-2}
    drone:
      name: "drone_{leg}"
      mass_kg: 1.05
      inertia_kg_m2: {ixx: 1.0e-2, iyy: 1.0e-2, izz: 1.8e-2}
      max_thrust_n: 18.0
      min_thrust_n: 0.5
      arm_length_m: 0.17
      rotor_diameter_m: 0.2032

legs:
  - {name: leg1, mount: {azimuth_deg: 0.0}, drone: {name: drone1}}
  - {name: leg2, mount: {azimuth_deg: 90.0}, drone: {name: drone2}}
  - {name: leg3, mount: {azimuth_deg: 180.0}, drone: {name: drone3}}
  - {name: leg4, mount: {azimuth_deg: 270.0}, drone: {name: drone4}}

nominal:
  platform_position_m: [0.0, 0.0, 0.8]
  platform_rpy_deg: [0.0, 0.0, 0.0]
  joint_positions_deg: [-54.4, -54.4, -54.4, -54.4]
