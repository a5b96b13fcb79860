<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fpr_viz</name>
  <version>0.1.0</version>
  <description>Seeing a flight: every body of the robot on /tf, markers (platform, legs, drones, thrusts, the reference ghost) for RViz and Foxglove, and the report's video rendered from a bag with MuJoCo's offscreen renderer.</description>
  <maintainer email="fpr@example.org">fpr developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>fpr_common</exec_depend>
  <exec_depend>fpr_msgs</exec_depend>
  <exec_depend>fpr_model</exec_depend>
  <exec_depend>fpr_bringup</exec_depend>
  <exec_depend>fpr_sim</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- also needs mujoco (pip): the video's offscreen renderer; no rosdep key; requirements.txt -->
  <!-- also needs imageio-ffmpeg (pip): its ffmpeg encodes the video; no rosdep key; requirements.txt -->
  <!-- also needs mujoco (offscreen rendering, EGL) and imageio-ffmpeg (the encoder), pip; installed by tools/bootstrap from requirements.txt -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
