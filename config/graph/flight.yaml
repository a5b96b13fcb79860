# The paper's experiment in simulation (issue 8): one description of the node graph, read by
# `ros2 launch fpr_bringup flight.launch.py` and by our runner `fpr_fly` alike.
# host: the computer a node runs on in the real system (central computer, one per drone).
name: flight
variables:
  robot: {default: 3dsr, description: "robot description: config/robots/<robot>.yaml or a path"}
  profile: {default: paper, description: "simulator realism profile: ideal | paper"}
  trajectory:
    default: default
    description: >-
      the robot's own (config/trajectories/defaults.yaml: the 3dsr's is table2; a robot not
      named there flies the generic manoeuvre), generic, or config/trajectories/<name>.yaml
  controller:
    default: cascade
    description: "control law: cascade (the paper's) | baseline (per-drone position control)"
  estimator_model_based:
    default: true
    description: >-
      the estimator's prediction: true, the FPR dynamic model (eq. 23); false, constant
      velocity (the baseline implies false)
  output: {default: out/flight, description: "directory of the bag, logs, traces and report"}
  mavlink_base_port:
    default: 14600
    description: "drone k's emulated PX4 listens on UDP port base + k - 1"
  autopilot_system_base:
    default: 1
    description: "drone k's autopilot has MAVLink system id base + k - 1 (PX4 SITL: instance + 1)"
  px4_instance_base:
    default: 0
    description: >-
      px4_sitl: drone k runs PX4 instance base + k - 1; with base b, set mavlink_base_port to
      14540 + b and autopilot_system_base to b + 1 too (PX4's ports and system id follow it)
  autopilot:
    default: emulated
    description: >-
      emulated (our PX4 emulation inside fpr_sim) | px4_sitl (one real PX4 SITL per drone in
      lockstep with the simulator, found from $FPR_PX4_SITL; docs/px4.md)
  relay_link:
    default: udpout
    description: "the relays' side of the autopilot link: udpout (emulated) | udpin (PX4)"
  px4_params:
    default: skip
    description: "the relays' PX4 parameter check: skip (emulated) | check | set"
  px4_events_file:
    default: ""
    description: >-
      PX4's event catalogue (<PX4 build>/etc/extras/all_events.json.xz) the relays name PX4's
      reasons with ("": event ids only)
  vision_body:
    default: ""
    description: >-
      the MOCAP body each relay forwards to its autopilot as external vision ("": none, the
      emulated PX4 reads the truth; PX4 SITL: its drone, ${drone})
  timesync_clock:
    default: system
    description: >-
      the relays' TIMESYNC clock, that of the vision stamps: system | sim (/clock: PX4 SITL
      in lockstep runs on simulated time, as the MOCAP frames)
  px4_setpoint_barrier:
    default: false
    description: >-
      px4_sitl, true: each relay follows every set-point with a TIMESYNC marker and reports
      when PX4 has taken it; fpr_sim's lockstep waits for those reports. Off: two runs still
      differ by their bring-up (docs/px4.md, "Determinism")
  seed: {default: 1, description: "seed of the simulator's noise, gusts and errors"}
  mavlink_signing_key:
    default: "${output}/keys/drone{k}.key"
    description: >-
      drone k's MAVLink 2 signing key file ({k}: its number), read by its relay and its
      emulated PX4: inside the output folder, a fresh 32-byte key per drone and flight (mode
      0600, made before the nodes start); elsewhere, a key file you made and set on that PX4,
      outside the repository (docs/deploy.md); "" = signing off
  start_time_s:
    default: 10.0
    description: >-
      simulated time [s] at which the trajectory starts at the earliest, so that it meets the
      seed's gusts at the same moments on every run (0: at the director's request)
  wait_for_go:
    default: false
    description: >-
      true: once armed and settled, hover on the first sample until the service
      /fpr_director/go is called (an operator's go)
  step_timeout_s:
    default: 60.0
    description: "the director's wall-clock bound on each bring-up step [s]"
  command_delay_periods:
    default: 0
    description: "1: pipelined lockstep, set-points act one control period later (docs/sim.md)"
  rt_priority:
    default: 0
    description: >-
      SCHED_FIFO priority of the nodes on the MOCAP -> set-point path, e.g. 20 (0: the
      default policy; needs CAP_SYS_NICE, docs/operations.md)
  central_process:
    default: ""
    description: >-
      process name that runs fpr_mocap, fpr_estimator and fpr_controller together in one
      fpr_container, e.g. fpr_central ("": each node its own process)
  recorder_process:
    default: ""
    description: >-
      process of the bag recorder ("": its own; the central_process's name puts it in that
      container, and a crash of the container then loses the bag's tail)
# a value that brings others with it, unless the caller sets them too (fpr_bringup.graph)
implies:
  controller:
    baseline: {estimator_model_based: false}
  # PX4 instance k - 1 (system id k) sends its onboard link to UDP 14540 + k - 1; its parameter
  # file (config/params/px4_sitl.yaml) sets what the relay requires, which the relay checks
  autopilot:
    px4_sitl:
      mavlink_base_port: 14540
      relay_link: udpin
      px4_params: check
      vision_body: "${drone}"
      timesync_clock: sim
      mavlink_signing_key: ""   # no key is set on a fresh PX4 SITL: its links are unsigned
nodes:
  - name: fpr_sim
    package: fpr_sim
    executable: sim_node
    params_files: [sim.yaml]
    parameters:
      use_sim_time: false     # the simulator owns /clock
      robot: "${robot}"
      realism_profile: "${profile}"
      seed: "${seed}"
      clock_mode: lockstep
      initial_drone_yaw: along_leg      # placed on the stand facing along their legs
      before_first_commands: realtime   # the graph's nodes run on /clock: let it tick until then
      lockstep_gate: mocap    # each period's commands answer its MOCAP sample (deterministic)
      mocap_dropped_as_nan: true
      mocap_output: frame     # one MocapFrame per frame: 1 message on the path instead of 7
      lockstep_max_wait_s: 1.0  # a MOCAP frame nobody answers (rejected) costs 1 s, logged
      lockstep_command_delay_periods: "${command_delay_periods}"
      command_source: mavlink
      mavlink_base_port: "${mavlink_base_port}"
      autopilot_backend: "${autopilot}"
      px4_output_dir: "${output}"   # px4_sitl: px4/wd_<k>/, logs/px4_<k>.log
      px4_instance_base: "${px4_instance_base}"
      px4_setpoint_barrier: "${px4_setpoint_barrier}"
      mavlink_signing_key_file: "${mavlink_signing_key}"
      latency_file: "${output}/latency.json"   # MOCAP -> SET_ATTITUDE_TARGET, per drone
      trace_file: "${output}/trace/fpr_sim.json"   # each hop's time: fpr_bringup.latency
    rt_priority: "${rt_priority}"
    host: central

  - name: fpr_mocap
    package: fpr_estimator
    executable: fpr_mocap
    params_files: [mocap.yaml]
    # publish_unsolved: an unsolvable frame (platform and a drone dropped) is answered too,
    # or the lockstep sim would wait lockstep_max_wait_s (1 s) for it
    # use_sim_time false: from the frame topic its clock serves only its latency statistic, and
    # off /clock it is not woken at every period's start, just before the frame it must handle
    # (docs/operations.md, "Where the latency goes")
    parameters:
      use_sim_time: false
      robot: "${robot}"
      source: frame_topic
      publish_unsolved: true
      # its wall clock is not the frames' simulated one: each stamp against the last accepted
      # one plus the wall time since (fpr_common.stamp_window), 10 periods of slack
      stamp_reference: tracked
      stamp_window_s: 0.05
      trace_file: "${output}/trace/fpr_mocap.json"
    process: "${central_process}"
    rt_priority: "${rt_priority}"
    host: central

  - name: fpr_estimator
    package: fpr_estimator
    executable: fpr_estimator
    params_files: [estimator.yaml]
    # rate_hz 0: one estimate per MOCAP sample only, so every command answers exactly one sample
    parameters:
      use_sim_time: true
      robot: "${robot}"
      rate_hz: 0.0
      model_based: "${estimator_model_based}"
      gate_max_consecutive: 10   # re-initialise before the state turns stale (20 samples)
      stamp_window_s: 0.05       # lockstep: inputs within 10 periods of its simulated clock
      trace_file: "${output}/trace/fpr_estimator.json"
    process: "${central_process}"
    rt_priority: "${rt_priority}"
    host: central

  - name: relay${k}
    per_drone: true
    package: fpr_mavlink_bridge
    executable: relay
    params_files: [relay.yaml]
    parameters:
      use_sim_time: false     # an onboard computer: its watchdog runs on wall-clock time
      autostart: false        # the flight director configures it (bring-up order)
      setpoint_time_source: command_stamp   # lets the lockstep sim match set-points to periods
      command_timeout_s: 0.5  # wall-clock watchdog; the lockstep sim may run slower than real time
      drone_index: "${index}"
      drone_name: "${drone}"
      connection: ${relay_link}:127.0.0.1:${port}
      target_system: "${sysid}"   # each emulated PX4 has MAV_SYS_ID = k, as on a real fleet
      source_system: "${sysid}"   # the companion computer shares its vehicle's system id
      stamp_reference: tracked  # wall clock, simulated command stamps (as fpr_mocap)
      stamp_window_s: 0.05
      trace_file: "${output}/trace/relay${k}.json"
      px4_params: "${px4_params}"   # skip: the emulated PX4 answers no parameter protocol
      vision_body: "${vision_body}"
      timesync_clock: "${timesync_clock}"
      px4_setpoint_barrier: "${px4_setpoint_barrier}"
      px4_events_file: "${px4_events_file}"
      signing_key_file: "${mavlink_signing_key}"   # signed link: unsigned packets dropped
    lifecycle: true
    startup_order: 10
    rt_priority: "${rt_priority}"
    host: drone${k}

  - name: fpr_controller
    package: fpr_controller
    executable: fpr_controller
    params_files: [controller.yaml]
    parameters:
      use_sim_time: true
      autostart: false
      robot: "${robot}"
      trajectory: "${trajectory}"
      law: "${controller}"    # cascade (the paper's) | baseline (per-drone position control)
      trigger: state          # one step per state estimate: deterministic in lockstep
      ground_z_m: 0.1         # the sim's ground (the 0.8 m stand lets go at arming): DESCEND ends here
      integral_limit_position: [2.0]   # anti-windup clamp: room for the 10 % mass errors of `paper`
      integral_limit_orientation: [2.0]
      integral_limit_joints: [2.0]
      idle_output: hold       # before the start: closed loop on the first sample (released stand)
      start_time_s: "${start_time_s}"
      stamp_window_s: 0.05    # lockstep: states within 10 periods of its simulated clock
      trace_file: "${output}/trace/fpr_controller.json"
    lifecycle: true
    startup_order: 20
    process: "${central_process}"
    rt_priority: "${rt_priority}"
    host: central

  - name: fpr_record
    package: fpr_bringup
    executable: fpr_record
    # robot: its drones' topics subscribed at once (every DroneStatus from the relays' start)
    parameters: {use_sim_time: true, output: "${output}/bag", robot: "${robot}"}
    process: "${recorder_process}"
    host: central

  # /tf, /tf_static and markers for RViz and Foxglove (docs/visualization.md): its own process,
  # best-effort readers of the newest sample, at most 30 /tf and 10 marker messages per wall
  # second; the path is as fast with it (benchmarks/results/bench_viz_path.md)
  - name: fpr_viz
    package: fpr_viz
    executable: fpr_viz
    parameters: {use_sim_time: true, robot: "${robot}", tf_rate_hz: 30.0, markers_rate_hz: 10.0}
    host: central

  - name: fpr_director
    package: fpr_bringup
    executable: fpr_director
    parameters:
      use_sim_time: true
      graph: flight
      robot: "${robot}"
      trajectory: "${trajectory}"
      wait_for_go: "${wait_for_go}"
      step_timeout_s: "${step_timeout_s}"
    host: central
