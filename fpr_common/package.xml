<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fpr_common</name>
  <version>0.1.0</version>
  <description>What every fpr node shares, the relay's onboard install included: the topic and QoS table, parameter tables and --help, the nodes' main, the stamp window (is an input's header stamp plausible against the receiver's clock?), MAVLink's time_boot_ms without wrapping, lifecycle request checks. No Pinocchio, MuJoCo or scipy.</description>
  <maintainer email="fpr@example.org">fpr developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>fpr_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
