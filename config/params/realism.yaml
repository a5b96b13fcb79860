# Realism profiles of fpr_sim (fpr_sim.realism.load_realism; docs/sim.md): `ideal` has none of
# the effects, `paper` what the real prototype suffered (Six et al. 2021, sections 5.2, 5.5).
# Each effect is a block (`enabled: false` switches it off); every draw comes from `seed`.
profiles:
  ideal: {}

  paper:
    mocap:
      # Qualisys with 8 cameras (section 5.2): sub-millimetre in a good lab; 1 mm / 0.5 deg (1 sigma)
      # is our conservative choice for a 6 x 4 x 5 m volume. Rotation noise is per axis of a small
      # rotation vector applied on the world side.
      position_noise_m: 0.001
      rotation_noise_deg: 0.5
      latency_s: 0.005             # one 200 Hz frame of capture-to-publish delay (our choice); delivered at
                                   # control-period boundaries, so rounded up to whole periods
      drop_fraction: 0.01          # 1 % of samples lost (occlusions, WiFi; our choice)
    mass_perturbation:
      # The controller's model uses the nominal description; the simulated bodies are 10 % off
      # (section 5.2: 3D-printed platform, construction-kit legs, assumed inertias). One draw per
      # body; "sign": exactly +10 % or -10 %, sign drawn; inertia scaled like the mass.
      fraction: 0.10
      distribution: sign
    drone_com_offset:
      # Section 5.2: the drone CoM could not be aligned with the spherical-joint centre, which
      # adds coupling moments. The paper gives no number: 2 cm below the joint (drone FLU) is ours.
      offset_m: [0.0, 0.0, -0.02]
    gusts:
      # Unmodelled aerodynamics (section 5.5): an Ornstein-Uhlenbeck force on each drone, world
      # frame, stationary 0.5 N (1 sigma, ~5 % of hover thrust) per axis, 1 s correlation time.
      std_n: 0.5
      correlation_time_s: 1.0
    prop_wash:
      # Section 5.5 / Fig. 11: drone 3 was pushed by the other drones' propeller wash. A drone inside
      # the cylinder under another's rotor disc (radius arm + rotor radius) is pushed along that
      # drone's -thrust axis by fraction * T_upper * (1 - rho/radius) * exp(-depth/decay).
      # fraction and decay are our assumptions (no measurement in the paper).
      # With the 3dsr no drone ever gets into that cylinder during Table 2 (docs/sim.md, "Realism"):
      # fpr_sim logs how long the wash acted on each drone when it stops.
      fraction: 0.3
      decay_m: 1.0
    ground_effect:
      # Section 5.5: ground effect disturbed take-off and landing. Cheeseman-Bennett
      # T_IGE / T_OGE = 1 / (1 - (R / 4z)^2) below one rotor diameter (8045 props, 0.2032 m),
      # capped at max_factor where the formula diverges.
      max_factor: 1.5
    thrust_limit:
      thrust_n: 18.0               # section 5.5: 18 N per drone at full battery
    motor:
      # Inner-loop motor + ESC + propeller spin-up, first order (our choice for MT2208 / 8045).
      time_constant_s: 0.03
    imu:
      # The autopilot's sensors, sent to PX4 SITL in HIL_SENSOR (autopilot px4_sitl; the emulated
      # PX4 reads the truth and ignores this block). 1 sigma per 250 Hz sample: noise densities
      # of 0.004 m/s^2/sqrt(Hz) and 1.9e-4 rad/s/sqrt(Hz) times sqrt(250 Hz); per-drone constant
      # biases (1 sigma of the draw), magnetometer and barometer noise: our choice for a
      # Pixhawk-class board (ICM-20602 / HMC5883 / MS5611), none measured on the paper's drones.
      accel_noise_m_s2: 0.063
      accel_bias_m_s2: 0.05
      gyro_noise_rad_s: 0.003
      gyro_bias_rad_s: 0.005
      mag_noise_gauss: 0.005
      baro_noise_m: 0.1
