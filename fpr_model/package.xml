<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fpr_model</name>
  <version>0.1.0</version>
  <description>Robot description loader, kinematics and dynamics of flying parallel robots (Six et al. 2021, eq. 2-34), quaternion maths and trajectories. Pure Python + Pinocchio, no rclpy.</description>
  <maintainer email="fpr@example.org">fpr developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- robot descriptions and trajectories are looked up in fpr_config at run time -->
  <exec_depend>fpr_config</exec_depend>


  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
