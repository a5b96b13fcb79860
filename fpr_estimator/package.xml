<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fpr_estimator</name>
  <version>0.1.0</version>
  <description>MOCAP ingestion and a dynamic-model Kalman filter for flying parallel robots (paper section 5.2).</description>
  <maintainer email="fpr@example.org">fpr developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>fpr_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>fpr_model</exec_depend>
  <exec_depend>fpr_msgs</exec_depend>
  <exec_depend>fpr_common</exec_depend>
  <exec_depend>fpr_config</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- also needs filterpy (pip): no rosdep key; installed by tools/bootstrap from requirements.txt -->
  <!-- also needs qtm-rt (pip): no rosdep key; installed by tools/bootstrap from requirements.txt -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
