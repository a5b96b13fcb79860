<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fpr_mavlink_bridge</name>
  <version>0.1.0</version>
  <description>Per-drone relay that runs on each onboard computer: fpr_msgs/DroneCommand to PX4 over MAVLink 2 (offboard attitude/thrust), status back.</description>
  <maintainer email="fpr@example.org">fpr developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>fpr_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>fpr_msgs</exec_depend>
  <exec_depend>fpr_common</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>fpr_config</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <!-- also needs pymavlink (pip): no rosdep key; installed by tools/bootstrap from requirements.txt (requirements-relay.txt for a relay-only install) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
