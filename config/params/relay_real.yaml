# The relays of the real robot (config/graph/real.yaml, config/systemd/fpr-relay@.service), on
# top of relay.yaml; each drone's own link and ids are in drones/drone<k>.yaml.
/**:
  ros__parameters:
    use_sim_time: false             # an onboard computer: wall-clock time
    autostart: false                # the flight director configures and activates it
    setpoint_time_source: relay
    command_timeout_s: 0.1          # [s] watchdog (real time: 20 set-points at 200 Hz)
    # [s] refuse to arm when the clock offset to the central computer (from the commands'
    # stamps, DroneStatus.clock_offset_s) is unknown or beyond this; chrony keeps it < 1 ms
    max_clock_offset_s: 0.05
