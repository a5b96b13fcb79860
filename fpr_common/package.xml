<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fpr_common</name>
  <version>0.1.0</version>
  <description>Small pieces every fpr node shares (the relay's onboard install included): lifecycle request checks. No Pinocchio, MuJoCo or scipy.</description>
  <maintainer email="fpr@example.org">fpr developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
