# Default parameters of the MAVLink relay (fpr_mavlink_bridge `relay`), one per drone on its
# onboard computer; per drone, at least the node name and drone_index differ (docs/relay.md).
# The thrust curve is thrust_curve.yaml's (shared with fpr_sim), not here.
/**:
  ros__parameters:
    drone_index: 0                  # 0-based; topics /fpr/drone<index+1>/command and /status
    drone_name: ""                  # empty = drone<index+1>
    # MAVLink link to PX4. On the Pi: "/dev/ttyAMA0:921600" (TELEM2, PX4 MAV_1_CONFIG = TELEM2,
    # SER_TEL2_BAUD = 921600, MAV_1_MODE = Onboard). PX4 SITL: "udpin:0.0.0.0:14540".
    connection: "udpin:0.0.0.0:14540"
    source_system: 1                # our system id: the same vehicle as the autopilot
    source_component: 191           # MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: 1                # PX4 MAV_SYS_ID
    target_component: 1             # MAV_COMP_ID_AUTOPILOT1
    command_timeout_s: 0.1          # [s] watchdog: stop streaming when the newest command is older
    setpoint_rate_hz: 50.0          # [Hz] re-send rate of the fresh set-point (PX4 needs > 2 Hz)
    heartbeat_rate_hz: 2.0          # [Hz] companion HEARTBEAT (>= 2)
    status_rate_hz: 10.0            # [Hz] DroneStatus
    ack_timeout_s: 0.5              # [s] wait for COMMAND_ACK before re-sending
    max_retries: 3                  # re-sends after the first COMMAND_LONG
    link_degraded_after_s: 1.5      # [s] without autopilot HEARTBEAT (PX4 sends 1 Hz)
    link_lost_after_s: 3.0          # [s]
    offboard_min_stream_s: 1.0      # [s] set-points streamed before ~/set_offboard (a steady stream)
    max_command_thrust_n: 40.0      # [N] reject above (between curve max and this: clamped to 1)
    quaternion_norm_tolerance: 0.01 # reject attitudes with ||q| - 1| above this
    setpoint_time_source: relay     # time_boot_ms: "relay" (ms since start) | "command_stamp" (lockstep sim)
    signing_key_file: ""            # 32-byte MAVLink 2 key (raw or 64 hex digits); "" = off
    px4_events_file: ""             # PX4 build's etc/extras/all_events.json.xz: names PX4's reasons
    px4_params: check               # PX4 parameters the flight needs: check (refuse to activate) | set | skip
    vision_body: ""                 # MOCAP body forwarded to PX4 as external vision (ODOMETRY); "" = off
    vision_topic: /mocap/frame      # fpr_msgs/MocapFrame source of vision_body
    timesync_clock: system          # TIMESYNC's clock, the vision stamps': system | sim (/clock)
    px4_setpoint_barrier: false     # TIMESYNC marker after each set-point, PX4's echo on px4_holds (px4_sitl)
    thrust_curve_file: ""           # "" = share/fpr_config/params/thrust_curve.yaml
    autostart: true                 # configure + activate at start (no lifecycle manager here)
    max_clock_offset_s: 0.0         # [s] refuse to arm beyond this clock offset (0: off; relay_real.yaml)
