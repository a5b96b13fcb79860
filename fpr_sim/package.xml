<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fpr_sim</name>
  <version>0.1.0</version>
  <description>MuJoCo simulator of a flying parallel robot with emulated PX4 autopilots over MAVLink, MOCAP output and /clock.</description>
  <maintainer email="fpr@example.org">fpr developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>fpr_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>fpr_model</exec_depend>
  <exec_depend>fpr_msgs</exec_depend>
  <exec_depend>fpr_config</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>fpr_mavlink_bridge</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <!-- also needs mujoco (pip): no rosdep key; installed by tools/bootstrap from requirements.txt -->
  <!-- also needs pymavlink (pip): no rosdep key; installed by tools/bootstrap from requirements.txt -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
