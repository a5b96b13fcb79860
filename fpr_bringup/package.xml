<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fpr_bringup</name>
  <version>0.1.0</version>
  <description>Bringing up the flying-parallel-robot graph: the runner fpr_fly, the launch file, the flight director, bag recording (rosbag2, MCAP) and replay with recorded timing, and flight reports (the paper's Fig. 8-10 and Table 3) from any bag.</description>
  <maintainer email="fpr@example.org">fpr developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>fpr_msgs</exec_depend>
  <exec_depend>fpr_common</exec_depend>
  <exec_depend>fpr_model</exec_depend>
  <exec_depend>fpr_config</exec_depend>
  <!-- launch/flight.launch.py (ros2 launch); fpr_fly runs the same graph without them -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>fpr_controller</exec_depend>
  <!-- optional at run time: fpr_viz (the report renders its video with it; declaring it
       would be a cycle, fpr_viz reads bags with fpr_bringup; without it the report says why) -->
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <!-- also needs rosbags (pip): writes/reads rosbag2 MCAP bags; no rosdep key; installed by tools/bootstrap from requirements.txt -->
  <!-- also needs mcap (pip): fpr_report reads a killed recorder's bag front to back; no rosdep key; from requirements.txt -->
  <!-- tests also need mcap and mcap-ros2-support (pip): independent read-back of the bags; no rosdep keys -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
