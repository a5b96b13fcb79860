# The real robot: no simulator, MOCAP from the lab's system, relays on the drones' computers.
# Same format as flight.yaml. `fpr_fly --graph real --host central` on the central computer,
# `--host drone<k>` (or config/systemd/fpr-relay@.service) on drone k's; docs/deploy.md.
name: real
variables:
  robot: 3dsr                 # config/robots/<robot>.yaml
  trajectory: table2          # config/trajectories/<trajectory>.yaml
  controller: cascade         # cascade | baseline
  estimator_model_based: true
  output: out/real            # bag and report directory (central computer)
  # pose_topics: /mocap/<body>/pose PoseStamped from the lab's driver (mocap4r2, vrpn_mocap,
  # motion_capture_tracking...); qtm: Qualisys QTM's real-time protocol at qtm_host
  mocap_source: pose_topics
  mocap_topic_format: /mocap/{body}/pose
  qtm_host: 192.168.1.10
  # an operator starts the trajectory (/fpr_director/go) once the robot hovers on its first sample
  wait_for_go: true
  # the director's bound on each bring-up step [s]: the relays are reached over Wi-Fi
  step_timeout_s: 60.0
  # the directory of the per-drone files drone<k>.yaml (link, ids, key): config/params/drones,
  # or a lab's own directory outside the install, e.g. /etc/fpr/drones (docs/deploy.md)
  drone_params_dir: drones
implies:
  controller:
    baseline: {estimator_model_based: false}
nodes:
  - name: fpr_mocap
    package: fpr_estimator
    executable: fpr_mocap
    params_files: [mocap.yaml]
    parameters:
      use_sim_time: false
      robot: "${robot}"
      source: "${mocap_source}"
      topic_format: "${mocap_topic_format}"
      qtm_host: "${qtm_host}"
    host: central

  - name: fpr_estimator
    package: fpr_estimator
    executable: fpr_estimator
    params_files: [estimator.yaml]
    parameters:
      use_sim_time: false
      robot: "${robot}"
      model_based: "${estimator_model_based}"
    host: central

  # the relay's parameters live in files only, so that the systemd unit (which has no graph on
  # the onboard computer) starts it exactly as `fpr_fly --host drone<k>` does
  - name: relay${k}
    per_drone: true
    package: fpr_mavlink_bridge
    executable: relay
    params_files: [relay.yaml, relay_real.yaml, "${drone_params_dir}/drone${k}.yaml"]
    lifecycle: true
    startup_order: 10
    host: drone${k}

  - name: fpr_controller
    package: fpr_controller
    executable: fpr_controller
    params_files: [controller.yaml]
    parameters:
      use_sim_time: false
      autostart: false
      robot: "${robot}"
      trajectory: "${trajectory}"
      law: "${controller}"
      trigger: state          # one step per state estimate (one per MOCAP sample)
      ground_z_m: 0.0         # the lab's floor: DESCEND ends here
      idle_output: hold       # before the start: closed loop on the first sample
    lifecycle: true
    startup_order: 20
    host: central

  - name: fpr_record
    package: fpr_bringup
    executable: fpr_record
    parameters: {use_sim_time: false, output: "${output}/bag"}
    host: central

  - name: fpr_director
    package: fpr_bringup
    executable: fpr_director
    parameters:
      use_sim_time: false
      graph: real
      robot: "${robot}"
      trajectory: "${trajectory}"   # its pre-arm feasibility check is of the flown trajectory
      wait_for_go: "${wait_for_go}"
      step_timeout_s: "${step_timeout_s}"
    host: central
