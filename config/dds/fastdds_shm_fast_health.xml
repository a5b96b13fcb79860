<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS (2.14) transports for the graph's processes on one computer: shared memory first,
     UDPv4 for other hosts, with the shared-memory port health check at 250 ms instead of the
     default 1000 ms (SharedMemTransportDescriptor::healthy_check_timeout_ms). A writer that
     reopens the port of a SIGKILLed reader blocks for that long. Not lower: when a writer opens
     a reader's port, each waiting listener of it must wake (every third of the timeout) within
     the timeout, or Fast DDS takes the port for dead and makes a new one
     (SharedMemGlobal::Port::healthy_check, 2.14), on a loaded 2-core computer too.
     Used with FASTRTPS_DEFAULT_PROFILES_FILE=<this file> (benchmarks/bench_flight.py `shmhc`).
     Tried, not kept: the crash flights still saw every relay blocked 1 s after a SIGKILL
     (benchmarks/results/transport_side_by_side.md); the graph runs on UDPv4. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>fpr_shm</transport_id>
        <type>SHM</type>
        <healthy_check_timeout_ms>250</healthy_check_timeout_ms>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>fpr_udpv4</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="fpr_graph" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>fpr_shm</transport_id>
          <transport_id>fpr_udpv4</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
