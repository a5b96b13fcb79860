# The paper's experiment in simulation (issue 8): one description of the node graph, read by
# `ros2 launch fpr_config flight.launch.py` and by our runner `fpr_fly` alike.
# host: the computer a node runs on in the real system (central computer, one per drone).
name: flight
variables:
  robot: 3dsr                 # config/robots/<robot>.yaml
  profile: paper              # simulator realism profile: ideal | paper
  trajectory: table2          # config/trajectories/<trajectory>.yaml
  controller: cascade         # cascade (this project) | baseline (per-drone position control)
  # the estimator's prediction: true, the FPR dynamic model (eq. 23); false, constant velocity
  # (kinematic). The baseline is flown without the FPR model, its estimator's included (implies)
  estimator_model_based: true
  output: out/flight          # bag and report directory
  mavlink_base_port: 14600    # drone k's emulated PX4 listens on base + k - 1
  seed: 1
  # simulated time at which the trajectory starts at the earliest [s] (the controller's
  # start_time_s): the bring-up reaches the start at 6-8 s on our 2-core machines, and a fixed
  # start makes the trajectory meet the seed's gusts and noise at the same moments on every run
  # (0: at the director's request, which varies with the machine's speed)
  start_time_s: 10.0
  # true: once armed and settled, hover on the first sample until /fpr_director/go is called
  # (an operator's go; tests/test_distributed.py makes two flights overlap with it)
  wait_for_go: false
  # the director's wall-clock bound on each bring-up step [s] (a slow or loaded computer may
  # need more: tests/test_distributed.py brings a graph up beside a flying one)
  step_timeout_s: 60.0
  command_delay_periods: 0   # 1: pipelined lockstep (set-points act one period later; docs/sim.md)
  # SCHED_FIFO priority of the nodes on the MOCAP -> set-point path, e.g. 20 (0: the default
  # policy). Opt-in: ~1.5x faster lockstep, but a Fast DDS thread that spins (seen after a peer
  # was SIGKILLed) then starves the machine; needs CAP_SYS_NICE or `ulimit -r` (docs/operations.md)
  rt_priority: 0
  # the process that runs the central computer's path nodes (fpr_mocap, fpr_estimator,
  # fpr_controller) together, e.g. fpr_central: one fpr_container, one executor, no process
  # wake-up between them (~0.8x the MOCAP -> relay latency, docs/operations.md); "" (default):
  # each node its own process
  central_process: ""
  # the process of the bag recorder, fpr_record: "" (default) its own; the central_process's
  # name puts it in that container too (messages to it no longer wake another process: on the
  # default policy ~0.8x the period again), at a price: a crash of the container then loses the
  # bag's tail with the flight. Not with rt_priority (the recorder stays off SCHED_FIFO)
  recorder_process: ""
# a value that brings others with it, unless the caller sets them too (fpr_bringup.graph)
implies:
  controller:
    baseline: {estimator_model_based: false}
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
    # (MOCAP -> relay latency median 2.64 -> 2.43 ms, docs/operations.md)
    parameters:
      use_sim_time: false
      robot: "${robot}"
      source: frame_topic
      publish_unsolved: true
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
      connection: udpout:127.0.0.1:${port}
      target_system: "${k}"   # each emulated PX4 has MAV_SYS_ID = k, as on a real fleet
      source_system: "${k}"   # the companion computer shares its vehicle's system id
      trace_file: "${output}/trace/relay${k}.json"
      px4_params: skip        # the emulated PX4 answers no parameter protocol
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
      integral_limit: [2.0]   # anti-windup clamp: room for the 10 % mass errors of `paper`
      idle_output: hold       # before the start: closed loop on the first sample (released stand)
      start_time_s: "${start_time_s}"
      trace_file: "${output}/trace/fpr_controller.json"
    lifecycle: true
    startup_order: 20
    process: "${central_process}"
    rt_priority: "${rt_priority}"
    host: central

  - name: fpr_record
    package: fpr_bringup
    executable: fpr_record
    parameters: {use_sim_time: true, output: "${output}/bag"}
    process: "${recorder_process}"
    host: central

  - name: fpr_director
    package: fpr_bringup
    executable: fpr_director
    parameters:
      use_sim_time: true
      graph: flight
      robot: "${robot}"
      wait_for_go: "${wait_for_go}"
      step_timeout_s: "${step_timeout_s}"
    host: central
