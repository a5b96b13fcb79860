# PX4 SITL airframe of the 3dsr's drones over PX4's 10016 `none_iris`, set at PX4's start: only
# values that differ from PX4's v1.17 defaults, each with its reason; the MC_* gains are the
# emulated PX4's (sim.yaml), which allocates torque as PX4 does (docs/px4.md).
px4_sitl:
  airframe: none_iris
  parameters:
    # Rotor geometry, FRD body frame [m], from config/robots/3dsr.yaml (arm_length_m 0.17, rotor
    # j at azimuth 45 + 90 j deg FLU, fpr_sim.mjcf.ROTOR_AZIMUTHS_RAD) and the drag moment
    # coefficient (yaw_moment_coefficient_m 0.016 m; KM > 0: counter-clockwise seen from above,
    # fpr_sim.mjcf.ROTOR_SPIN). PX4 motor j drives our rotor j. A test checks these against the
    # description (fpr_sim/test/test_px4_sitl_backend.py).
    CA_ROTOR0_PX: {value: 0.120208, why: "rotor 0 front-left: x = 0.17 cos 45 deg"}
    CA_ROTOR0_PY: {value: -0.120208, why: "rotor 0: y (right) = -0.17 sin 45 deg"}
    CA_ROTOR0_KM: {value: 0.016, why: "rotor 0 turns counter-clockwise; 3dsr drag coefficient"}
    CA_ROTOR1_PX: {value: -0.120208, why: "rotor 1 rear-left"}
    CA_ROTOR1_PY: {value: -0.120208, why: "rotor 1 rear-left"}
    CA_ROTOR1_KM: {value: -0.016, why: "rotor 1 turns clockwise"}
    CA_ROTOR2_PX: {value: -0.120208, why: "rotor 2 rear-right"}
    CA_ROTOR2_PY: {value: 0.120208, why: "rotor 2 rear-right"}
    CA_ROTOR2_KM: {value: 0.016, why: "rotor 2 turns counter-clockwise"}
    CA_ROTOR3_PX: {value: 0.120208, why: "rotor 3 front-right"}
    CA_ROTOR3_PY: {value: 0.120208, why: "rotor 3 front-right"}
    CA_ROTOR3_KM: {value: -0.016, why: "rotor 3 turns clockwise"}
    # Thrust model: THR_MDL_FAC stays PX4's 0 (PX4 assumes thrust linear in its output); the
    # motors' own curvature (thrust_curve.yaml mdl_fac 0.1) is applied by the simulator, as a
    # real drone's props do, and the relay converts newtons with the same curve.
    MPC_THR_HOVER:
      value: 0.70
      why: >-
        start of PX4's hover-thrust estimate (AUTO.LAND after an offboard loss): each drone
        carries a third of the robot, 12.3 N = rel(0.70) x 18 N, not the lone drone's 0.5961
    # Attitude gains: the paper's PX4 (v1.7.3, section 5.2) and the emulated PX4 (sim.yaml) use
    # 6.5 1/s; this PX4's (v1.17) default is 4.0, whose slower attitude response (63 % in
    # ~0.25 s instead of ~0.15 s) leaves the cascade controller in a growing roll oscillation
    # after the release.
    MC_ROLL_P: {value: 6.5, why: "the paper's PX4 v1.7.3 default and the emulation's (v1.17: 4.0)"}
    MC_PITCH_P: {value: 6.5, why: "as MC_ROLL_P"}
    # Rate gains of roll and pitch: this airframe's, sqrt(2) x PX4's defaults (0.15, 0.2, 0.003,
    # integrator limits 0.3). PX4's allocator moves each motor of a quad X by 1/sqrt(2) of its
    # range for a unit roll or pitch torque (ControlAllocationPseudoInverse::
    # updateControlAllocationMatrixScale); with the defaults the rate loop's torque per rate
    # error is 0.71 x what the cascade controller was tuned on, the drones lag their attitude
    # set-points and Table 2's errors grow several times (benchmarks/results/
    # px4_inner_loop.md). The emulated PX4 allocates alike and flies the same values
    # (sim.yaml autopilot:; test_px4_sitl_backend checks they agree). Yaw keeps PX4's defaults.
    MC_ROLLRATE_P: {value: 0.212132, why: "sqrt(2) x 0.15: PX4's 1/sqrt(2) roll allocation of a quad X"}
    MC_ROLLRATE_I: {value: 0.282843, why: "sqrt(2) x 0.2, as MC_ROLLRATE_P"}
    MC_ROLLRATE_D: {value: 0.004243, why: "sqrt(2) x 0.003, as MC_ROLLRATE_P"}
    MC_PITCHRATE_P: {value: 0.212132, why: "as MC_ROLLRATE_P"}
    MC_PITCHRATE_I: {value: 0.282843, why: "as MC_ROLLRATE_I"}
    MC_PITCHRATE_D: {value: 0.004243, why: "as MC_ROLLRATE_D"}
    MC_RR_INT_LIM: {value: 0.424264, why: "sqrt(2) x 0.3: the same torque limit as MC_ROLLRATE_I"}
    MC_PR_INT_LIM: {value: 0.424264, why: "as MC_RR_INT_LIM"}
    # Offboard behaviour the relay requires (fpr_mavlink_bridge px4_params PX4_REQUIREMENTS):
    # set here so that `px4_params: check` passes without writing to PX4.
    COM_OBL_RC_ACT: {value: 4, why: "offboard loss -> AUTO.LAND (PX4's 0: Position, blind without RC)"}
    COM_FAIL_ACT_T: {value: 0.0, why: "the failsafe acts at once (PX4's 5 s hold)"}
    # Estimator: MOCAP through the relay's ODOMETRY is the only position, height and heading
    # source (indoors, no GNSS), as on the paper's drones.
    EKF2_EV_CTRL: {value: 11, why: "fuse vision horizontal + vertical position and yaw"}
    EKF2_HGT_REF: {value: 3, why: "height reference: vision (PX4's 1: GNSS)"}
    EKF2_GPS_CTRL: {value: 0, why: "no GNSS: the simulator sends no HIL_GPS"}
    SYS_HAS_GPS: {value: 0, why: "no GNSS receiver: no 'GPS missing' preflight failure"}
    EKF2_MAG_TYPE:
      value: 5
      why: >-
        heading from MOCAP only (EV yaw), no magnetometer fusion: indoors, near motors and steel,
        and a second heading source PX4 would weigh against the vision's (HIL_SENSOR still
        carries the field, for PX4's sensor checks)
